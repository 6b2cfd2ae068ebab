"""Compile the numba kernels ahead of use, into numba's on-disk cache.

Compiling takes about 40 s on first use, and numba holds the Python GIL while it compiles: a
program that compiles in a worker thread (the app's tracking job) has its GUI thread stalled for
up to half a second at a time. ``scripts/setup.sh`` therefore runs ``python -m handtrack.jit`` once,
after installing; later processes load the compiled code from the cache in well under a second.
A kernel whose source changed is compiled again by the next run (or the next warm-up).

The warm-up runs every path that reaches a kernel on a short simulated session: calibration,
tracking with each scheme, process model and missing-marker mode, a whole digit hidden long enough
to re-initialise it, a ghost sample for the gate, the smoother, the frame-wise baseline and the
joint positions.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from handtrack.calibration.calibrate import calibrate
from handtrack.io.markerdata import MarkerData
from handtrack.model import fk
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import MARKER_INDEX, MARKER_LABELS, digit_marker_labels
from handtrack.model.limits import state_bounds
from handtrack.simulate.session import subject_of
from handtrack.simulate.subject import make_subject
from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, grasp_trajectory, observe
from handtrack.tracking import baseline, coupling, ekf, kernels, quality, uncertainty
from handtrack.tracking.api import track
from handtrack.tracking.baseline import FramewiseSolver
from handtrack.tracking.options import MISSING_MODES, PROCESS_MODELS, SCHEMES, TrackerOptions
from handtrack.tracking.tracker import Tracker

KERNEL_MODULES = (fk, ekf, coupling, kernels, baseline, quality, uncertainty)


def dispatchers() -> dict[str, object]:
    """Every numba kernel of ``core``, by qualified name."""
    found = {}
    for module in KERNEL_MODULES:
        for name, obj in vars(module).items():
            if hasattr(obj, "stats") and hasattr(obj, "py_func") and obj.__module__ == module.__name__:
                found[f"{module.__name__}.{name}"] = obj
    return found


def compiled_now() -> list[str]:
    """Kernels this process compiled rather than loaded from the cache."""
    return sorted(name for name, d in dispatchers().items() if d.stats.cache_misses)


def warm_up(seed: int = 0) -> None:
    """Run every kernel once (see the module docstring); a few seconds when the cache is warm."""
    model = make_subject(seed)
    kin = HandKinematics(model)
    rng = np.random.default_rng(seed)
    obs, _ = observe(kin, calibration_trajectory(rng, 10.0), rng)
    calibration = [MarkerData(MARKER_LABELS, RATE_HZ, obs, "warm-up calibration")]
    fitted = calibrate(subject_of(model), calibration, max_frames=24).model  # few frames: the kernels, not the fit
    obs, _ = observe(kin, grasp_trajectory(rng)[:360], rng)
    index = [MARKER_INDEX[lab] for lab in digit_marker_labels("I")]
    obs[100:160, index] = np.nan  # a whole digit hidden for 0.5 s: re-initialised when it returns
    obs[200, MARKER_INDEX["M_PIP"]] += 40.0  # a ghost sample for the gate
    data = MarkerData(MARKER_LABELS, RATE_HZ, obs, "warm-up trial")
    for scheme in SCHEMES:
        for process in PROCESS_MODELS:
            for missing in MISSING_MODES:
                track(fitted, data, TrackerOptions(scheme=scheme, process=process, missing=missing))
    result = track(fitted, data, smooth=True)
    result.positions(fitted)
    tracker = Tracker(fitted, RATE_HZ)
    for frame in data.points[:3]:
        tracker.step(frame)
    vis = data.visible()
    FramewiseSolver(kin, *state_bounds()).solve(result.states[0], np.where(vis[0, :, None], obs[0], 0.0), vis[0])


def main() -> int:
    t0 = time.perf_counter()
    warm_up()
    fresh = compiled_now()
    what = f"compiled {len(fresh)} into the cache" if fresh else "all loaded from the cache"
    print(f"numba kernels: {what} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
