"""Calibration: a subject-specific hand model from caliper thicknesses and calibration trial(s).

Pipeline (Section II.C of Fu & Santello 2010, then a refinement):

1. root frame per frame: rigid fit of the known bracelet rectangle (3 of 4 markers suffice), or
   of other forearm markers whose geometry and axes are learned first (``rootframe``);
2. digit geometry per frame by the geometric method (``geometry.digit_geometry``);
3. wrist centre by a pivot fit over automatically found still-finger frames (``wrist``);
4. an initial model from robust (median) averages of the per-frame geometry, then a bundle
   adjustment of the whole model over up to ``max_frames`` frames (``fit``);
5. the quality report (``quality``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from core.calibration import fit
from core.calibration.errors import DIGIT_INDEX, CalibrationError, check_handedness
from core.calibration.geometry import bracelet_template, digit_geometry
from core.calibration.quality import Check, QualityReport, grade
from core.calibration.rootframe import (
    PLACEMENT_TOL_MM,
    RootFrameError,
    learn_root_template,
    placement_groups,
    root_frames,
)
from core.calibration.subject import Subject
from core.calibration.thickness import ESTIMATED_KEY, estimate_for, estimated_labels
from core.calibration.wrist import fit_wrist_centre
from core.io.markerdata import MarkerData
from core.model.kinematics import HandKinematics
from core.model.layout import (
    DIGIT_NAMES,
    DIGITS,
    FINGERS,
    STATE_NAMES,
    MarkerSet,
    digit_marker_labels,
)
from core.model.params import DigitGeometry, HandModel

MIN_DURATION_S = 2.0
_X = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class CalibrationResult:
    model: HandModel
    report: QualityReport
    frames_used: int
    frames_total: int
    frame_index: np.ndarray  # frames of the (concatenated) trials used in the model fit
    angles_rad: np.ndarray  # (frames_used, 23) fitted wrist and digit angles at those frames
    subject: Subject | None = None  # the subject as used (estimated thicknesses filled in)


ROOT_RIGID_MM = (1.5, 3.0)  # forearm-marker rigid-fit residual (median per trial): pass / warn limits


def _digit_idx(d: str) -> list[int]:
    """A digit's 4 markers in the block of 20 digit markers."""
    return [DIGIT_INDEX[lab] for lab in digit_marker_labels(d)]


def _label_checks(can: np.ndarray) -> list[Check]:
    checks = []
    for d in DIGITS:
        m = can[:, _digit_idx(d)]
        dist = np.linalg.norm(m - m[:, :1], axis=2)
        ok = np.isfinite(dist).all(axis=1)
        steps = np.diff(dist[ok], axis=1) > 0  # (T, 3): each further marker farther from the base
        frac = 100.0 * float(steps.all(axis=1).mean()) if ok.any() else float("nan")
        verdict = grade(frac, 90, 75, True)
        hint = ""
        if verdict != "pass":
            labels = digit_marker_labels(d)
            worst = int(np.argmin(steps.mean(axis=0))) if ok.any() else 0
            a, b = (labels[0], labels[1]) if worst == 0 else (labels[worst], labels[worst + 1])
            hint = f"{a} and {b} look swapped or misplaced: check the labels on the {DIGIT_NAMES[d]}"
        checks.append(Check("labels", f"{DIGIT_NAMES[d]} marker order", frac, "%", verdict, hint))
    return checks


def _dorsal_refs(can: np.ndarray) -> dict[str, np.ndarray]:
    """Per digit, a direction on its dorsal side (only used to orient the digit planes)."""
    refs = {}
    for d in FINGERS:  # finger flexion axes stay near the bracelet's long axis: z = x cross y
        idx = _digit_idx(d)
        refs[d] = np.cross(_X, can[:, idx[3]] - can[:, idx[0]])
    thumb = can[:, _digit_idx("T")].mean(axis=1)
    palm = can[:, [DIGIT_INDEX[f"{d}_MCP"] for d in FINGERS]].mean(axis=1)
    refs["T"] = thumb - palm  # the thumb's nail faces away from the palm
    return refs


