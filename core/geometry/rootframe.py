"""The root frame from forearm markers other than the bracelet: geometry learned in calibration.

The bracelet is a rectangle of known size, so its frame follows from the labels. Any other set of
3 or more markers rigid on the forearm (e.g. the radial and ulnar styloids and the epicondyles)
has an unknown geometry. It is learned from the calibration trials:

1. **template** — a generalised Procrustes average: rigid-fit a template to every frame, express
   the frame's markers in it, take the median, repeat. The per-frame fit residual says how rigid
   the markers really are (skin over a pronating forearm is not a bracelet).
2. **axes** — the model's root axes (``x`` ulnar, ``y`` distal, ``z`` dorsal for a right hand;
   mirrored for a left) come from the hand itself, seen from the template: ``y`` along the
   forearm (the template's long axis, when it has one, else towards the knuckles), ``x`` from
   the index to the little-finger MCP marker, ``z`` from the hand's side. So the wrist angles
   are zero with the hand in line with the forearm, as with a bracelet.
3. **origin** — the template centroid until the wrist centre is fitted (``wrist``); if no part of
   the trials turns the wrist, a typical place just distal of the most distal forearm markers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtrack.geometry.rigid import BraceletFrames, rigid_fit
from handtrack.model.kinematics import MIRROR
from handtrack.model.layout import DIGIT_MARKER_LABELS

_MCP = {d: DIGIT_MARKER_LABELS.index(f"{d}_MCP") for d in "IMRL"}  # rows in the 20 digit markers


class RootFrameError(ValueError):
    """The forearm markers cannot carry a root frame; the message says why."""


@dataclass(frozen=True)
class RootTemplate:
    labels: tuple[str, ...]
    canonical_mm: np.ndarray  # (K, 3) marker positions in canonical root axes, origin at their centroid
    frame_rms_mm: np.ndarray  # (T,) rigid-fit residual per frame (NaN: fewer than 3 markers)
    fallback_wrist_mm: np.ndarray  # (3,) canonical; used when no still-finger wrist motion exists


def root_frames(root_lab: np.ndarray, template_canonical: np.ndarray, hand: str) -> BraceletFrames:
    """Per-frame root frame from root markers (T, K, 3) and their canonical template (K, 3)."""
    mirror = np.eye(3) if hand == "right" else MIRROR
    rot, trans, res, ok = rigid_fit(template_canonical @ mirror, root_lab)
    return BraceletFrames(rot, trans, res, ok, mirror)


def _to_local(rot: np.ndarray, trans: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return np.einsum("tji,tkj->tki", rot, pts - trans[:, None])


def learn_root_template(
    labels: tuple[str, ...], root_lab: np.ndarray, digits_lab: np.ndarray, hand: str, iterations: int = 4
) -> RootTemplate:
    """Learn the template and canonical axes from root markers (T, K, 3) and digit markers (T, 20, 3)."""
    full = np.flatnonzero(np.isfinite(root_lab).all(axis=(1, 2)))
    if len(full) == 0:
        raise RootFrameError(f"no frame shows all of the forearm markers {', '.join(labels)} together")
    ref = root_lab[full[len(full) // 2]]
    tmpl = ref - ref.mean(axis=0)
    for _ in range(iterations):
        rot, trans, res, ok = rigid_fit(tmpl, root_lab)
        local = _to_local(rot[ok], trans[ok], root_lab[ok])
        tmpl = np.nanmedian(local, axis=0)
        tmpl = tmpl - tmpl.mean(axis=0)
    rot, trans, res, ok = rigid_fit(tmpl, root_lab)
    _, s, vt = np.linalg.svd(tmpl)
    if s[1] < 5.0:
        raise RootFrameError(
            f"the forearm markers {', '.join(labels)} lie on one line; a root frame needs 3 not in a line"
        )
    dig = _to_local(rot[ok], trans[ok], digits_lab[ok])
    with np.errstate(all="ignore"):
        knuckles = np.nanmedian(np.nanmean(dig[:, list(_MCP.values())], axis=1), axis=0)
        index_mcp = np.nanmedian(dig[:, _MCP["I"]], axis=0)
        little_mcp = np.nanmedian(dig[:, _MCP["L"]], axis=0)
    if not (np.isfinite(knuckles).all() and np.isfinite(index_mcp).all() and np.isfinite(little_mcp).all()):
        raise RootFrameError("the index and little-finger MCP markers are never seen with the forearm markers")
    if s[0] >= 2.0 * s[1]:  # elongated along the forearm (e.g. styloids and epicondyles)
        y = vt[0] * np.sign(vt[0] @ knuckles)
    else:
        y = knuckles / np.linalg.norm(knuckles)
    x = little_mcp - index_mcp  # radial -> ulnar
    x = x - (x @ y) * y
    if np.linalg.norm(x) < 5.0:
        raise RootFrameError("the index and little-finger MCP markers line up with the forearm; cannot orient it")
    x /= np.linalg.norm(x)
    z = np.cross(x, y) if hand == "right" else -np.cross(x, y)  # dorsal (a left hand is the mirror image)
    axes = np.column_stack([x, y, z])
    canonical = tmpl @ axes
    distal = canonical[canonical[:, 1] >= canonical[:, 1].max() - 25.0]
    fallback = distal.mean(axis=0) + np.array([0.0, 10.0, -5.0])
    res = np.where(ok, res, np.nan)
    return RootTemplate(tuple(labels), canonical, res, fallback)


PLACEMENT_TOL_MM = 4.0  # forearm marker distances that differ more between trials mean a new placement


def placement_groups(root_trials: list[np.ndarray], tol_mm: float = PLACEMENT_TOL_MM) -> list[list[int]]:
    """Group trials (each (T, K, 3) root markers) whose marker-to-marker distances agree within ``tol_mm``.

    Skin markers are stuck on anew for each session; distances between them (median over each
    trial) tell placements apart without knowing the geometry. Returns lists of trial indices.
    """
    dists = []
    for pts in root_trials:
        d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=3)
        with np.errstate(all="ignore"):
            dists.append(np.nanmedian(d, axis=0))
    groups: list[list[int]] = []
    for i, d in enumerate(dists):
        for g in groups:
            if np.nanmax(np.abs(d - dists[g[0]])) <= tol_mm:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups
