"""How well each frame's estimate fits its markers: ``fit_rms_mm`` and ``flags`` of interfaces.md.

``fit_rms_mm`` is the RMS distance, over the markers seen in the frame, between each measured
marker and where the estimated model puts it. ``flags`` names what was unusual: a digit
re-initialised (``reinit:T``), a digit whose markers the model no longer fits (``misfit:M``:
its RMS residual over ``MISFIT_FRAMES`` frames running above ``MISFIT_FACTOR`` times its
calibrated level and at least ``MISFIT_MIN_MM`` above it), samples the gate rejected
(``gated:I_TIP``). One object per trial, fed frame by frame by every frame loop.
"""

from __future__ import annotations

import numba
import numpy as np

from core.model.kinematics import HandKinematics
from core.model.layout import DIGITS
from core.model.params import HandModel

MISFIT_FACTOR = 3.0
MISFIT_MIN_MM = 3.0
MISFIT_FRAMES = 3


class FrameQuality:
    """Per-frame fit error and flags for one model's marker set."""

    def __init__(self, model: HandModel) -> None:
        self.kin = HandKinematics(model)
        ms = model.marker_set
        self.labels = ms.labels
        self.n = len(self.labels)
        self.digit_rows = np.array([ms.digit_rows(d) for d in DIGITS], dtype=np.int64)
        fit = model.meta.get("marker_residual_mm", {}) if isinstance(model.meta, dict) else {}
        level = np.array([float(fit.get(lab, 0.0)) for lab in self.labels])  # calibrated RMS distance per marker
        self.misfit_mm = np.array([max(MISFIT_FACTOR * float(level[r].mean()), float(level[r].mean()) + MISFIT_MIN_MM)
                                   for r in self.digit_rows])  # fmt: skip
        self._over = np.zeros(len(DIGITS), dtype=np.int64)

    def frame(
        self,
        x: np.ndarray | None,
        z: np.ndarray,
        gated: np.ndarray | None = None,
        events: list[str] | None = None,
        points: np.ndarray | None = None,
    ) -> tuple[float, str]:
        """(fit_rms_mm or NaN, flags) of one frame: state ``x`` (None before tracking), markers ``z`` (M, 3).

        ``gated`` (M,) bool marks samples the gate rejected; ``events`` are the tracker's own flags
        for the frame (``reinit:D``); ``points``, the model's points at ``x`` if the caller has them already.
        """
        if x is None:
            return float("nan"), ";".join(events or [])
        pts = self.kin.points(x) if points is None else points
        rms = _frame_fit(pts, z, self.n, self.digit_rows, self.misfit_mm, self._over)
        flags = list(events or [])
        if (self._over >= MISFIT_FRAMES).any():
            flags += [f"misfit:{DIGITS[d]}" for d in np.flatnonzero(self._over >= MISFIT_FRAMES)]
        if gated is not None and gated.any():
            flags += [f"gated:{self.labels[r]}" for r in np.flatnonzero(gated)]
        return rms, ";".join(flags)


@numba.njit(cache=True, nogil=True)
def _frame_fit(points, z, n, digit_rows, misfit_mm, over) -> float:
    """RMS distance of the seen markers from the model's (NaN: none seen); updates each digit's misfit run."""
    total, count = 0.0, 0
    for d in range(digit_rows.shape[0]):
        dsum, dn = 0.0, 0
        for k in range(digit_rows.shape[1]):
            r = digit_rows[d, k]
            e2 = (points[r, 0] - z[r, 0]) ** 2 + (points[r, 1] - z[r, 1]) ** 2 + (points[r, 2] - z[r, 2]) ** 2
            if e2 == e2:
                dsum += e2
                dn += 1
        over[d] = over[d] + 1 if dn >= 2 and np.sqrt(dsum / dn) > misfit_mm[d] else 0
    for r in range(n):
        e2 = (points[r, 0] - z[r, 0]) ** 2 + (points[r, 1] - z[r, 1]) ** 2 + (points[r, 2] - z[r, 2]) ** 2
        if e2 == e2:
            total += e2
            count += 1
    return np.sqrt(total / count) if count else np.nan


def trial_quality(
    model: HandModel, states: np.ndarray, points: np.ndarray, gated: np.ndarray, events: list[list[str]]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """``fit_rms_mm`` (T,) and ``flags`` (T,) of a tracked trial (states NaN where not tracked)."""
    q = FrameQuality(model)
    tracked = np.isfinite(states).all(axis=1)
    model_points = np.full((len(states), len(q.kin.point_names), 3), np.nan)
    if tracked.any():
        model_points[tracked] = q.kin.points_many(states[tracked])  # one compiled pass, not one call a frame
    fit = np.full(len(states), np.nan)
    flags = []
    for t in range(len(states)):
        x = states[t] if tracked[t] else None
        fit[t], fl = q.frame(x, points[t], gated[t], events[t], model_points[t])
        flags.append(fl)
    return fit, tuple(flags)
