"""The calibration's checks: each a graded number with a hint for the operator (``quality.Check``)."""

from __future__ import annotations

import numpy as np

from handtrack.calibration.fit import ALONG_MAX_MM
from handtrack.calibration.quality import Check, grade
from handtrack.geometry.handedness import DIGIT_INDEX
from handtrack.io.markerdata import MarkerData
from handtrack.model.layout import (
    ARCH_STATE,
    DIGIT_NAMES,
    DIGITS,
    FINGERS,
    STATE_NAMES,
    MarkerSet,
    digit_marker_labels,
)
from handtrack.model.nominal import NOMINAL_FINGER_LENGTHS_MM, NOMINAL_THUMB_LENGTHS_MM

# a marker further than this off its digit's midline is worth a look (placement by eye: about 1 mm SD; 3 SD)
OFFSET_PASS_MM = 3.0


def digit_idx(d: str) -> list[int]:
    """A digit's 4 markers in the block of 20 digit markers."""
    return [DIGIT_INDEX[lab] for lab in digit_marker_labels(d)]


def label_checks(can: np.ndarray) -> list[Check]:
    checks = []
    for d in DIGITS:
        m = can[:, digit_idx(d)]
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


_ROM_THRESHOLDS = {"flex": (40, 20), "abd": (10, 5), "rot": (20, 10), "wrist_dev": (15, 8)}


def rom_checks(angles_deg: np.ndarray) -> list[Check]:
    checks = []
    for k, name in enumerate(STATE_NAMES[6 : 6 + angles_deg.shape[1]]):
        if name == ARCH_STATE:  # the palm's arch need not move: calibration keeps the palm rigid if it does not
            continue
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


def coverage_notes(trials: list[MarkerData], used: np.ndarray, angles_deg: np.ndarray) -> list[str]:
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


def visibility_checks(can: np.ndarray, ms: MarkerSet) -> list[Check]:
    """How often each marker was seen over the trials."""
    vis = np.isfinite(can).all(axis=2)
    checks = []
    for k, lab in enumerate(ms.labels):
        pct = 100.0 * float(vis[:, k].mean())
        v = grade(pct, 90, 70, True)
        hint = "" if v == "pass" else f"{lab} often hidden: check its placement and the camera view"
        checks.append(Check("visibility", lab, pct, "%", v, hint))
    return checks


def estimated_check(n_estimated: int, scale: float) -> Check:
    return Check(
        "subject",
        f"{n_estimated} thicknesses estimated, not measured",
        float(scale),
        "x nominal",
        "warn",
        "estimated from finger length (a nominal hand scaled); measure them with calipers for joint "
        "centres that follow this subject's own proportions",
    )


def plane_check(d: str, rms: float) -> Check:
    v = grade(rms, 1.5, 3.0, False)
    hint = (
        ""
        if v == "pass"
        else f"the {DIGIT_NAMES[d]}'s markers are not in one plane: check they sit on its midline and are labelled right"
    )
    return Check("digits", DIGIT_NAMES[d], rms, "mm", v, hint)


def wrist_checks(wf) -> list[Check]:
    """The pivot fit of the wrist centre (``wrist.fit_wrist_centre``; None: no still-finger part)."""
    if wf is None:
        hint = "no part of the trial turns the wrist with the fingers still: start the trial with wrist movements only"
        return [Check("wrist", "wrist rotation, fingers still", 0.0, "deg", "fail", hint)]
    v = grade(wf.range_deg, 30, 15, True)
    hint = "" if v == "pass" else "move the wrist further (flexion-extension and deviation) with the fingers still"
    return [
        Check(
            "wrist",
            "pivot fit residual",
            wf.residual_mm,
            "mm",
            grade(wf.residual_mm, 2.0, 4.0, False),
            "" if wf.residual_mm <= 2 else "the hand was not rigid during the wrist-only movements",
        ),
        Check("wrist", "wrist rotation, fingers still", wf.range_deg, "deg", v, hint),
    ]


def _link_joints(d: str) -> tuple[str, str, str, str]:
    """The joints a digit's three links run between, base first, then its fingertip."""
    return ("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip")


