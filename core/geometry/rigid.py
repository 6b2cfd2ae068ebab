"""Per-frame geometry of the paper's calibration (Section II.C, after Cerveri et al. 2007).

All functions are vectorised over frames. Positions are mm. "Canonical" coordinates are those
of a right hand: a left hand's data are mirrored (x -> -x) once they are in the bracelet frame,
so everything downstream treats one chirality.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtrack.model.kinematics import MIRROR
from handtrack.model.layout import digit_marker_labels


def bracelet_template(length_mm: float, width_mm: float) -> np.ndarray:
    """WR1..WR4 about the rectangle centre in canonical bracelet coordinates (x ulnar, y distal)."""
    hl, hw = 0.5 * length_mm, 0.5 * width_mm
    return np.array([[-hl, hw, 0.0], [hl, hw, 0.0], [hl, -hw, 0.0], [-hl, -hw, 0.0]])


def rigid_fit(template: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares rigid fit (Kabsch) of ``template`` (K, 3) to ``observed`` (T, K, 3) per frame.

    Missing observed points (NaN) are left out frame by frame; a frame needs 3 points.
    Returns rotation (T, 3, 3), translation (T, 3) with ``obs ~ R @ template + t``, the RMS
    residual (T,) and a validity mask (T,).
    """
    n = observed.shape[0]
    vis = np.isfinite(observed).all(axis=2)
    w = vis.astype(float)
    cnt = w.sum(axis=1)
    ok = cnt >= 3
    obs = np.where(vis[..., None], observed, 0.0)
    safe = np.maximum(cnt, 1.0)[:, None]
    cen_o = obs.sum(axis=1) / safe
    cen_t = (w @ template) / safe
    a = (template[None] - cen_t[:, None]) * w[..., None]
    b = (obs - cen_o[:, None]) * w[..., None]
    h = np.einsum("tki,tkj->tij", a, b)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("tij,tjk->tik", vt.transpose(0, 2, 1), u.transpose(0, 2, 1))))
    fix = np.ones((n, 3))
    fix[:, 2] = d
    rot = np.einsum("tji,tj,tkj->tik", vt, fix, u)  # V diag(1,1,d) U^T
    trans = cen_o - np.einsum("tij,tj->ti", rot, cen_t)
    pred = np.einsum("tij,kj->tki", rot, template) + trans[:, None]
    res = np.sqrt(np.nansum(np.where(vis, ((pred - observed) ** 2).sum(axis=2), 0.0), axis=1) / safe[:, 0])
    rot[~ok] = np.nan
    trans[~ok] = np.nan
    res[~ok] = np.nan
    return rot, trans, res, ok


@dataclass(frozen=True)
class BraceletFrames:
    """Bracelet frame per frame: lab = R @ (M @ canonical) + t, M the mirror for a left hand."""

    rot: np.ndarray  # (T, 3, 3)
    centre: np.ndarray  # (T, 3)
    rms_mm: np.ndarray  # (T,)
    valid: np.ndarray  # (T,)
    mirror: np.ndarray  # (3, 3)

    def to_canonical(self, points: np.ndarray) -> np.ndarray:
        """Lab points (T, K, 3) -> canonical bracelet coordinates (T, K, 3)."""
        local = np.einsum("tji,tkj->tki", self.rot, points - self.centre[:, None])
        return local @ self.mirror  # the mirror is its own inverse and transpose


def bracelet_frames(bracelet_lab: np.ndarray, length_mm: float, width_mm: float, hand: str) -> BraceletFrames:
    mirror = np.eye(3) if hand == "right" else MIRROR
    template = bracelet_template(length_mm, width_mm) @ mirror
    rot, trans, res, ok = rigid_fit(template, bracelet_lab)
    return BraceletFrames(rot, trans, res, ok, mirror)


@dataclass(frozen=True)
class DigitFrames:
    """Per-frame geometric estimates for one digit (canonical bracelet coordinates)."""

    centres: np.ndarray  # (T, 4, 3): base joint, next two joints, fingertip centre
    plane_normal: np.ndarray  # (T, 3): flexion axis direction (x of the digit frames)
    plane_rms_mm: np.ndarray  # (T,) distance of the 4 markers from their plane
    lengths_mm: np.ndarray  # (T, 3)
    valid: np.ndarray  # (T,) all four markers present


def _normalize(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):  # frames with missing markers give NaN
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def digit_geometry(
    markers: np.ndarray, radii_mm: np.ndarray, dorsal_ref: np.ndarray, iterations: int = 6
) -> DigitFrames:
    """The paper's per-frame geometric method for one digit.

    ``markers`` (T, 4, 3) proximal to distal, ``radii_mm`` (4,) the marker distance from its joint
    (thickness / 2 + marker height), ``dorsal_ref`` (T, 3) a direction on the dorsal side, used only
    to orient the plane. Each frame: fit the digit plane to the 4 markers, project them, then
    displace each marker palmar by its radius, perpendicular to the mean direction of the two
    segments meeting at the joint (the skin-stretch model puts the marker on that bisector);
    segment directions start as the marker-to-marker lines and are refined a few times from the
    centres found. The base joint uses its distal segment only.
    """
    vis = np.isfinite(markers).all(axis=(1, 2))
    m = np.where(np.isfinite(markers), markers, 0.0)
    cen = m.mean(axis=1)
    _, s, vt = np.linalg.svd(m - cen[:, None])
    normal = vt[:, 2]
    rms = s[:, 2] / 2.0  # sqrt(sum of squared distances / 4)
    e1 = _normalize(m[:, 3] - m[:, 0])
    e1 = _normalize(e1 - np.einsum("ti,ti->t", e1, normal)[:, None] * normal)
    e2 = np.cross(normal, e1)
    flip = np.einsum("ti,ti->t", e2, dorsal_ref) < 0
    e2[flip] *= -1
    normal = np.cross(e1, e2)  # x = y cross z of the digit frame
    proj = m - np.einsum("tki,ti->tk", m - cen[:, None], normal)[..., None] * normal[:, None]

    def palmar(direction: np.ndarray) -> np.ndarray:  # in-plane normal pointing palmar
        return np.cross(direction, normal)

    seg = _normalize(np.diff(proj, axis=1))  # (T, 3, 3) marker-line directions
    for _ in range(iterations):
        centres = np.empty_like(proj)
        centres[:, 0] = proj[:, 0] + radii_mm[0] * palmar(seg[:, 0])
        for j in (1, 2):
            centres[:, j] = proj[:, j] + radii_mm[j] * palmar(_normalize(seg[:, j - 1] + seg[:, j]))
        centres[:, 3] = proj[:, 3] + radii_mm[3] * palmar(seg[:, 2])
        seg = _normalize(np.diff(centres, axis=1))
    lengths = np.linalg.norm(np.diff(centres, axis=1), axis=2)
    centres[~vis] = np.nan
    lengths[~vis] = np.nan
    rms[~vis] = np.nan
    return DigitFrames(centres, normal, rms, lengths, vis)


def marker_flexion_deg(
    points: np.ndarray,
    labels: tuple[str, ...],
    d: str,
    hand: str,
    wrist: np.ndarray | None = None,
    in_plane: bool = True,
) -> dict[str, np.ndarray]:
    """Signed angle (deg) between the marker lines before and after each middle joint of digit ``d``.

    Only markers, no model. With ``wrist`` (T, 3), a wrist point (e.g. midway between the styloid markers),
    a finger's MCP too: the angle between the wrist-to-MCP line and the next one, as the study's
    wrist-MCP-PIP-DIP-tip lines (not the thumb's TM, a joint of three angles).

    A finger's angle is measured in its flexion plane (``in_plane``, the default): both lines projected onto
    the plane normal to the radial direction (index MCP marker minus little MCP marker), so a sideways kink
    between two lines (a marker off the digit's dorsal line, a little abduction) is not read as flexion. The
    plain 3-D angle between the lines (``in_plane=False``, the study's own figure) has no sign of its own:
    signed by its flexion component it jumps from -k to +k wherever the flexion component crosses zero under a
    sideways kink k, so a straight joint with a 6 deg kink reads as a joint that moved 12 deg (real trials: a
    resting DIP whose 3-D angle spans 3 deg read as 17 deg signed).

    Sign: a finger flexes palmar, so the turn from the proximal to the distal line is about the radial
    direction for a right hand and the ulnar one for a left; the thumb (always the 3-D angle: its flexion axes
    are not the palm's) flexes towards the palm, so a positive angle bends its distal line towards the middle of
    the middle and ring MCP markers.
    """
    idx = {lab: i for i, lab in enumerate(labels)}
    m = [points[:, idx[lab]] for lab in digit_marker_labels(d)]
    names = ["T_MCP_flex", "T_IP_flex"] if d == "T" else [f"{d}_PIP_flex", f"{d}_DIP_flex"]
    if wrist is not None and d != "T":  # the thumb's TM is no hinge: the wrist-TM-MCP angle mixes its three angles
        m = [np.asarray(wrist, float)] + m
        names = [f"{d}_MCP_flex"] + names
    radial = _normalize(points[:, idx["I_MCP"]] - points[:, idx["L_MCP"]]) * (1 if hand == "right" else -1)
    palm = 0.5 * (points[:, idx["M_MCP"]] + points[:, idx["R_MCP"]])
    out = {}
    for k, name in enumerate(names):
        a, b = m[k + 1] - m[k], m[k + 2] - m[k + 1]
        if d != "T" and in_plane:  # the signed angle about the flexion axis between the projected lines
            a = a - np.einsum("ti,ti->t", a, radial)[:, None] * radial
            b = b - np.einsum("ti,ti->t", b, radial)[:, None] * radial
            out[name] = np.degrees(
                np.arctan2(np.einsum("ti,ti->t", np.cross(a, b), radial), np.einsum("ti,ti->t", a, b))
            )
            continue
        cos = np.einsum("ti,ti->t", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
        if d == "T":
            ahat = a / np.linalg.norm(a, axis=1, keepdims=True)
            bend = b - np.einsum("ti,ti->t", b, ahat)[:, None] * ahat
            sign = np.sign(np.einsum("ti,ti->t", bend, palm - m[k + 1]))
        else:
            sign = np.sign(np.einsum("ti,ti->t", np.cross(a, b), radial))
        out[name] = sign * angle
    return out
