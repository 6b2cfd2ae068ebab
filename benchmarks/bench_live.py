"""Live tracking at 480 Hz: a 60 s simulated trial streamed over LSL (loopback) by another process.

Run: xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python benchmarks/bench_live.py [--seconds 60] [--headless]

Measures, for the headless tracker in this process and then for the live page of the GUI (its
tracking engine is a ``handtrack live`` process; the page redraws rolling plots, dropout raster and
3-D hand from LSL buffers on a 33 ms timer):
- samples sent by the stream process vs received and tracked (dropped = sent - received);
- latency from each sample's LSL timestamp to its estimate (median, p99, max);
- redraws per second of the live page (overall, and the slowest 1-s window).
Figures depend on the machine; this is a script that prints them, not a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handtrack.io.c3d import write_c3d  # noqa: E402
from handtrack.io.markerdata import MarkerData  # noqa: E402
from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.model.layout import MARKER_LABELS  # noqa: E402
from handtrack.model.params import HandModel  # noqa: E402
from handtrack.simulate.trials import observe, pinch_trajectory  # noqa: E402

RATE_HZ = 480.0


def make_trial(model: HandModel, seconds: float, path: Path) -> int:
    kin = HandKinematics(model)
    rng = np.random.default_rng(480)
    q, _ = pinch_trajectory(kin, rng, reps=int(seconds // 7) + 2, rate_hz=RATE_HZ)
    q = q[: int(seconds * RATE_HZ)]
    obs, _ = observe(kin, q, rng, noise_mm=0.4, occlusion=0.03)
    write_c3d(MarkerData(MARKER_LABELS, RATE_HZ, obs, "bench480"), path)
    return len(q)


def spawn(path: Path, name: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "handtrack", "stream", str(path), "--name", name, "--wait-consumer", "120"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def sent_count(proc: subprocess.Popen) -> int:
    """Samples the stream process sent; prints how late it sent them (part of any receiver's latency)."""
    out, _ = proc.communicate(timeout=120)
    for line in out.splitlines():
        if line.startswith("sent "):
            print(f"  stream process: {line}")
            return int(line.split()[1])
    raise RuntimeError(f"stream process said: {out}")


def report(label: str, sent: int, live, extra: str = "") -> None:
    lat, _ = live.latency_ms.latest()
    lat = lat[:, 0]
    us, _ = live.step_us.latest()
    print(
        f"{label}: sent {sent}, received {live.samples}, dropped {sent - live.samples}, tracked {live.tracked}; "
        f"latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.1f} ms; "
        f"filter step median {np.median(us):.0f} us{extra}"
    )


def run_headless(model: HandModel, path: Path) -> None:
    from handtrack.streaming.headless import choose_stream
    from handtrack.streaming.live import LiveTracker, warm_up
    from handtrack.streaming.source import MarkerSource

    name = f"bench-{uuid.uuid4().hex[:6]}"
    proc = spawn(path, name)
    summary = choose_stream(name, 20)
    warm_up(model, summary.rate_hz)
    src = MarkerSource(summary, give_up_s=1.5)
    layout = src.open()
    live = LiveTracker(model, layout.labels, summary.rate_hz)
    src.add_consumer(live)
    src.start()
    src.wait(None)
    report("headless", sent_count(proc), live)


def run_gui(model: HandModel, path: Path, folder: Path) -> None:
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from handtrack.streaming.headless import choose_stream
    from handtrack_app.pages.live_page import LivePage

    app = QApplication.instance() or QApplication([])
    print(f"  LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS')} (Mesa software GL threads)")
    page = LivePage()
    page.resize(1400, 850)
    page.show()
    page.set_model(model)
    page.set_folder(folder)
    page.record_box.setChecked(True)
    name = f"bench-{uuid.uuid4().hex[:6]}"
    proc = spawn(path, name)
    summary = choose_stream(name, 20)
    page.start(summary)
    counters = {"per_second": [], "t": None, "r": 0, "t0": None, "r0": 0, "end": None}

    def sample() -> None:  # once a second, like a person glancing at the counters; the app's loop does the work
        now = time.monotonic()
        if page.state == "running":
            if counters["t"] is None:
                counters.update(t=now, r=page.redraws, t0=now, r0=page.redraws)
            else:
                counters["per_second"].append((page.redraws - counters["r"]) / (now - counters["t"]))
                counters.update(t=now, r=page.redraws)
        if proc.poll() is not None and counters["end"] is None and counters["t0"] is not None:
            counters["end"] = (now, page.redraws)
            page.stop()
        if counters["end"] is not None and page.state != "stopping":
            app.quit()

    timer = QTimer()
    timer.timeout.connect(sample)
    timer.start(1000)
    app.exec()
    timer.stop()
    per_second = counters["per_second"]
    elapsed = counters["end"][0] - counters["t0"]
    redraws = counters["end"][1] - counters["r0"]
    sent = sent_count(proc)
    s = page.summary
    body = per_second[1:-1] or per_second
    print(
        f"GUI live page (engine process): sent {sent}, received {int(s['samples'])}, dropped {sent - int(s['samples'])}, "
        f"tracked {s['tracked']}; latency median {s['latency_p50_ms']:.2f} ms, p99 {s['latency_p99_ms']:.2f} ms, "
        f"max {s['latency_max_ms']:.1f} ms; filter step median {s['step_median_us']:.0f} us; "
        f"redraws {redraws / elapsed:.1f} per s overall, slowest 1-s window {min(body):.1f}, median {np.median(body):.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--headless", action="store_true", help="only the headless tracker")
    ap.add_argument("--gui-only", action="store_true", help="only the GUI live page")
    args = ap.parse_args()
    model = HandModel.load(ROOT / "sample_data/truth/model.json")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench480.c3d"
        n = make_trial(model, args.seconds, path)
        print(f"trial: {n} frames at {RATE_HZ:g} Hz ({n / RATE_HZ:.0f} s), streamed by a separate process over LSL")
        if not args.gui_only:
            run_headless(model, path)
        if not args.headless:
            run_gui(model, path, Path(tmp))


if __name__ == "__main__":
    main()