def model_checks(residual_mm: np.ndarray, palm: tuple[str, ...], geo, model, used, geo_model) -> list[Check]:
    """The fitted model against the markers (per digit, per palm marker), and the link lengths' spread: per frame,
    the geometric method's link on the markers (``geo``, every frame) less the same method's link on the fitted
    model's markers (``geo_model``, at the fit's frames ``used``), whose posture-borne change it cancels."""
    checks = []
    for lab, col in zip(palm, range(20, 20 + len(palm))):
        rms = float(np.sqrt(np.nanmean(residual_mm[:, col] ** 2)))
        v = grade(rms, 2.0, 4.0, False)
        hint = "" if v == "pass" else f"{lab} does not stay rigid on the palm: check its placement"
        checks.append(Check("model", f"palm marker {lab} residual", rms, "mm", v, hint))
    for d in DIGITS:
        rms = float(np.sqrt(np.nanmean(residual_mm[:, digit_idx(d)] ** 2)))
        v = grade(rms, 2.0, 4.0, False)
        hint = (
            "" if v == "pass" else f"the model does not fit the {DIGIT_NAMES[d]}'s markers: check labels and placement"
        )
        checks.append(Check("model", f"{DIGIT_NAMES[d]} marker residual", rms, "mm", v, hint))
    for d in DIGITS:
        joints = _link_joints(d)
        for k in range(3):
            sd = float(np.nanstd(geo[d].lengths_mm[used, k] - geo_model[d].lengths_mm[:, k]))
            v = grade(sd, 3.0, 5.0, False)
            name = f"{DIGIT_NAMES[d]} {joints[k]}-{joints[k + 1]}"
            hint = (
                f"model {model.digits[d].lengths_mm[k]:.1f} mm"
                if v == "pass"
                else f"{name} length varies over frames: a marker may be loose or mislabelled"
            )
            checks.append(Check("links", f"{name} (SD)", sd, "mm", v, hint))
    return checks


# A fitted link length set against the nominal hand's, scaled to this hand's size (the median over the fingers
# of their MCP-DIP length over the nominal's). The model puts each joint under its marker, so a marker placed off
# its joint along the digit (or a label on the wrong marker) moves the joint with it and the link comes out too
# short or too long; no prior can hold it, since the markers' spacing decides the length (an anthropometric prior
# of 2 mm SD moved a real thumb's 30.5 mm metacarpal by 0.1 mm). Segment lengths follow hand size to a few per
# cent (Buchholz, Armstrong & Goldstein 1992, Ergonomics 35:261: hand length explains 49-99 % of each segment's
# variance). The population simulator's calibrations come out at 0.88-1.12 of the nominal (seeds 0-9, both hands);
# the 18 real Qualisys trials (9 marker placements), each calibrated on itself, at 0.79-1.22 but for one thumb
# metacarpal at 0.73. Beyond
# a quarter short or a third long (our judgement) the length is flagged. The distal link ends at the nail marker,
# which labs place anywhere on the nail (the real thumbs' came out 0.71-0.90 of the nominal's, but one at 0.55),
# so only a gross misplacement is flagged there.
LENGTH_BAND = (0.75, 4.0 / 3.0)
TIP_LENGTH_BAND = (0.6, 1.5)
_LINK_BANDS = (LENGTH_BAND, LENGTH_BAND, TIP_LENGTH_BAND)


def hand_size(model) -> float:
    """This hand's size relative to the nominal: the median over the fingers of their fitted MCP-DIP length."""
    return float(
        np.median([sum(model.digits[d].lengths_mm[:2]) / sum(NOMINAL_FINGER_LENGTHS_MM[d][:2]) for d in FINGERS])
    )


def length_checks(model) -> list[Check]:
    """Per digit, its fitted link lengths against a hand of this size's: the one furthest off, in per cent."""
    size = hand_size(model)
    checks = []
    for d in DIGITS:
        joints = _link_joints(d)
        nominal = NOMINAL_THUMB_LENGTHS_MM if d == "T" else NOMINAL_FINGER_LENGTHS_MM[d]
        fitted = np.asarray(model.digits[d].lengths_mm, float)
        ratio = fitted / (size * np.asarray(nominal))
        # how far out of its band each link is (1: at the edge); a link of no length or a negative one (two labels
        # swapped along the digit) is out of any
        off = [
            abs(np.log(r)) / np.log(hi if r > 1 else 1 / lo) if r > 0 else np.inf
            for r, (lo, hi) in zip(ratio, _LINK_BANDS)
        ]
        k = int(np.argmax(off))
        name = f"{joints[k]}-{joints[k + 1]}"
        v = "pass" if off[k] <= 1.0 else "warn"
        if v == "pass":
            hint = f"furthest off {name}; lengths " + " / ".join(f"{x:.1f}" for x in fitted) + " mm"
        else:
            a, b = digit_marker_labels(d)[k : k + 2]
            where = f"{a} and {b} sit over their joints" if k < 2 else f"{a} sits over its joint and {b} mid-nail"
            hint = (
                f"{name} {fitted[k]:.1f} mm, about {size * nominal[k]:.0f} for this hand's size: check that {where}, "
                f"labels right (each joint is put under its marker); the {DIGIT_NAMES[d]}'s tip is then less sure "
                "than its angles"
            )
        checks.append(Check("links", f"{DIGIT_NAMES[d]} links vs hand size", 100 * ratio[k], "%", v, hint))
    return checks


