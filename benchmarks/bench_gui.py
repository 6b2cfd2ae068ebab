"""A 10-minute trial (72,000 frames) in the tracking page: load time and time per scrub update.

Run: xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python benchmarks/bench_gui.py
One update = moving the time cursor: the plots' cursors, the 3-D hand at that frame, and the
repaint, flushed with QApplication.processEvents (the benchmark's own loop, not the app's).
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from PySide6.QtWidgets import QApplication  # noqa: E402

from handtrack.calibration.calibrate import calibrate  # noqa: E402
from handtrack.calibration.subject import Subject  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.io.markerdata import MarkerData  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402
from handtrack_app.pages.tracking_page import TrackingPage  # noqa: E402

FRAMES = 72_000


def main() -> None:
    app = QApplication.instance() or QApplication([])
    subject = Subject.load(ROOT / "sample_data/subject.json")
    model = calibrate(subject, [read_trial(ROOT / "sample_data/calibration.c3d").select()]).model
    pinch = read_trial(ROOT / "sample_data/pinch.c3d").select()
    reps = -(-FRAMES // pinch.n_frames)
    pts = np.concatenate([pinch.points if k % 2 == 0 else pinch.points[::-1] for k in range(reps)])[:FRAMES]
    data = MarkerData(pinch.labels, pinch.rate_hz, pts, "ten_minutes")
    result = track(model, data)
    page = TrackingPage()
    page.set_model(model)
    page.resize(1500, 950)
    page.show()
    app.processEvents()
    t0 = time.perf_counter()
    page.add_trials(["ten_minutes"])
    page._finished(({"ten_minutes": result}, {"ten_minutes": data}, {"ten_minutes": result.positions(model)}))
    app.processEvents()
    load = time.perf_counter() - t0
    times = []
    for k in range(200):
        seconds = (k * 2.9) % (FRAMES / data.rate_hz)
        t0 = time.perf_counter()
        page._cursor(seconds)
        page.plots.repaint()
        app.processEvents()
        times.append((time.perf_counter() - t0) * 1e3)
    zoom = []
    vb = page.plots.ci.getItem(1, 0).getViewBox()
    for k in range(50):
        t0 = time.perf_counter()
        vb.setXRange(k * 5.0, k * 5.0 + 60.0, padding=0)
        page.plots.repaint()
        app.processEvents()
        zoom.append((time.perf_counter() - t0) * 1e3)
    print(f"10-minute trial ({FRAMES} frames): plots + raster + 3-D loaded in {load:.2f} s")
    print(
        f"  scrub update (cursor, 3-D hand, repaint): median {statistics.median(times):.1f} ms, "
        f"95th percentile {np.percentile(times, 95):.1f} ms ({len(times)} updates)"
    )
    print(f"  pan a 60 s window across the trial: median {statistics.median(zoom):.1f} ms per redraw")


if __name__ == "__main__":
    main()
