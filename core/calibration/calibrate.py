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

from handtrack.calibration import fit
from handtrack.calibration.checks import (
    along_checks,
    arch_checks,
    coverage_notes,
    digit_idx,
    estimated_check,
    label_checks,
    length_checks,
    model_checks,
    offset_checks,
    plane_check,
    provenance_notes,
    roll_checks,
    rom_checks,
    visibility_checks,
    wrist_checks,
)
from handtrack.calibration.quality import Check, QualityReport, grade
from handtrack.calibration.subject import Subject
from handtrack.calibration.thickness import ESTIMATED_KEY, estimate_for, estimated_labels
from handtrack.calibration.wrist import fit_wrist_centre
from handtrack.geometry.handedness import DIGIT_INDEX, CalibrationError, check_handedness
from handtrack.geometry.rigid import bracelet_template, digit_geometry
from handtrack.geometry.rootframe import (
    PLACEMENT_TOL_MM,
    RootFrameError,
    learn_root_template,
    placement_groups,
    root_frames,
)
from handtrack.io.markerdata import MarkerData
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import (
    DIGIT_NAMES,
    DIGITS,
    FINGERS,
    N_STATES,
    STATE_NAMES,
    MarkerSet,
    digit_marker_labels,
)
from handtrack.model.limits import LIMITS_KEY, learned_limits
from handtrack.model.params import (
    MISFIT_NOTE_MM,
    NOISE_KEY,
    NOISE_REF_MM,
    RATE_REF_HZ,
    DigitGeometry,
    HandModel,
    digit_misfit_mm,
)
from handtrack.model.tree import rotvec_matrix

MIN_DURATION_S = 2.0
_X = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class CalibrationResult:
    model: HandModel
    report: QualityReport
    frames_used: int
    frames_total: int
    frame_index: np.ndarray  # frames of the (concatenated) trials used in the model fit
    angles_rad: np.ndarray  # (frames_used, 23; 24 with the palm arch) fitted wrist, digit (and arch) angles
    subject: Subject | None = None  # the subject as used (estimated thicknesses filled in)


ROOT_RIGID_MM = (1.5, 3.0)  # forearm-marker rigid-fit residual (median per trial): pass / warn limits


def _dorsal_refs(can: np.ndarray) -> dict[str, np.ndarray]:
    """Per digit, a direction on its dorsal side (only used to orient the digit planes)."""
    refs = {}
    for d in FINGERS:  # finger flexion axes stay near the bracelet's long axis: z = x cross y
        idx = digit_idx(d)
        refs[d] = np.cross(_X, can[:, idx[3]] - can[:, idx[0]])
    thumb = can[:, digit_idx("T")].mean(axis=1)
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


# Frames the bundle adjustment fits, picked evenly from the trial's complete frames. 480, not 240: the fit is flat
# in a few directions (the thumb chain turning sideways about its TM, taken up by the markers' offsets across the
# digit), and with 240 which frames were picked moved a grasp tip by up to 1.0 mm (calibration_repeatability.py).
# Over the 40 population subject-hands (eval_population.py 20) the worst fingertip went 1.39 / 1.42 -> 1.28 / 1.30 mm
# with even occlusions and 1.76 / 1.76 -> 1.43 / 1.43 mm with tips-first ones, for 4.1 -> 5.8 s on the sample trial
# (4.1 s again once the finite differences were grouped, fit.marker_dependence).
# Picking half of them by posture instead (farthest-point in the digit markers' canonical coordinates), so that
# long rests count less, was tried: the real placements' little PIPs in the Pinky trials went 0.72 / 0.82 -> 0.92 /
# 0.92 against their marker lines, but a middle DIP fell 0.93 -> 0.90 and a thumb to 3.2 mm RMS, and the population's
# worst tip went 1.24 -> 1.38 mm (seeds 0-19; with a quarter picked so, 1.60: one ring finger's offsets across the
# digit moved with which frames were picked). Not kept.
CALIBRATION_FRAMES = 480


def _pick_frames(ok: np.ndarray, n: int) -> np.ndarray:
    idx = np.flatnonzero(ok)
    if len(idx) <= n:
        return idx
    return idx[np.linspace(0, len(idx) - 1, n).round().astype(int)]