def _palm_from_bases(bases: dict[str, np.ndarray], wrist: np.ndarray) -> np.ndarray:
    """Rotation of the model's palm frame (2-DoF wrist) pointing y from the wrist at the middle MCP."""
    y = bases["M"] - wrist
    y /= np.linalg.norm(y)
    dev = np.arcsin(np.clip(-y[0], -1, 1))
    flex = np.arctan2(-y[2], y[1])
    return Rotation.from_rotvec(-flex * _X).as_matrix() @ Rotation.from_rotvec([0, 0, dev]).as_matrix()


def _initial_model(
    subject: Subject, geo: dict, wrist_c: np.ndarray, ref: int, root_markers: dict | None
) -> tuple[HandModel, fit.Packing]:
    """Model from median geometry: bases and frames at the reference frame, lengths over all frames."""
    base_ref = {d: geo[d].centres[ref, 0] for d in DIGITS}
    palm = _palm_from_bases(base_ref, wrist_c)
    digits, axes0 = {}, {}
    thumb_rot = None
    for d in DIGITS:
        g = geo[d]
        lengths = np.nanmedian(g.lengths_mm, axis=0)
        base = palm.T @ (base_ref[d] - wrist_c)
        if d == "M":
            base = np.array([0.0, np.linalg.norm(base_ref["M"] - wrist_c), 0.0])
        if d == "T":
            tr = _central_frame(g, ref)
            y = g.centres[tr, 1] - g.centres[tr, 0]
            y /= np.linalg.norm(y)
            x = g.plane_normal[tr] - np.dot(g.plane_normal[tr], y) * y
            x /= np.linalg.norm(x)
            thumb_rot = palm.T @ np.column_stack([x, y, np.cross(x, y)])
            rotvec = Rotation.from_matrix(thumb_rot).as_rotvec()
        else:
            axes0[d] = np.array([0.0, 0.0, 1.0])
            rotvec = np.zeros(3)
        digits[d] = DigitGeometry(tuple(base), tuple(rotvec), tuple(lengths))
    model = HandModel(
        hand="right",
        bracelet_length_mm=subject.bracelet_length_mm or 0.0,
        bracelet_width_mm=subject.bracelet_width_mm or 0.0,
        bracelet_centre_mm=tuple(-wrist_c),
        digits=digits,
        thickness_mm=dict(subject.thickness_mm),
        marker_height_mm=subject.marker_height_mm,
        subject=subject.subject,
        root_markers_mm=root_markers,
    )
    return model, fit.Packing(model, axes0, thumb_rot)


def _central_frame(g, fallback: int) -> int:
    """The frame whose thumb metacarpal pose (direction and plane) is closest to its median over the trials.

    The spherical TM joint has no anatomical zero; its rest frame is the thumb's pose at one
    frame. Taking the most central pose puts the TM angles in the middle of their range over
    the calibration (a rest frame at one end of a wide abduction would push them to the limits).
    """
    y = g.centres[:, 1] - g.centres[:, 0]
    with np.errstate(all="ignore"):
        y = y / np.linalg.norm(y, axis=1, keepdims=True)
    x = g.plane_normal
    ok = g.valid & np.isfinite(y).all(axis=1) & np.isfinite(x).all(axis=1)
    if not ok.any():
        return fallback
    ym, xm = np.median(y[ok], axis=0), np.median(x[ok], axis=0)
    score = np.where(ok, np.nan_to_num(y @ ym) + np.nan_to_num(x @ xm), -np.inf)
    return int(np.argmax(score))


def _pick_frames(ok: np.ndarray, n: int) -> np.ndarray:
    idx = np.flatnonzero(ok)
    if len(idx) <= n:
        return idx
    return idx[np.linspace(0, len(idx) - 1, n).round().astype(int)]


_ROM_THRESHOLDS = {"flex": (40, 20), "abd": (10, 5), "rot": (20, 10), "wrist_dev": (15, 8)}


