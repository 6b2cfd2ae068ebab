"""The setup's warm-up compiles every kernel the app's work reaches, so no later process compiles.

numba holds the GIL while compiling; a kernel compiled in the app's tracking thread stalls the GUI
(up to 0.5 s at a time over ~40 s). Each check runs in a new process, as the app would.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

APP_WORK = """
from handtrack import jit
from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.subject import Subject
from handtrack.io import read_trial
from handtrack.tracking.api import track
from handtrack.tracking.options import TrackerOptions
model = calibrate(Subject.load('sample_data/subject.json'), [read_trial('sample_data/calibration.c3d').select()]).model
data = read_trial('sample_data/pinch.c3d').select(model.marker_set.labels)
result = track(model, data)
result.positions(model)
track(model, data, TrackerOptions(scheme='full'), smooth=True)
print('compiled:', ','.join(jit.compiled_now()))
print('loaded:', sum(bool(d.stats.cache_hits) for d in jit.dispatchers().values()))
"""


def _run(*args: str) -> str:
    res = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    return res.stdout


def test_after_the_warm_up_the_app_work_compiles_nothing():
    first = _run("-m", "handtrack.jit")  # what scripts/setup.sh runs; quick when the cache is already warm
    assert first.startswith("numba kernels: ")
    assert _run("-m", "handtrack.jit").startswith("numba kernels: all loaded from the cache")
    out = dict(line.split(": ", 1) for line in _run("-c", APP_WORK).splitlines())
    assert out["compiled"] == "", f"compiled in the app's work although warmed up: {out['compiled']}"
    assert int(out["loaded"]) >= 8  # the top-level kernels came from the cache (the rest are inlined)