def calibrate(subject: Subject, trials: list[MarkerData], max_frames: int = CALIBRATION_FRAMES) -> CalibrationResult:
    """Fit the subject's hand model from one or more calibration trials (already label-mapped)."""
    ms = _marker_set(trials)
    checks: list[Check] = []
    notes: list[str] = []
    root = _root_template(subject, trials, ms, checks)
    can, root_ok, root_rms = _canonical(subject, trials, ms, root, checks)
    dig = can[:, ms.digit_slice]  # the 20 digit markers, canonical root coordinates
    check_handedness(dig, subject.hand)
    checks += label_checks(dig)
    subject = estimate_for(subject, trials)  # thicknesses flagged as not measured come from these trials
    estimated = estimated_labels(subject)
    if estimated:
        checks.append(estimated_check(len(estimated), subject.extra[ESTIMATED_KEY].get("hand_scale", float("nan"))))
    checks += visibility_checks(can, ms)
    geo = _digit_geometry(subject, dig, checks)
    wrist_c, ref, pivot_frames = _wrist_centre(dig, root.fallback_wrist, checks, notes)
    pivoted = len(pivot_frames) > 0
    model0, packing = _initial_model(subject, geo, wrist_c, ref, root.markers)
    if not pivoted:  # nothing in the trial locates the wrist centre: its anatomical estimate holds it
        packing = replace(packing, centre_prior_mm=model0.bracelet_centre_mm)
    ba, frames, keep, packing, obs, (two_shown, spans) = _fit(
        model0, packing, can, ms, root_ok, max_frames, notes, pivot_frames
    )
    ba, packing, tried_mm = _wrist_axes(packing, ba, obs, two_shown)
    ba, arch_rigid_mm = _palm_arch(packing, ba, obs, ms, notes)
    noise = _trial_noise(trials)
    ba, packing = _misfit_held(packing, ba, obs, ms, noise, notes)
    if ba.model.arch is not None:  # the arch as the final fit has it (the misfit refit moves it too)
        notes.append(arch_note(ba, arch_rigid_mm, _ring_little_rows(ms)))
    if pivoted:
        notes.append(_wrist_axes_note(ba, packing.wrist_offset, spans, tried_mm))
    if not ba.converged and ba.last_gain >= UNCONVERGED_NOTE_GAIN:
        notes.append(unconverged_note(ba))
    used = frames[keep]
    checks += model_checks(ba.residual_mm, ms.palm, geo, ba.model, used, _model_geometry(subject, ba))
    checks += offset_checks(ba.model)
    checks += along_checks(ba.model)
    checks += length_checks(ba.model)
    checks += rom_checks(np.degrees(ba.angles))
    checks += roll_checks(finger_roll_sd(packing, ba), ba.model)
    checks += arch_checks(ba.model)
    limits, widened = learned_limits(np.degrees(ba.angles), STATE_NAMES[6 : 6 + ba.angles.shape[1]])
    notes += widened
    held = {i for i, _, _ in packing.held}  # a still digit's depth is among the held parameters
    still = tuple(d for k, d in enumerate(DIGITS) if packing.depth.start + k in held)
    depths = _depths(packing, ba)
    depths.update({d: (depths[d][0], False) for d in still if d in depths})  # held, not decided by the trial
    notes += provenance_notes(estimated, depths, pivoted, still, packing.wrist_offset)
    if len(trials) > 1:
        notes += coverage_notes(trials, used, np.degrees(ba.angles))
    _noise_notes(noise, trials, notes)
    # per-marker fit residual (RMS distance over the frames used), for the tracker's measurement noise
    residual = _marker_rms(ba, ms.labels[ms.digit_slice] + ms.palm)
    residual |= {lab: float(np.nanmedian(root_rms)) for lab in ms.root}
    if np.isfinite(noise):
        notes += _misfit_notes(digit_misfit_mm(residual, noise, ms))
    report = QualityReport(tuple(checks), tuple(notes))
    meta = {"quality": report.to_dict(), "frames_used": int(len(ba.angles)), "trials": [tr.source for tr in trials]}
    meta |= {LIMITS_KEY: limits}
    meta |= {"thickness_estimated": subject.extra[ESTIMATED_KEY]} if estimated else {}
    meta |= {NOISE_KEY: round(noise, 4)} if np.isfinite(noise) else {}
    model = replace(ba.model, hand=subject.hand, meta=meta | {"marker_residual_mm": residual})
    return CalibrationResult(model, report, int(len(ba.angles)), int(len(can)), used, ba.angles, subject)


# A fit that stops at its limit with its last step still taking this share of its cost off is said to have stopped
# short (a hundred more such steps would take off 1 %); below it, what is left is noise in the fit's last digits.
UNCONVERGED_NOTE_GAIN = 1e-4
UNCONVERGED_NOTE = "the model fit stopped at its iteration limit"  # how the note starts (benchmarks look for it)


def unconverged_note(ba: fit.BundleResult) -> str:
    """The report's note for a model fit that stopped at its iteration limit while its cost still fell: where a
    hand's markers press its angles against their bounds (real hands the model does not fit exactly) the fit creeps,
    and its geometry is where it stopped, not its optimum (README, the real-data section)."""
    return (
        f"{UNCONVERGED_NOTE} ({ba.iterations}) while still improving (its last step lowered the misfit by "
        f"{100 * ba.last_gain:.2g} %): the geometry is where the fit stopped, not its best fit; on real hands such a "
        "fit run on moved the little finger's MCP zero by up to 17 deg"
    )