def offset_checks(model) -> list[Check]:
    """How far each digit's markers sit off its midline (the fitted offsets across the digit), largest per digit."""
    checks = []
    for d in DIGITS:
        offsets = {lab: model.marker_lateral_mm.get(lab, 0.0) for lab in digit_marker_labels(d)}
        lab = max(offsets, key=lambda k: abs(offsets[k]))
        size = abs(offsets[lab])
        v = "pass" if size <= OFFSET_PASS_MM else "warn"
        hint = (
            f"largest {lab}"
            if v == "pass"
            else f"{lab} sits {size:.1f} mm to the side of the {DIGIT_NAMES[d]}'s midline: re-place it on the "
            "midline, or check its label"
        )
        checks.append(Check("markers", f"{DIGIT_NAMES[d]} markers off the midline", size, "mm", v, hint))
    return checks


# A finger's roll, its flexion axes turned about its length (the wrist-MCP line), is the parameter a calibration trial
# shows least: while the finger bends at its MCP alone a roll moves its markers as an abduction does, so only the
# markers' height over the joints and the curl at PIP and DIP tell the two apart (README, *What the tip error is made
# of*). Its error turns a curled finger's tip sideways by the roll times the tip's distance from that line, at most
# the finger's length: 0.6 deg is about 1 mm at the tip of a 95 mm middle finger, the population's worst subjects'
# fingertip error being 1.3 mm in all. The SD is the fit's own (its information matrix, frames taken as
# independent), which on simulated hands covers the true roll error (``benchmarks/tip_error_parts.py``).
ROLL_PASS_DEG = 0.6
ROLL_ITEM = "axes' roll uncertainty"  # the check's item after the finger's name


def reported_rolls(checks) -> dict[str, Check]:
    """The report's roll checks (``roll_checks``) by finger name, from a report's ``checks``."""
    return {c.item.split()[0]: c for c in checks if c.item.endswith(ROLL_ITEM)}


def roll_checks(roll_sd_deg: dict[str, float], model) -> list[Check]:
    """Per finger whose axes the trial decided (``roll_sd_deg``, finger letter to the fit's SD of its roll, deg):
    whether the trial pinned its roll, with what the SD means at the curled fingertip."""
    checks = []
    for d, sd in roll_sd_deg.items():
        name = DIGIT_NAMES[d]
        tip_mm = np.radians(sd) * float(np.sum(model.digits[d].lengths_mm))
        v = "pass" if sd <= ROLL_PASS_DEG else "warn"
        hint = f"up to {tip_mm:.1f} mm sideways at the curled fingertip"
        if v != "pass":
            arch = model.arch is not None and d in "RL"  # the arch's oblique axis turns them about their length too
            hint += (f": the trial shows little of how the {name}'s flexion axes turn about its length"
                     + (" (the palm arch's oblique axis takes up part of it)" if arch else "")
                     + f"; curl the {name} at all three joints in the calibration trial")  # fmt: skip
        checks.append(Check("model", f"{name} {ROLL_ITEM}", sd, "deg", v, hint))
    return checks


def arch_checks(model) -> list[Check]:
    """With the palm arch: whether its 4th carpometacarpal joint moves with the 5th (CMC4 = ratio x CMC5). Real hands
    flex both together, the 5th about twice the 4th (README, the palm's arch); a fit with the 4th turning against the
    5th is the arch taking up some other misfit of the ring and little markers, not an arch."""
    if model.arch is None:
        return []
    ratio = float(model.arch.ratio)
    v = "pass" if ratio >= 0.0 else "warn"
    hint = (
        "CMC4 flexes with CMC5"
        if v == "pass"
        else "the fitted arch turns the 4th metacarpal against the 5th, which no hand does: it is taking up some "
        "other misfit of the ring and little markers; calibrate with the ring and little fingers flexing"
    )
    return [Check("model", "ring/little arch CMC4/CMC5", ratio, "", v, hint)]