def _rom_checks(angles_deg: np.ndarray) -> list[Check]:
    checks = []
    for k, name in enumerate(STATE_NAMES[6:]):
        lo, hi = np.percentile(angles_deg[:, k], [2, 98])
        rom = float(hi - lo)
        if name == "wrist_dev":
            good, ok = _ROM_THRESHOLDS["wrist_dev"]
        elif name.startswith("T_TM"):
            good, ok = _ROM_THRESHOLDS["rot"]
        elif name.endswith("abd"):
            good, ok = _ROM_THRESHOLDS["abd"]
        else:
            good, ok = _ROM_THRESHOLDS["flex"]
        verdict = grade(rom, good, ok, True)
        digit = DIGIT_NAMES.get(name[0], "") if name[1] == "_" else ""
        label = f"{digit} {name[2:]}" if digit else name
        hint = (
            ""
            if verdict == "pass"
            else f"{label.replace('_', ' ')} barely moved: repeat the trial moving every joint through its range"
        )
        checks.append(Check("motion", label.replace("_", " "), rom, "deg", verdict, hint))
    return checks


COVERAGE_MIN_DEG = 10.0  # a joint "covered" by a trial moved at least this much in it (2nd-98th percentile)


def _coverage_notes(trials: list[MarkerData], used: np.ndarray, angles_deg: np.ndarray) -> list[str]:
    """One line per trial: the joints whose widest range of motion came from that trial."""
    starts = np.cumsum([0] + [tr.n_frames for tr in trials])
    trial_of = np.searchsorted(starts, used, side="right") - 1
    ranges = np.full((len(trials), angles_deg.shape[1]), np.nan)
    for t in range(len(trials)):
        sel = angles_deg[trial_of == t]
        if len(sel) >= 5:
            lo, hi = np.percentile(sel, [2, 98], axis=0)
            ranges[t] = hi - lo
    lines = []
    for t, tr in enumerate(trials):
        n = int((trial_of == t).sum())
        if np.isnan(ranges[t]).all():
            lines.append(f"coverage: {tr.source}: {n} frames used, too few to say which joints it covered")
            continue
        best = [
            f"{_joint_label(STATE_NAMES[6 + k])} {ranges[t, k]:.0f} deg"
            for k in range(angles_deg.shape[1])
            if np.nanargmax(np.nan_to_num(ranges[:, k], nan=-1.0)) == t and ranges[t, k] >= COVERAGE_MIN_DEG
        ]
        lines.append(f"coverage: {tr.source} ({n} frames used): " + (", ".join(best) or "no joint's widest motion"))
    return lines


def _joint_label(state: str) -> str:
    digit = DIGIT_NAMES.get(state[0], "") if state[1] == "_" else ""
    return (f"{digit} {state[2:]}" if digit else state).replace("_", " ")


