"""Wrist centre of rotation from still-finger frames (functional pivot fit).

Frames in which the whole hand (all 20 digit markers) moves as one rigid body relative to the
bracelet are found automatically; over those, every digit marker is rigid on the palm, so the
palm's motion relative to the bracelet is a pure rotation about the wrist centre ``w``:
``m_t = R_t m_ref + t_t`` with ``w = R_t w + t_t``, solved by linear least squares (the
constrained formulation of Chang & Pollard 2007 reduces to this for a rigid point cloud).
Finger motion elsewhere in the trial cannot bias it, because those frames are not used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtrack.geometry.rigid import rigid_fit


@dataclass(frozen=True)
class WristFit:
    centre_mm: np.ndarray  # (3,) in canonical bracelet coordinates
    residual_mm: float  # RMS of (I - R_t) w - t_t over the frames used
    frames: np.ndarray  # indices of the still-finger frames used
    range_deg: float  # largest rotation of the palm among those frames
    reference: int


def still_frames(
    digits: np.ndarray, tol_mm: float = 1.5, candidates: int = 40
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Largest set of frames whose digit markers (T, K, 3) are a rigid copy of one reference frame.

    Candidates are scored on every 4th frame; the winner's members are then found on all frames.
    """
    full = np.flatnonzero(np.isfinite(digits).all(axis=(1, 2)))
    if len(full) == 0:
        return -1, np.array([], int), np.empty((0, 3, 3)), np.empty((0, 3))
    sub = digits[::4]
    best, best_count = -1, -1
    for c in full[np.linspace(0, len(full) - 1, min(candidates, len(full))).astype(int)]:
        _, _, res, ok = rigid_fit(digits[c], sub)
        count = int((ok & (res < tol_mm)).sum())
        if count > best_count:
            best, best_count = int(c), count
    ref = best
    _, _, res, ok = rigid_fit(digits[ref], digits)
    members = np.flatnonzero(ok & (res < tol_mm))
    rot, trans, _, _ = rigid_fit(digits[ref], digits[members])
    return ref, members, rot, trans


def fit_wrist_centre(digits: np.ndarray, min_range_deg: float = 15.0) -> WristFit | None:
    """Pivot fit over still-finger frames; None when they do not turn the wrist enough."""
    ref, members, rot, trans = still_frames(digits)
    if len(members) < 10:
        return None
    angles = np.degrees(np.arccos(np.clip((np.trace(rot, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    if angles.max() < min_range_deg:
        return None
    a = (np.eye(3)[None] - rot).reshape(-1, 3)
    b = trans.reshape(-1)
    w, *_ = np.linalg.lstsq(a, b, rcond=None)
    resid = float(np.sqrt(np.mean(((a @ w - b).reshape(-1, 3) ** 2).sum(axis=1))))
    return WristFit(w, resid, members, float(angles.max()), ref)