def _trial_noise(trials: list[MarkerData]) -> float:
    """The trials' marker noise: the median of ``MarkerData.noise_sd_mm``, NaN if unreadable."""
    per = np.array([tr.noise_sd_mm() for tr in trials])
    return float(np.nanmedian(per)) if np.isfinite(per).any() else float("nan")


def _marker_rms(ba: fit.BundleResult, labels: tuple[str, ...]) -> dict[str, float]:
    """Per fitted marker (``labels``, the residual's column order): its RMS residual over the frames used (mm)."""
    return {lab: float(np.sqrt(np.nanmean(ba.residual_mm[:, k] ** 2))) for k, lab in enumerate(labels)}


# Frame-to-frame jitter below this (mm SD per axis) is a trace smoothed by its capture software, not a marker's
# noise: the real Qualisys exports read 0.004-0.007 mm (MarkerData.noise_sd_mm), the population simulator 0.2-0.8
FILTERED_NOISE_MM = 0.05


def _noise_notes(noise: float, trials: list[MarkerData], notes: list[str]) -> None:
    """Notes on the trials' marker noise (``_trial_noise``) and, if slower than the reference, their rate."""
    if not np.isfinite(noise):
        return
    if noise < FILTERED_NOISE_MM:
        notes.append(
            f"the markers jitter {noise:.3f} mm SD per axis from frame to frame: the trial looks smoothed by its "
            "capture software, so its marker noise cannot be read from it; the tracker keeps its reported SDs at "
            f"the {NOISE_REF_MM} mm they were calibrated at, and a digit's misfit counts all of its markers' distance "
            "from the model"
        )
    else:
        notes.append(
            f"marker noise {noise:.2f} mm SD per axis (read from the trial's frame-to-frame jitter)"
            + (f": the tracker's reported SDs widen {noise / NOISE_REF_MM:.2f}x for it, over the {NOISE_REF_MM} mm "
               "they were calibrated at" if noise / NOISE_REF_MM >= 1.005 else "")  # not "widen 1.00x" at 0.401 mm
        )  # fmt: skip
    rate = min(tr.rate_hz for tr in trials)
    if rate < RATE_REF_HZ:
        notes.append(
            f"captured at {rate:g} Hz, below the {RATE_REF_HZ:g} Hz the tracker's reported SDs were calibrated at: "
            "the tracker widens them for it, by (rate ratio)^p per joint group"
        )


def _misfit_notes(misfit: np.ndarray) -> list[str]:
    """A note naming the digits whose markers miss the model beyond their noise (``params.digit_misfit_mm``)."""
    over = [f"{d} {m:.1f}" for d, m in zip(DIGITS, misfit) if m >= MISFIT_NOTE_MM]
    if not over:
        return []
    return [
        "markers miss the calibrated model beyond their noise (mm, per digit): " + ", ".join(over)
        + ": skin sliding over the joints or a hand the model does not fit; the tracker widens these digits' "
        "reported SDs for it"
    ]  # fmt: skip


def _marker_set(trials: list[MarkerData]) -> MarkerSet:
    """The trials' one marker set; each trial long enough."""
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
    return ms


@dataclass(frozen=True)
class _Root:
    template: np.ndarray  # (K, 3) the root markers in the root frame
    fallback_wrist: np.ndarray  # wrist centre guess when the trial has no wrist-only part
    markers: dict | None  # the learned forearm markers (None: the bracelet)
    name: str


def _root_template(subject: Subject, trials: list[MarkerData], ms: MarkerSet, checks: list[Check]) -> _Root:
    """The bracelet's rectangle, or the forearm markers' shape and axes learned from the trials."""
    nroot = len(ms.root)
    if ms.is_bracelet:
        if subject.bracelet_length_mm is None or subject.bracelet_width_mm is None:
            raise CalibrationError(
                "the subject file has no bracelet_mm: the WR1-WR4 bracelet needs its length and width"
            )
        template = bracelet_template(subject.bracelet_length_mm, subject.bracelet_width_mm)
        return _Root(template, np.array([0.0, 30.0, -22.0]), None, "bracelet")  # a typical wrist, refined later
    try:
        rt = learn_root_template(
            ms.root,
            np.concatenate([tr.points[:, :nroot] for tr in trials]),
            np.concatenate([tr.points[:, ms.digit_slice] for tr in trials]),
            subject.hand,
        )
    except RootFrameError as exc:
        raise CalibrationError(str(exc)) from None
    groups = placement_groups([tr.points[:, :nroot] for tr in trials])
    if len(groups) > 1:
        names = "; ".join(" + ".join(trials[i].source for i in g) for g in groups)
        hint = (
            f"the forearm markers' spacing differs by more than {PLACEMENT_TOL_MM:g} mm between trials, "
            f"so the markers were placed anew: calibrate each placement on its own ({names})"
        )
        checks.append(Check("root", "one marker placement", float(len(groups)), "placements", "fail", hint))
    markers = {lab: tuple(map(float, p)) for lab, p in zip(ms.root, rt.canonical_mm)}
    return _Root(rt.canonical_mm, rt.fallback_wrist_mm, markers, "forearm")