def calibrate(subject: Subject, trials: list[MarkerData], max_frames: int = 240) -> CalibrationResult:
    """Fit the subject's hand model from one or more calibration trials (already label-mapped)."""
    if not trials:
        raise CalibrationError("no calibration trial given")
    try:
        ms = MarkerSet.from_labels(trials[0].labels)
    except ValueError:
        raise CalibrationError(
            f"{trials[0].source}: trial must hold the protocol's digit markers in order (use MarkerData.select)"
        ) from None
    for tr in trials:
        if tr.labels != ms.labels:
            raise CalibrationError(
                f"{tr.source}: its markers differ from {trials[0].source}'s; calibrate trials of one marker set"
            )
        if tr.duration_s < MIN_DURATION_S:
            raise CalibrationError(
                f"{tr.source}: trial is {tr.duration_s:.2f} s long; a calibration trial needs at least {MIN_DURATION_S:g} s"
            )
    nroot = len(ms.root)
    checks: list[Check] = []
    root_markers = None
    if ms.is_bracelet:
        if subject.bracelet_length_mm is None or subject.bracelet_width_mm is None:
            raise CalibrationError(
                "the subject file has no bracelet_mm: the WR1-WR4 bracelet needs its length and width"
            )
        template = bracelet_template(subject.bracelet_length_mm, subject.bracelet_width_mm)
        fallback_wrist = np.array([0.0, 30.0, -22.0])  # typical; the bundle adjustment refines it
        root_name = "bracelet"
    else:
        try:
            rt = learn_root_template(
                ms.root,
                np.concatenate([tr.points[:, :nroot] for tr in trials]),
                np.concatenate([tr.points[:, ms.digit_slice] for tr in trials]),
                subject.hand,
            )
        except RootFrameError as exc:
            raise CalibrationError(str(exc)) from None
        template, fallback_wrist = rt.canonical_mm, rt.fallback_wrist_mm
        groups = placement_groups([tr.points[:, :nroot] for tr in trials])
        if len(groups) > 1:
            names = "; ".join(" + ".join(trials[i].source for i in g) for g in groups)
            checks.append(
                Check(
                    "root",
                    "one marker placement",
                    float(len(groups)),
                    "placements",
                    "fail",
                    f"the forearm markers' spacing differs by more than {PLACEMENT_TOL_MM:g} mm between trials, "
                    f"so the markers were placed anew: calibrate each placement on its own ({names})",
                )
            )
        root_markers = {lab: tuple(map(float, p)) for lab, p in zip(ms.root, template)}
        root_name = "forearm"
    can_parts, valid_parts, rms_parts = [], [], []
    for tr in trials:
        bf = root_frames(tr.points[:, :nroot], template, subject.hand)
        can_parts.append(bf.to_canonical(tr.points))
        valid_parts.append(bf.valid)
        rms_parts.append(bf.rms_mm)
        if not bf.valid.any():
            raise CalibrationError(
                f"{tr.source}: fewer than 3 {root_name} markers in every frame; the root frame cannot be found"
            )
        if not ms.is_bracelet:
            rms = float(np.nanmedian(bf.rms_mm))
            v = grade(rms, *ROOT_RIGID_MM, False)
            hint = (
                ""
                if v == "pass"
                else f"the forearm markers {', '.join(ms.root)} do not keep one shape in this trial "
                "(skin over a turning forearm, or markers moved between trials): calibrate each marker "
                "placement on its own, or use markers rigid on the forearm"
            )
            checks.append(Check("root", f"forearm markers rigid: {tr.source}", rms, "mm", v, hint))
    can = np.concatenate(can_parts)
    root_ok = np.concatenate(valid_parts)
    root_rms = np.concatenate(rms_parts)
    can[~root_ok] = np.nan
    dig = can[:, ms.digit_slice]  # the 20 digit markers, canonical root coordinates
    palm_obs = can[:, list(ms.palm_rows)]
    check_handedness(dig, subject.hand)
    checks += _label_checks(dig)
    subject = estimate_for(subject, trials)  # thicknesses flagged as not measured come from these trials
    estimated = estimated_labels(subject)
    if estimated:
        scale = subject.extra[ESTIMATED_KEY].get("hand_scale", float("nan"))
        checks.append(
            Check(
                "subject",
                f"{len(estimated)} thicknesses estimated, not measured",
                float(scale),
                "x nominal",
                "warn",
                "estimated from finger length (a nominal hand scaled); measure them with calipers for joint "
                "centres that follow this subject's own proportions",
            )
        )
    vis = np.isfinite(can).all(axis=2)
    for k, lab in enumerate(ms.labels):
        pct = 100.0 * float(vis[:, k].mean())
        v = grade(pct, 90, 70, True)
        checks.append(
            Check(
                "visibility",
                lab,
                pct,
                "%",
                v,
                "" if v == "pass" else f"{lab} often hidden: check its placement and the camera view",
            )
        )

    # 2. per-frame geometry
    refs = _dorsal_refs(dig)
    geo = {}
    for d in DIGITS:
        labels = digit_marker_labels(d)
        radii = np.array([subject.thickness_mm[lab] / 2 + subject.marker_height_mm for lab in labels])
        geo[d] = digit_geometry(dig[:, _digit_idx(d)], radii, refs[d])
        rms = float(np.nanmedian(geo[d].plane_rms_mm)) if geo[d].valid.any() else float("nan")
        v = grade(rms, 1.5, 3.0, False)
        hint = (
            ""
            if v == "pass"
            else f"the {DIGIT_NAMES[d]}'s markers are not in one plane: check they sit on its midline and are labelled right"
        )
        checks.append(Check("digits", DIGIT_NAMES[d], rms, "mm", v, hint))
    # 3. wrist centre
    wf = fit_wrist_centre(dig)
    notes = []
    if wf is None:
        wrist_c = fallback_wrist
        checks.append(
            Check(
                "wrist",
                "wrist rotation, fingers still",
                0.0,
                "deg",
                "fail",
                "no part of the trial turns the wrist with the fingers still: start the trial with wrist movements only",
            )
        )
        full = np.flatnonzero(np.isfinite(dig).all(axis=(1, 2)))
        if len(full) == 0:
            raise CalibrationError("no frame has all 20 digit markers; cannot calibrate")
        ref = int(full[len(full) // 2])
    else:
        wrist_c, ref = wf.centre_mm, wf.reference
        checks.append(
            Check(
                "wrist",
                "pivot fit residual",
                wf.residual_mm,
                "mm",
                grade(wf.residual_mm, 2.0, 4.0, False),
                "" if wf.residual_mm <= 2 else "the hand was not rigid during the wrist-only movements",
            )
        )
        v = grade(wf.range_deg, 30, 15, True)
        checks.append(
            Check(
                "wrist",
                "wrist rotation, fingers still",
                wf.range_deg,
                "deg",
                v,
                ""
                if v == "pass"
                else "move the wrist further (flexion-extension and deviation) with the fingers still",
            )
        )
        notes.append(f"wrist centre from {len(wf.frames)} still-finger frames")

    # 4. initial model, frame-wise angles, bundle adjustment
    model0, packing = _initial_model(subject, geo, wrist_c, ref, root_markers)
    usable = np.isfinite(dig).all(axis=(1, 2)) & root_ok
    frames = _pick_frames(usable, max_frames)
    if len(frames) < 20:
        raise CalibrationError(
            f"only {len(frames)} frames have every digit marker; the trial needs more visible frames"
        )
    obs = dig[frames]
    angles0, _ = fit.solve_angles(model0, obs, np.zeros(fit.N_ANGLES))
    if ms.palm:  # palm markers: first guess from the digit-only angles, then unknowns of the fit
        palm_mm = _palm_positions(model0, angles0, palm_obs[frames], ms.palm)
        missing = [lab for lab in ms.palm if lab not in palm_mm]
        if missing:
            raise CalibrationError(f"palm marker(s) {', '.join(missing)} never seen with the digit markers")
        model0 = replace(model0, palm_markers_mm=palm_mm)
        packing = fit.Packing(model0, packing.abd_axis0, packing.thumb_rot0)
        obs = np.concatenate([obs, palm_obs[frames]], axis=1)
        angles0, _ = fit.solve_angles(model0, obs, angles0[0])
    ba = fit.bundle_adjust(packing, obs, angles0)
    frame_rms = np.sqrt(np.nanmean(ba.residual_mm**2, axis=1))
    keep = frame_rms <= max(3.0 * np.median(frame_rms), 2.5)
    if not keep.all():
        notes.append(f"{int((~keep).sum())} outlying frames left out of the model fit")
        ba = fit.bundle_adjust(_repack(packing, ba), obs[keep], ba.angles[keep], iterations=8)
    for lab, col in zip(ms.palm, range(20, 20 + len(ms.palm))):
        rms = float(np.sqrt(np.nanmean(ba.residual_mm[:, col] ** 2)))
        v = grade(rms, 2.0, 4.0, False)
        hint = "" if v == "pass" else f"{lab} does not stay rigid on the palm: check its placement"
        checks.append(Check("model", f"palm marker {lab} residual", rms, "mm", v, hint))
    for d in DIGITS:
        cols = _digit_idx(d)
        rms = float(np.sqrt(np.nanmean(ba.residual_mm[:, cols] ** 2)))
        v = grade(rms, 2.0, 4.0, False)
        checks.append(
            Check(
                "model",
                f"{DIGIT_NAMES[d]} marker residual",
                rms,
                "mm",
                v,
                ""
                if v == "pass"
                else f"the model does not fit the {DIGIT_NAMES[d]}'s markers: check labels and placement",
            )
        )
    for d in DIGITS:
        joints = ("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip")
        for k in range(3):
            sd = float(np.nanstd(geo[d].lengths_mm[:, k]))
            v = grade(sd, 3.0, 5.0, False)
            model_len = ba.model.digits[d].lengths_mm[k]
            hint = (
                f"model {model_len:.1f} mm"
                if v == "pass"
                else f"{DIGIT_NAMES[d]} {joints[k]}-{joints[k + 1]} length varies over frames: a marker may be loose or mislabelled"
            )
            checks.append(Check("links", f"{DIGIT_NAMES[d]} {joints[k]}-{joints[k + 1]} (SD)", sd, "mm", v, hint))
    checks += _rom_checks(np.degrees(ba.angles))
    model = replace(ba.model, hand=subject.hand)
    report = QualityReport(tuple(checks), tuple(notes))
    model = replace(
        model,
        meta={
            "quality": report.to_dict(),
            "frames_used": int(len(ba.angles)),
            "trials": [tr.source for tr in trials],
        }
        | ({"thickness_estimated": subject.extra[ESTIMATED_KEY]} if estimated else {}),
    )
    # per-marker fit residual (RMS distance over the frames used), for the tracker's measurement noise
    fit_labels = ms.labels[ms.digit_slice] + ms.palm
    residual = {lab: float(np.sqrt(np.nanmean(ba.residual_mm[:, k] ** 2))) for k, lab in enumerate(fit_labels)}
    residual |= {lab: float(np.nanmedian(root_rms)) for lab in ms.root}
    model = replace(model, meta=model.meta | {"marker_residual_mm": residual})
    used = frames[keep]
    if len(trials) > 1:
        notes += _coverage_notes(trials, used, np.degrees(ba.angles))
        report = QualityReport(tuple(checks), tuple(notes))
        model = replace(model, meta=model.meta | {"quality": report.to_dict()})
    return CalibrationResult(model, report, int(len(ba.angles)), int(len(can)), used, ba.angles, subject)


def _palm_positions(
    model: HandModel, angles: np.ndarray, palm_obs: np.ndarray, labels: tuple[str, ...]
) -> dict[str, tuple]:
    """Median palm-frame position of each palm marker ``labels`` (canonical root coordinates in, (T, P, 3))."""
    probe = replace(model, palm_markers_mm={"_o": (0, 0, 0), "_x": (1, 0, 0), "_y": (0, 1, 0), "_z": (0, 0, 1)})
    q = np.zeros((len(angles), 29))
    q[:, 6:] = angles
    pts = HandKinematics(probe).points_many(q)[:, list(probe.marker_set.palm_rows)] - np.asarray(
        model.bracelet_centre_mm
    )
    origin, axes = pts[:, 0], pts[:, 1:] - pts[:, :1]  # axes (T, 3 axes, 3 coordinates)
    local = np.einsum("tai,tki->tka", axes, palm_obs - origin[:, None])
    out = {}
    for k, lab in enumerate(labels):
        if np.isfinite(local[:, k]).all(axis=1).any():
            out[lab] = tuple(map(float, np.nanmedian(local[:, k], axis=0)))
    return out


def _repack(packing: fit.Packing, ba: fit.BundleResult) -> fit.Packing:
    """A packing whose initial point is the previous solution (same gauge references)."""
    x = ba.params
    model = packing.model(x)
    rot_t = Rotation.from_rotvec(model.digits["T"].base_rotvec).as_matrix()
    axes = {}
    for d in FINGERS:
        axes[d] = Rotation.from_rotvec(model.digits[d].base_rotvec).as_matrix()[:, 2]
    return fit.Packing(model, axes, rot_t)
