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

from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import DIGITS
from handtrack.model.params import HandModel

MISFIT_FACTOR = 3.0
MISFIT_MIN_MM = 3.0
MISFIT_FRAMES = 3


def misfit_distances(model: HandModel) -> np.ndarray:
    """(D,) per digit the RMS distance of its markers from the model above which it misfits: ``MISFIT_FACTOR``
    times its calibrated level (the calibration's residual, in the model) and ``MISFIT_MIN_MM`` above it."""
    ms = model.marker_set
    fit = model.meta.get("marker_residual_mm", {}) if isinstance(model.meta, dict) else {}
    out = []
    for d in DIGITS:
        level = float(np.mean([float(fit.get(ms.labels[r], 0.0)) for r in ms.digit_rows(d)]))
        out.append(max(MISFIT_FACTOR * level, level + MISFIT_MIN_MM))
    return np.array(out)


class FrameQuality:
    """Per-frame fit error and flags for one model's marker set; frames come in order, in blocks."""

    def __init__(self, model: HandModel) -> None:
        self.kin = HandKinematics(model)
        ms = model.marker_set
        self.labels = ms.labels
        self.n = len(self.labels)
        rows = [list(ms.digit_rows(d)) for d in DIGITS]
        width = max(len(r) for r in rows)
        self.digit_rows = np.array([r + [-1] * (width - len(r)) for r in rows], dtype=np.int64)
        self.misfit_mm = misfit_distances(model)
        self._over = np.zeros(len(DIGITS), dtype=np.int64)

    def block(
        self,
        states: np.ndarray,
        z: np.ndarray,
        gated: np.ndarray,
        events: list[list[str]],
        points: np.ndarray | None = None,
    ) -> tuple[np.ndarray, list[str]]:
        """``fit_rms_mm`` (k,; NaN where no marker is seen or not tracked) and ``flags`` (k,) of the next
        k frames: states (k, 29; NaN rows before tracking), markers ``z`` (k, M, 3), ``gated`` (k, M) samples
        the gate rejected, ``events`` the tracker's own flags per frame (``reinit:D``); ``points`` (k, P, 3),
        the model's points at the states if the caller has them already."""
        tracked = np.isfinite(states).all(axis=1)
        if points is None:
            points = np.full((len(states), len(self.kin.point_names), 3), np.nan)
            if tracked.any():
                points[tracked] = self.kin.points_many(states[tracked])  # one compiled pass
        fit = np.empty(len(states))
        misfit = np.zeros((len(states), len(DIGITS)), dtype=np.bool_)
        _block_fit(points, z, tracked, self.n, self.digit_rows, self.misfit_mm, MISFIT_FRAMES, self._over, fit, misfit)
        flags = [";".join(e) for e in events]
        for t in np.flatnonzero(tracked & (misfit.any(axis=1) | gated.any(axis=1))):  # few frames: spelt out
            fl = list(events[t]) + [f"misfit:{DIGITS[d]}" for d in np.flatnonzero(misfit[t])]
            flags[t] = ";".join(fl + [f"gated:{self.labels[r]}" for r in np.flatnonzero(gated[t])])
        return fit, flags


@numba.njit(cache=True, nogil=True)
def _block_fit(points, z, tracked, n, digit_rows, misfit_mm, frames, over, fit, misfit) -> None:
    """Per frame: RMS distance of the seen markers from the model (NaN: none seen, or not tracked), and
    which digits have run above their misfit level for ``frames`` frames (``over`` carries the runs)."""
    for t in range(points.shape[0]):
        fit[t] = np.nan
        if not tracked[t]:
            continue
        for d in range(digit_rows.shape[0]):
            dsum, dn = 0.0, 0
            for k in range(digit_rows.shape[1]):
                r = digit_rows[d, k]
                if r < 0:
                    continue
                e2 = (points[t, r, 0] - z[t, r, 0]) ** 2 + (points[t, r, 1] - z[t, r, 1]) ** 2
                e2 += (points[t, r, 2] - z[t, r, 2]) ** 2
                if e2 == e2:
                    dsum += e2
                    dn += 1
            over[d] = over[d] + 1 if dn >= 2 and np.sqrt(dsum / dn) > misfit_mm[d] else 0
            misfit[t, d] = over[d] >= frames
        total, count = 0.0, 0
        for r in range(n):
            e2 = (points[t, r, 0] - z[t, r, 0]) ** 2 + (points[t, r, 1] - z[t, r, 1]) ** 2
            e2 += (points[t, r, 2] - z[t, r, 2]) ** 2
            if e2 == e2:
                total += e2
                count += 1
        if count:
            fit[t] = np.sqrt(total / count)


def trial_quality(
    model: HandModel, states: np.ndarray, points: np.ndarray, gated: np.ndarray, events: list[list[str]]
) -> tuple[np.ndarray, tuple[str, ...]]:
    """``fit_rms_mm`` (T,) and ``flags`` (T,) of a tracked trial (states NaN where not tracked)."""
    fit, flags = FrameQuality(model).block(states, points, gated, events)
    return fit, tuple(flags)