def _canonical(subject: Subject, trials: list[MarkerData], ms: MarkerSet, root: _Root, checks: list[Check]):
    """Every marker in the root frame of its frame (NaN where the root frame is not found); the root's
    validity and fit RMS per frame."""
    nroot = len(ms.root)
    can_parts, valid_parts, rms_parts = [], [], []
    for tr in trials:
        bf = root_frames(tr.points[:, :nroot], root.template, subject.hand)
        can_parts.append(bf.to_canonical(tr.points))
        valid_parts.append(bf.valid)
        rms_parts.append(bf.rms_mm)
        if not bf.valid.any():
            raise CalibrationError(
                f"{tr.source}: fewer than 3 {root.name} markers in every frame; the root frame cannot be found"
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
    can[~root_ok] = np.nan
    return can, root_ok, np.concatenate(rms_parts)


def _radii(subject: Subject, d: str) -> np.ndarray:
    return np.array([subject.thickness_mm[lab] / 2 + subject.marker_height_mm for lab in digit_marker_labels(d)])


def _model_geometry(subject: Subject, ba: fit.BundleResult) -> dict:
    """The geometric method (step 2) run on the fitted model's own markers at the fit's frames: what it reads on a
    hand the model describes exactly. Its links move with the posture too (a marker deeper than the subject file
    says, or off the digit's line, puts the method's centres off by an amount that changes as the joints turn), so
    the measured links' spread is read against it (``checks.model_checks``)."""
    pred = fit._predict(ba.model, ba.angles)[:, : len(ba.model.marker_set.digit_labels)]  # less the palm markers
    refs = _dorsal_refs(pred)
    return {d: digit_geometry(pred[:, digit_idx(d)], _radii(subject, d), refs[d]) for d in DIGITS}


def _digit_geometry(subject: Subject, dig: np.ndarray, checks: list[Check]) -> dict:
    """Per digit and frame, the geometric method's plane, joint centres and lengths (step 2)."""
    refs = _dorsal_refs(dig)
    geo = {}
    for d in DIGITS:
        geo[d] = digit_geometry(dig[:, digit_idx(d)], _radii(subject, d), refs[d])
        checks.append(plane_check(d, float(np.nanmedian(geo[d].plane_rms_mm)) if geo[d].valid.any() else np.nan))
    return geo


def _wrist_centre(dig: np.ndarray, fallback: np.ndarray, checks: list[Check], notes: list[str]):
    """The wrist centre by the pivot fit (step 3), the reference frame of the initial model, and the still-finger
    frames the pivot fit found it from (none: the root's anatomical estimate, which the model fit then holds with a
    prior)."""
    wf = fit_wrist_centre(dig)
    checks += wrist_checks(wf)
    if wf is not None:
        notes.append(f"wrist centre from {len(wf.frames)} still-finger frames")
        return wf.centre_mm, wf.reference, wf.frames
    full = np.flatnonzero(np.isfinite(dig).all(axis=(1, 2)))
    if len(full) == 0:
        raise CalibrationError("no frame has all 20 digit markers; cannot calibrate")
    notes.append(
        f"wrist centre from the prior: the trial never turns the wrist with the fingers still, so the model fit "
        f"holds the centre at its estimate from the forearm markers or bracelet ({fit.WRIST_PRIOR_SD_MM:g} mm SD)"
    )
    return fallback, int(full[len(full) // 2]), np.array([], dtype=int)


def _fit(model0, packing, can, ms: MarkerSet, root_ok, max_frames: int, notes: list[str], pivot_frames=()):
    """Frame-wise angles, then the bundle adjustment of the whole model (step 4, one wrist centre); outlying frames
    are left out and the fit repeated. Returns the fit, the frames tried, which of them were kept, the packing, the
    kept frames' observations, and whether the still-finger frames ``pivot_frames`` show the wrist's two axes with
    their wrist spans (:func:`wrist_phase`)."""
    dig = can[:, ms.digit_slice]
    palm_obs = can[:, list(ms.palm_rows)]
    frames = _pick_frames(np.isfinite(dig).all(axis=(1, 2)) & root_ok, max_frames)
    if len(frames) < 20:
        raise CalibrationError(
            f"only {len(frames)} frames have every digit marker; the trial needs more visible frames"
        )
    obs = dig[frames]
    angles0, _ = fit.solve_angles(model0, obs, np.zeros(fit.n_angles(model0)))
    if ms.palm:  # palm markers: first guess from the digit-only angles, then unknowns of the fit
        palm_mm = _palm_positions(model0, angles0, palm_obs[frames], ms.palm)
        missing = [lab for lab in ms.palm if lab not in palm_mm]
        if missing:
            raise CalibrationError(f"palm marker(s) {', '.join(missing)} never seen with the digit markers")
        model0 = replace(model0, palm_markers_mm=palm_mm)
        packing = replace(packing, template=model0)
        obs = np.concatenate([obs, palm_obs[frames]], axis=1)
        angles0, _ = fit.solve_angles(model0, obs, angles0[0])
    still = still_digits(angles0)
    if still:  # the trial cannot place these digits' geometry: the geometric method's and the priors' hold it
        x0 = packing.initial()
        packing = replace(packing, held=sum((packing.still_digit(d, x0) for d in still), ()))
        fingers = [DIGIT_NAMES[d] for d in still if d != "T"]
        if fingers:
            notes.append(
                f"{', '.join(fingers)}: the trial barely moves the MCP, so the base joint, abduction axis, marker "
                f"depth and offsets across and along the finger stay at the geometric estimate and the priors"
            )
        if "T" in still:
            notes.append(
                "thumb: the trial barely moves the TM, so its centre, the thumb's rest frame, marker depth and offsets "
                "across and along the thumb stay at the geometric estimate and the priors"
            )
    phase = wrist_phase(angles0[np.isin(frames, pivot_frames)])
    ba = fit.bundle_adjust(packing, obs, angles0)
    frame_rms = np.sqrt(np.nanmean(ba.residual_mm**2, axis=1))
    keep = frame_rms <= max(3.0 * np.median(frame_rms), 2.5)
    if not keep.all():
        notes.append(f"{int((~keep).sum())} outlying frames left out of the model fit")
        packing = _repack(packing, ba)
        ba = fit.bundle_adjust(packing, obs[keep], ba.angles[keep], iterations=8, moves=ba.moves)
    return ba, frames, keep, packing, obs[keep], phase


# The wrist's deviation axis may sit some mm distal of its flexion axis (HandModel.wrist_dev_offset_mm). One centre
# then misplaces the palm by 2 d sin(dev / 2) where the wrist deviates (1.7 mm at d = 5 mm and 20 deg), and a
# calibration trial that turns the wrist so passes that error to the digits' geometry (two population subjects with
# such a wrist: thumbs 1.2-1.5 mm off at the tip, 1.0-1.2 simulated without it). The offset is tried where the
# trial's still-finger frames (the protocol's wrist phase, which also finds the wrist centre) turn the wrist through
# both, so that one centre and two can be told apart: flexion over WRIST_PHASE_FLEX_DEG and deviation over
# WRIST_PHASE_DEV_DEG (2nd-98th percentile; the simulated wrist phase turns about 100 and 35 deg; normal active
# ranges are about 150 and 50: flexion 80 + extension 70, radial 20 + ulnar 30). Elsewhere (no wrist phase: the 18
# real trials) the model keeps one centre, as the paper's: nothing in such a trial tells the two apart, and fitted
# there the offset took up other misfit (README, the population section).
WRIST_PHASE_FLEX_DEG = 30.0
WRIST_PHASE_DEV_DEG = 15.0


def wrist_phase(angles: np.ndarray) -> tuple[bool, tuple[float, float]]:
    """Whether frame-wise angles (T, 23 or 24; rad) of still-finger frames turn the wrist enough in flexion and
    deviation to fit its two axes, and the two spans (deg, 2nd-98th percentile; 0 without frames)."""
    if len(angles) < 10:
        return False, (0.0, 0.0)
    spans = np.ptp(np.percentile(np.degrees(angles[:, :2]), [2, 98], axis=0), axis=0)
    flex, dev = float(spans[0]), float(spans[1])
    return flex >= WRIST_PHASE_FLEX_DEG and dev >= WRIST_PHASE_DEV_DEG, (flex, dev)


# Where the wrist phase shows the two axes, the offset is tried on every other frame of the fit, from the one-centre
# solution; it is kept, and the fit redone on all the frames with it, only from this far apart: nearer, one centre
# misplaces the palm by under 0.35 mm at 20 deg of deviation, below the markers' noise, and a free offset that
# explains nothing still lets a flat direction of the fit drift (a simulated hand without an offset, fitted 0.0 mm:
# its thumb's joint centres went 1.2 -> 2.6 mm from the truth at equal marker residuals).
WRIST_OFFSET_MIN_MM = 1.0


def _wrist_axes(
    packing: fit.Packing, ba: fit.BundleResult, obs: np.ndarray, shown: bool
) -> tuple[fit.BundleResult, fit.Packing, float | None]:
    """The one-centre fit ``ba`` and its packing, or, where the wrist phase ``shown`` its two axes and the offset
    tried comes out WRIST_OFFSET_MIN_MM or more, the fit with the offset and its packing; and the offset tried (mm;
    None where not shown)."""
    if not shown:
        return ba, packing, None
    start = replace(_repack(packing, ba), wrist_offset=True)
    half = slice(0, None, 2)
    trial = fit.bundle_adjust(start, obs[half], ba.angles[half], iterations=10)
    tried = float(trial.model.wrist_dev_offset_mm)
    if abs(tried) < WRIST_OFFSET_MIN_MM:
        return ba, packing, tried
    angles0 = ba.angles.copy()
    angles0[half] = trial.angles  # the trial's frames start where it left them
    two = fit.bundle_adjust(_repack(start, trial), obs, angles0, iterations=12, moves=trial.moves)
    return two, start, tried


def _wrist_axes_note(ba: fit.BundleResult, two_axes: bool, spans: tuple[float, float], tried: float | None) -> str:
    """What the report says about the wrist's axes, for a trial with still-finger frames."""
    flex, dev = spans
    shown = f"the still-finger frames turn the wrist {flex:.0f} deg in flexion and {dev:.0f} in deviation"
    if two_axes:
        d = ba.model.wrist_dev_offset_mm
        return f"wrist with two axes: {shown}; the deviation axis fitted {d:.1f} mm distal of the flexion axis"
    if tried is None:
        return f"wrist with one centre: {shown} (two axes need {WRIST_PHASE_FLEX_DEG:g} and {WRIST_PHASE_DEV_DEG:g})"
    return (
        f"wrist with one centre: {shown}, and a deviation axis apart from the flexion axis came out {tried:.1f} mm "
        f"from it (one centre kept under {WRIST_OFFSET_MIN_MM:g} mm)"
    )


# A digit whose markers miss the model beyond their noise (params.digit_misfit_mm, m mm) carries a residual that
# follows the posture, common to many frames (the skin sliding over its joints), not the independent noise against
# which the placement prior's weight was set: hundreds of frames then outweigh the prior and the markers' offsets
# across the digit take up the slide (on population hands at the real hands' slide, up to the 4 mm wall), and with
# them the digit's abduction and its tip. Such a digit's offsets are refitted held 1 + (m / MISFIT_NOTE_MM)^2 times
# harder: a digit within its noise as before, one at the real hands' misfit (0.5-1 mm) 7-26 times.
def misfit_weight(misfit: np.ndarray) -> np.ndarray:
    """Per digit, the placement prior's weight multiplier for the digits' ``misfit`` (5,), mm."""
    return 1.0 + (np.asarray(misfit, dtype=float) / MISFIT_NOTE_MM) ** 2


def placement_weights(misfit: np.ndarray, ms: MarkerSet) -> tuple[float, ...]:
    """Per digit marker (observed order) its digit's ``misfit_weight``."""
    weight = misfit_weight(misfit)
    return tuple(float(weight[k]) for k, d in enumerate(DIGITS) for _ in ms.digit_markers(d))


def _misfit_held(packing: fit.Packing, ba: fit.BundleResult, obs: np.ndarray, ms: MarkerSet, noise: float,
                 notes: list[str]) -> tuple[fit.BundleResult, fit.Packing]:  # fmt: skip
    """The fit ``ba``, or, where some digit misfits (``MISFIT_NOTE_MM``), its refit with that digit's placement
    offsets held harder (``placement_weights``), and the packing it used. Called after the palm-arch decision: an
    arching palm's rigid fit misfits the ring and little markers by what the arch then explains."""
    if not np.isfinite(noise):
        return ba, packing
    misfit = digit_misfit_mm(_marker_rms(ba, ms.digit_labels), noise, ms)
    if (misfit < MISFIT_NOTE_MM).all():
        return ba, packing
    arch = ba.model.arch
    packing = replace(_repack(packing, ba, arch=arch is not None), placement_weight=placement_weights(misfit, ms))
    angles0 = ba.angles.copy()
    if arch is not None:  # the packing's arch counts from its own zero (fit.arch_of): the fit's angles from it too
        angles0[:, -1] += arch.offset_rad
    refit = fit.bundle_adjust(packing, obs, angles0, iterations=10, moves=ba.moves)
    if arch is not None:
        refit = _arch_zeroed(refit)
    weight = misfit_weight(misfit)
    over = [f"{d} {fit.PLACEMENT_SD_MM / np.sqrt(w):.2f} mm" for d, w in zip(DIGITS, weight) if w >= 2.0]
    notes.append(
        "markers' offsets across the digit held to their prior harder where the markers misfit, as are their "
        "offsets along it (the skin's slide "
        f"would otherwise move them): the prior's SD of {fit.PLACEMENT_SD_MM:g} mm narrowed to "
        + ", ".join(over)
        + ", so more of each offset comes from the prior than from the trial"
    )
    return refit, packing


# A finger counts as still (its geometry then held: fit.STILL_FINGER_SD) when its MCP flexion spans less than this
# in the frame-wise angles the model fit starts from (2nd-98th percentile): the range-of-motion check's fail level.
# The thumb, when its TM's flexion and abduction both do: a TM that barely turns does not show where its centre is
# (on the real single-finger trials a resting thumb's fitted TM centre wandered 11-15 mm between two trials of one
# marker placement, benchmarks/placement_repeatability.py).
STILL_MCP_DEG = 20.0


def still_digits(angles0: np.ndarray) -> list[str]:
    """Digits whose base joint barely moved in the frame-wise angles (T, 23 or 24; rad): fingers whose MCP did, in
    FINGERS order, then the thumb if its TM did."""
    names = STATE_NAMES[6 : 6 + angles0.shape[1]]
    span = dict(zip(names, np.ptp(np.percentile(np.degrees(angles0), [2, 98], axis=0), axis=0)))
    still = [d for d in FINGERS if span[f"{d}_MCP_flex"] < STILL_MCP_DEG]
    if span["T_TM_flex"] < STILL_MCP_DEG and span["T_TM_abd"] < STILL_MCP_DEG:
        still.append("T")
    return still


# The palm arch is fitted when the trial shows it: over the frames used it moves at least ARCH_MIN_RANGE_DEG (2nd
# to 98th percentile: a rigid hand's arch fit wanders about 1-2 deg on marker noise) and it makes the ring and
# little fingers' markers fit ARCH_MIN_GAIN better (RMS). Its zero is the flattest the palm was in the trial
# (ARCH_ZERO_PERCENTILE of its angle): "0 = flat palm as calibrated" (interfaces.md).
ARCH_MIN_RANGE_DEG = 5.0
ARCH_MIN_GAIN = 0.15
ARCH_ZERO_PERCENTILE = 2.0


def _ring_little_rows(ms: MarkerSet) -> np.ndarray:
    """Columns of the fit's residuals (digit markers, then palm markers) that are ring or little markers."""
    labels = ms.digit_labels + ms.palm
    return np.array([k for k, lab in enumerate(labels) if lab[:2] in ("R_", "L_")], dtype=int)


def _palm_arch(packing: fit.Packing, ba: fit.BundleResult, obs: np.ndarray, ms: MarkerSet, notes: list[str]):
    """The rigid palm's fit ``ba`` and None, or the fit with the palm arch where the trial shows one (see
    ARCH_MIN_*) and the rigid palm's RMS misfit of the ring and little markers, for the arch's note (``arch_note``:
    written once the fit is final, since a later refit moves the arch too). A rigid palm's note is written here."""
    rl = _ring_little_rows(ms)
    start = _repack(packing, ba, arch=True)
    angles0 = np.c_[ba.angles, np.zeros(len(ba.angles))]

    def figures(fitted: fit.BundleResult, rigid: np.ndarray) -> tuple[float, float, float, float]:
        lo, hi = np.percentile(np.degrees(fitted.angles[:, -1]), [2, 98])
        before = float(np.sqrt(np.nanmean(rigid[:, rl] ** 2)))
        after = float(np.sqrt(np.nanmean(fitted.residual_mm[:, rl] ** 2)))
        return float(lo), float(hi), before, after

    # the decision on every other frame (a rigid palm, the usual case, costs a third of a full fit), then the
    # arch, if kept, fitted on them all; the range and the fit do not depend on where the zero is
    half = slice(0, None, 2)
    trial = fit.bundle_adjust(start, obs[half], angles0[half], iterations=10)
    lo, hi, before, after = figures(trial, ba.residual_mm[half])
    keep = hi - lo >= ARCH_MIN_RANGE_DEG and before > 0 and 1.0 - after / before >= ARCH_MIN_GAIN
    if keep:
        angles0[half] = trial.angles  # the decision's frames start where it left them; the others rigid, arch flat
        arched = fit.bundle_adjust(_repack(start, trial, arch=True), obs, angles0, iterations=12, moves=trial.moves)
        return _arch_zeroed(arched), float(np.sqrt(np.nanmean(ba.residual_mm[:, rl] ** 2)))
    notes.append(
        f"palm kept rigid: an arch would move {hi - lo:.1f} deg and fit the ring and little fingers' markers "
        f"{before:.2f} -> {after:.2f} mm RMS (needs {ARCH_MIN_RANGE_DEG:g} deg and {100 * ARCH_MIN_GAIN:.0f} % better)"
    )
    return ba, None


ARCH_NOTE = "palm arch fitted"  # how the report's note on a fitted arch starts


def arch_note(arched: fit.BundleResult, rigid_mm: float, rl: np.ndarray) -> str:
    """The report's note on the fitted arch of ``arched`` (its angles counted from the flattest palm): its range,
    ratio and axis, and how it fits the ring and little markers (residual columns ``rl``) against the rigid palm's
    ``rigid_mm`` RMS."""
    a = arched.model.arch
    lo, hi = (round(float(v)) for v in np.percentile(np.degrees(arched.angles[:, -1]), [2, 98]))  # no "-0"
    after = float(np.sqrt(np.nanmean(arched.residual_mm[:, rl] ** 2)))
    return (
        f"{ARCH_NOTE}: the 5th carpometacarpal joint moved {lo:.0f} to {hi:.0f} deg (the 4th {a.ratio:.2f} times "
        f"that, axis {np.degrees(fit.arch_obliquity(a)):.0f} deg oblique), and the ring and little fingers' markers "
        f"fit {rigid_mm:.2f} -> {after:.2f} mm RMS; joint centres from anatomy ({fit.ARCH_CENTRE_FRACTION:g} of the "
        "way from the wrist centre to the MCPs)"
    )


def _arch_zeroed(arched: fit.BundleResult) -> fit.BundleResult:
    """The arched fit with the arch's zero moved to the flattest palm of the trial (its ARCH_ZERO_PERCENTILE): the
    same hand, its angle counted from there."""
    zero = float(np.percentile(arched.angles[:, -1], ARCH_ZERO_PERCENTILE))
    angles = arched.angles.copy()
    angles[:, -1] -= zero
    arch = replace(arched.model.arch, offset_rad=arched.model.arch.offset_rad + zero)
    return replace(arched, model=replace(arched.model, arch=arch), angles=angles)


def _palm_positions(
    model: HandModel, angles: np.ndarray, palm_obs: np.ndarray, labels: tuple[str, ...]
) -> dict[str, tuple]:
    """Median palm-frame position of each palm marker ``labels`` (canonical root coordinates in, (T, P, 3))."""
    probe = replace(model, palm_markers_mm={"_o": (0, 0, 0), "_x": (1, 0, 0), "_y": (0, 1, 0), "_z": (0, 0, 1)})
    q = np.zeros((len(angles), N_STATES))
    q[:, 6 : 6 + angles.shape[1]] = angles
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


def finger_roll_sd(packing: fit.Packing, ba: fit.BundleResult) -> dict[str, float]:
    """Per finger whose axes the fit did not hold (a still finger's are held at the markers' geometry): the SD of
    its roll, its rest frame turned about its length (deg), from the fit's covariance of its abduction axis's tilt.
    The tilt turns the axis by a small rotation vector w; the rest frame, its y along the wrist-MCP line and its z
    the axis made normal to y, turns with it about y by w . y."""
    if ba.param_cov is None:
        return {}
    held = {i for i, _, _ in packing.held}
    out = {}
    for k, d in enumerate(FINGERS):
        rows = [fit.TILTS.start + 2 * k, fit.TILTS.start + 2 * k + 1]
        if held & set(rows):
            continue
        y = rotvec_matrix(ba.model.digits[d].base_rotvec)[:2, 1]  # the tilt's rotation vector has no z
        cov = ba.param_cov[np.ix_(rows, rows)]
        out[d] = float(np.degrees(np.sqrt(max(float(y @ cov @ y), 0.0))))
    return out


def _depths(packing: fit.Packing, ba: fit.BundleResult) -> dict[str, tuple[float, bool]]:
    """Per digit: the fitted depth correction of its markers (mm) and whether the trial decided it."""
    values = ba.params[packing.depth]
    sd = ba.param_sd[packing.depth] if ba.param_sd is not None else np.full(len(DIGITS), np.inf)
    return {d: (float(v), bool(s < 0.5 * fit.DEPTH_SD_MM)) for d, v, s in zip(DIGITS, values, sd)}


def _repack(packing: fit.Packing, ba: fit.BundleResult, arch: bool | None = None) -> fit.Packing:
    """A packing whose initial point is the previous solution (same gauge references); with ``arch`` the
    palm arch's parameters are (or are not) unknowns too (default: as in ``packing``); the wrist's offset as in
    ``packing``."""
    model = ba.model
    rot_t = Rotation.from_rotvec(model.digits["T"].base_rotvec).as_matrix()
    # the abduction axes keep their reference (the palm's normal: their prior is about it)
    arch = packing.arch if arch is None else arch
    return fit.Packing(
        model,
        packing.abd_axis0,
        rot_t,
        arch,
        packing.centre_prior_mm,
        packing.held,
        packing.placement_weight,
        packing.wrist_offset,
    )