def along_checks(model) -> list[Check]:
    """How far each digit's joint markers sit off their joints along it (the fitted offsets along the digit),
    largest per digit. The fit holds them within ``ALONG_MAX_MM``; one there is a warning: the marker is that far
    off its joint, or the offset is taking up some other misfit."""
    checks = []
    for d in DIGITS:
        offsets = {m.label: model.marker_along_mm.get(m.label, 0.0) for m in model.marker_set.digit_markers(d)
                   if m.joint >= 0}  # fmt: skip
        if not offsets:
            continue
        lab = max(offsets, key=lambda k: abs(offsets[k]))
        size = abs(offsets[lab])
        v = "pass" if size < ALONG_MAX_MM - 0.05 else "warn"
        side = "distal" if offsets[lab] > 0 else "proximal"
        hint = (
            f"largest {lab}"
            if v == "pass"
            else f"{lab} sits {size:.1f} mm {side} of its joint, the most the fit allows: check that it is over "
            "its joint line and its label, or the offset is taking up some other misfit"
        )
        checks.append(Check("along", f"{DIGIT_NAMES[d]} markers off their joints", size, "mm", v, hint))
    return checks


def provenance_notes(
    estimated: list[str],
    depths: dict[str, tuple[float, bool]] | None = None,
    wrist_from_trial: bool = True,
    still: tuple[str, ...] = (),
    wrist_axes: bool = False,
) -> list[str]:
    """Which of the model's parameters the trial determined and which came from a prior or the subject file.

    ``depths``: per digit, the fitted correction of its markers' depth (mm) and whether the trial decided it
    (its SD after the fit under half the prior's) or the prior held it. ``wrist_from_trial``: whether the pivot
    fit found the wrist centre (else its estimate from the forearm markers or bracelet held it). ``still``: the
    digits whose base joint barely moved, so that their base joint and axes were held at the geometric estimate.
    ``wrist_axes``: whether the fit found the wrist's deviation axis apart from its flexion axis.
    """
    depth = "the caliper thicknesses in the subject file" + (
        f" ({len(estimated)} of them estimated from hand size)" if estimated else ""
    )
    depths = depths or {}
    seen = [f"{d} {round(v, 1) + 0.0:+.1f} mm" for d, (v, data) in depths.items() if data]  # no "-0.0"
    held = [d for d, (_, data) in depths.items() if not data]
    names = [DIGIT_NAMES[d] for d in still]
    still_names = ", ".join(names[:-1]) + (" and " if len(names) > 1 else "") + names[-1] if names else ""
    joints = "base joints" if len(names) > 1 else "base joint"
    but = f" but the {joints} and axes of the {still_names}" if still else ""
    trial = ("each digit's joint centres, segment lengths and abduction axis (thumb: its rest frame)" + but + ", "
             + ("the wrist centre, " if wrist_from_trial else "")
             + ("how far the wrist's deviation axis lies from its flexion axis, " if wrist_axes else "")
             + "and where each marker sits across its digit relative to the digit's other markers and, where its "
             + "joint moves, how far it sits off that joint along the digit")  # fmt: skip
    if seen:
        trial += f"; how much deeper the joint centres lie than {depth} and the marker height say: " + ", ".join(seen)
    priors = [] if wrist_from_trial else ["the wrist centre (the trial never turns the wrist with the fingers still)"]
    if still:
        priors.append(f"the {joints} and axes of the {still_names}, from the markers' geometry (the trial barely "
                      "moves them)")  # fmt: skip
    if held or not depths:
        which = f" of {', '.join(held)} (their joints moved too little to tell)" if seen else ""
        priors.append(f"how deep the joint centres{which} lie below the markers ({depth}, plus the marker height)")
    priors.append("the part of the markers' offsets across a digit common to all four (the trial cannot tell it from "
                  "the digit's own position: held at zero, markers placed on the midline)")  # fmt: skip
    return [f"from the trial: {trial}", f"from priors: {'; '.join(priors)}"]
