"""Tracking speed on the sample pinch trial, and `handtrack track` wall time on the 30 s trial.

Run: .venv/bin/python benchmarks/bench_tracking.py
Per-frame figures: the forward pass's time per frame, median over its 256-frame stretches (the compiled
frame loop runs a stretch per call; ``TrackingResult.median_us``), median of 5 repeats (cascade, full); or total time per
frame (smoother: forward passes + backward; baseline: frame-wise least squares warm-started),
each the median of 5 repeats. The baseline/default (full filter) speed ratio is measured in interleaved pairs
(default run, baseline run, 5 times) so that a change of the shared host's speed between the two
measurements cannot fake or hide it; its median and minimum are printed. Not a test: machines
are shared and noisy.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from _timing import median_wall_s  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT))

from handtrack.calibration.calibrate import calibrate  # noqa: E402
from handtrack.calibration.subject import Subject  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.model.limits import state_bounds  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402
from handtrack.tracking.baseline import FramewiseSolver  # noqa: E402
from handtrack.tracking.options import TrackerOptions  # noqa: E402

REPEATS = 5


def per_frame_forward(model, data, options) -> float:
    meds = [track(model, data, options).median_us for _ in range(REPEATS)]
    return statistics.median(meds)


def per_frame_total(fn, n_frames) -> float:
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / n_frames * 1e6)
    return statistics.median(times)


def baseline(model, data):
    kin = HandKinematics(model)
    solver = FramewiseSolver(kin, *state_bounds())
    vis = data.visible()
    z = np.where(vis[..., None], data.points, 0.0)
    q = track(model, data).states[0]
    step = []
    for t in range(data.n_frames):
        t0 = time.perf_counter()
        q, _ = solver.solve(q, z[t], vis[t])
        step.append(time.perf_counter() - t0)
    return float(np.median(step) * 1e6)


def main() -> None:
    subject = Subject.load(ROOT / "sample_data/subject.json")
    model = calibrate(subject, [read_trial(ROOT / "sample_data/calibration.c3d").select()]).model
    data = read_trial(ROOT / "sample_data/pinch.c3d").select()
    cascade = TrackerOptions(scheme="cascade")
    track(model, data)  # warm the JIT caches
    track(model, data, cascade)
    print(f"sample pinch trial: {data.n_frames} frames at {data.rate_hz:g} Hz (the paper's MATLAB: 4360 us per frame)")
    rows = [
        ("full 29-state filter (default)", per_frame_forward(model, data, TrackerOptions())),
        ("four-filter cascade (the paper's)", per_frame_forward(model, data, cascade)),
        ("full, constant velocity", per_frame_forward(model, data, TrackerOptions(process="constant_velocity"))),
        ("cascade, constant velocity", per_frame_forward(model, data, replace(cascade, process="constant_velocity"))),
        ("cascade, paper's extrapolation", per_frame_forward(model, data, replace(cascade, missing="extrapolate"))),
        ("full + RTS smoother (total)", per_frame_total(lambda: track(model, data, smooth=True), data.n_frames)),
        (
            "cascade + RTS smoother (total)",
            per_frame_total(lambda: track(model, data, cascade, smooth=True), data.n_frames),
        ),
        ("frame-wise least squares", statistics.median(baseline(model, data) for _ in range(3))),
    ]
    for name, us in rows:
        print(f"  {name:34s} median {us:8.1f} us per frame")
    ratios = [baseline(model, data) / track(model, data).median_us for _ in range(REPEATS)]
    print(
        f"  baseline / default speed ratio, {REPEATS} interleaved pairs: median {statistics.median(ratios):.1f} x "
        f"(min {min(ratios):.1f} x, max {max(ratios):.1f} x)"
    )

    exe = Path(sys.executable).with_name("handtrack")
    with tempfile.TemporaryDirectory() as tmp:
        model.save(Path(tmp) / "MODEL.json")
        cmd = [
            str(exe),
            "track",
            str(Path(tmp) / "MODEL.json"),
            str(ROOT / "sample_data/calibration.c3d"),
            "-o",
            str(Path(tmp) / "a.csv"),
        ]
        med, lo, hi = median_wall_s(cmd, REPEATS)
    print(
        f"handtrack track, 30 s sample trial (3600 frames): median {med:.2f} s wall "
        f"(min {lo:.2f}, max {hi:.2f}; including start-up)"
    )


if __name__ == "__main__":
    main()
