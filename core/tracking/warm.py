"""Importing this module loads HandTrack's compiled tracking kernels (a fork server's preload: every
worker forked from it starts with them loaded, instead of loading them from numba's cache itself)."""

from __future__ import annotations

import numpy as np

from handtrack.io.markerdata import MarkerData
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import N_STATES
from handtrack.simulate.subject import make_subject
from handtrack.tracking import batch, files  # noqa: F401  (what the workers run)
from handtrack.tracking.api import track


def load_kernels() -> None:
    """Track a few synthetic frames: the filter, the frame-wise solver, the fit and the positions."""
    model = make_subject(0)
    kin = HandKinematics(model)
    z = kin.points(np.zeros(N_STATES))[: kin.n_markers]
    frames = np.repeat(z[None], 6, axis=0)
    frames[3, -1] = np.nan
    result = track(model, MarkerData(model.marker_set.labels, 100.0, frames, "warm-up"))
    result.positions(model)


load_kernels()
