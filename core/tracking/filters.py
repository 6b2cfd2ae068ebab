"""The filter bank of a tracker: which states and markers each filter owns, its noise and limits.

Cascade (the paper): root -> index-middle-wrist -> thumb, ring-little, each on its own markers;
full: one filter of every state (29, or 30 with the palm arch) on every marker. Built once per tracker into a
:class:`~core.tracking.bundles.FilterBank` that the compiled step reads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtrack.model.layout import ARCH, DIGITS, FINGERS, N_PAPER_STATES, N_STATES, STATE_INDEX, MarkerSet
from handtrack.model.params import MISFIT_NOTE_MM, HandModel, misfit_mm
from handtrack.tracking.bundles import FilterBank
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.uncertainty import STATE_DIGIT, factors, sd_scale

DEG = np.pi / 180.0
_STAGES = {"root": 0, "index_middle_wrist": 1, "thumb": 2, "ring_little": 2}


@dataclass(frozen=True)
class FilterSpec:
    """One filter of the bank: its states, its markers, the model evaluation (stage) it uses."""

    name: str
    idx: np.ndarray  # model states it owns
    rows: np.ndarray  # markers it observes, in update order
    stage: int  # 0: at the prediction, 1: after the root's update, 2: after the wrist's
    size: int  # covariance size (n, or 2n with velocities)


def state_sd(opts: TrackerOptions, accel: bool) -> np.ndarray:
    """Per-state SD in internal units (mm, rad) for velocity (random walk) or acceleration."""
    suffix = "accel_sd" if accel else "velocity_sd"
    g = {k: getattr(opts, f"{k}_{suffix}") for k in ("root_translation", "root_rotation", "wrist", "finger", "thumb")}
    sd = np.empty(N_STATES)
    sd[0:3] = g["root_translation"]
    sd[3:6] = g["root_rotation"] * DEG
    sd[6:8] = g["wrist"] * DEG
    sd[8:24] = g["finger"] * DEG
    sd[24:29] = g["thumb"] * DEG
    sd[ARCH] = g["finger"] * DEG  # the arch moves with the ring and little fingers' flexion
    return sd


def flexion_states(digit: str) -> tuple[str, str, str]:
    """The digit's three flexion states, proximal to distal."""
    return (
        ("T_TM_flex", "T_MCP_flex", "T_IP_flex")
        if digit == "T"
        else tuple(f"{digit}_{j}_flex" for j in ("MCP", "PIP", "DIP"))
    )


def skin_slide_states(ms: MarkerSet) -> np.ndarray:
    """(M,) for each marker the flexion state whose half-angle slides it along its joint (-1: none)."""
    out = -np.ones(ms.n, dtype=np.int64)
    index = ms.index
    for d in DIGITS:
        for m in ms.digit_markers(d):
            if m.joint >= 0:
                out[index[m.label]] = STATE_INDEX[flexion_states(d)[m.joint]]
    return out


# The thumb's joint markers carry the option's skin-slide noise where the model misfits the thumb, not where it fits:
# the noise stands for the slide of real thumbs' skin that the 5-DoF chain does not represent (their calibration
# misfit 0.3-3.1 mm on the 18 Qualisys trials, every one over MISFIT_NOTE_MM), and on a thumb the model fits it
# drowns the IP marker's half-angle slide, which shows the IP while the nail marker is hidden (population, tips lost
# first, seeds 0-19: worst forward hidden tip 2.15 -> 1.64 mm, seed 17 right's thumb; README, "The worst subjects'
# thumbs").
# Linear in the misfit up to the level at which a digit misfits, where it is whole (the knuckle's noise the same,
# knuckle_sd_floors).
def misfit_share(model: HandModel) -> np.ndarray:
    """(5,) per digit of DIGITS the share of its misfit-bound noise it carries: its calibration misfit
    (``params.misfit_mm``) over MISFIT_NOTE_MM, at most 1; 1 where the model's meta does not give the misfit (a
    model calibrated before its residuals were stored)."""
    return np.minimum(1.0, misfit_mm(model, unknown=np.inf) / MISFIT_NOTE_MM)


def thumb_slide_sd_mm(model: HandModel, opts: TrackerOptions) -> float:
    """The thumb's joint markers' skin-slide SD (mm): ``thumb_skin_slide_sd_mm`` times the thumb's
    :func:`misfit_share`."""
    return opts.thumb_skin_slide_sd_mm * float(misfit_share(model)[DIGITS.index("T")])


def skin_slide_variances(model: HandModel, opts: TrackerOptions) -> np.ndarray:
    """(M,) each joint marker's extra variance along its arc (mm^2; 0 for the others): the fingers'
    ``skin_slide_sd_mm``, the thumb's ``thumb_slide_sd_mm``."""
    ms = model.marker_set
    sd = np.zeros(ms.n)
    thumb = thumb_slide_sd_mm(model, opts)
    for d in DIGITS:
        for m in ms.digit_markers(d):
            if m.joint >= 0:
                sd[ms.index[m.label]] = thumb if d == "T" else opts.skin_slide_sd_mm
    return sd**2


def finger_shift(ms: MarkerSet, sd_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fingers' common shift (``TrackerOptions.finger_shift_sd_mm``): per marker the digit (index in DIGITS) whose
    shift it carries (a finger's markers distal of its knuckle; -1 the others), per digit its variance (mm^2; 0 for
    the thumb, and for all with ``sd_mm`` 0), and per digit the two markers (knuckle, PIP) whose model positions give
    its direction, along the proximal phalanx."""
    digit = -np.ones(ms.n, dtype=np.int64)
    var = np.zeros(len(DIGITS))
    axis = -np.ones((len(DIGITS), 2), dtype=np.int64)
    if sd_mm <= 0.0:
        return digit, var, axis
    for k, d in enumerate(DIGITS):
        marks = ms.digit_markers(d)
        if d not in FINGERS or len(marks) < 2 or marks[0].joint != 0:
            continue
        var[k] = sd_mm**2
        axis[k] = ms.index[marks[0].label], ms.index[marks[1].label]
        for m in marks[1:]:
            digit[ms.index[m.label]] = k
    return digit, var, axis


def knuckle_sd_floors(model: HandModel, marker_sd_mm: float, knuckle_sd_mm: float) -> dict[str, float]:
    """Per finger's MCP (knuckle) marker label its SD floor (mm): ``knuckle_sd_mm`` (if larger than ``marker_sd_mm``)
    where the calibration found the finger misfitting, from ``marker_sd_mm`` by the finger's :func:`misfit_share`
    (as the thumb's slide, :func:`thumb_slide_sd_mm`). The
    knuckle's own noise stands for the skin's slide over the MCP joint on real hands (their fingers' misfit
    0.24-1.76 mm on the 18 Qualisys trials, every one over MISFIT_NOTE_MM); on a finger the model fits it lets a
    finger seen by its knuckle marker alone coast through a fast flexion (population seed 28 right's ring)."""
    ms = model.marker_set
    extra = max(0.0, knuckle_sd_mm - marker_sd_mm)
    share = misfit_share(model)
    return {
        m.label: marker_sd_mm + extra * float(share[DIGITS.index(d)])
        for d in FINGERS
        for m in ms.digit_markers(d)
        if m.joint == 0
    }


def marker_variances(model: HandModel, marker_sd_mm: float, knuckle_sd_mm: float = 0.0) -> np.ndarray:
    """Measurement variance per marker (M,): the marker SD (a finger's MCP marker: ``knuckle_sd_mm`` if larger), or
    the calibration's fit residual if larger.

    The residual (RMS per axis of the calibrated model against that marker over the calibration
    frames, stored in the model's meta) is what the model cannot explain: real skin markers over
    a real thumb miss a 5-DoF chain by millimetres. Taking it as noise keeps the innovation gate
    from rejecting good samples of a digit the model only roughly fits. The knuckle's own floor is the skin's
    slide over the MCP joint (``TrackerOptions.knuckle_sd_mm``).
    """
    ms = model.marker_set
    knuckle_floor = knuckle_sd_floors(model, marker_sd_mm, knuckle_sd_mm)
    fit = model.meta.get("marker_residual_mm", {}) if isinstance(model.meta, dict) else {}
    floor = [knuckle_floor.get(lab, marker_sd_mm) for lab in ms.labels]
    sd = np.array([max(f, float(fit.get(lab, 0.0)) / np.sqrt(3.0)) for f, lab in zip(floor, ms.labels)])
    return sd**2


def filter_specs(ms: MarkerSet, scheme: str, cv: bool, arch: bool = False) -> list[FilterSpec]:
    """The filters of a scheme; with ``arch`` the palm arch's state is one of them (ring-little's in the cascade)."""
    if scheme == "cascade":
        parts = [(c.name, c.states, c.markers, _STAGES[c.name]) for c in ms.subchains(arch)]
    else:  # root, palm, then the digits proximal to distal (the update's order)
        states = tuple(range(N_PAPER_STATES)) + ((ARCH,) if arch else ())
        parts = [("full", states, ms.root_rows + ms.palm_rows + ms.digit_rows(*DIGITS), 0)]
    return [
        FilterSpec(name, np.array(s, dtype=np.int64), np.array(r, dtype=np.int64), st, len(s) * (2 if cv else 1))
        for name, s, r, st in parts
    ]


def _noise(spec: FilterSpec, sd: np.ndarray, cv: bool, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Initial covariance and process noise of one filter."""
    idx = spec.idx
    init_sd = np.where(idx < 3, 5.0, 5.0 * DEG)
    if cv:  # rates start near zero; q is the acceleration spectral density
        return np.diag(np.r_[init_sd**2, (sd[idx] * 0.05) ** 2]), sd[idx] ** 2
    return np.diag(init_sd**2), (sd[idx] * dt) ** 2  # random walk: velocity SD x dt per step


def build_bank(
    model: HandModel, opts: TrackerOptions, specs: list[FilterSpec], dt: float, bounds: tuple[np.ndarray, np.ndarray]
) -> FilterBank:
    """The compiled step's view of the filters (covariances at their initial values)."""
    cv = opts.process == "constant_velocity"
    sd = state_sd(opts, accel=cv)
    nf, m = len(specs), max(s.size for s in specs)
    p0 = np.zeros((nf, m + 1, m + 1))  # a spare row and column: a finger's common shift during its update
    qd = np.zeros((nf, max(len(s.idx) for s in specs)))
    sd_filter = np.zeros(N_STATES, dtype=np.int64)
    sd_row = np.zeros(N_STATES, dtype=np.int64)
    for k, s in enumerate(specs):
        p, q = _noise(s, sd, cv, dt)
        p0[k, : s.size, : s.size] = p
        qd[k, : len(s.idx)] = q
        sd_filter[s.idx] = k
        sd_row[s.idx] = np.arange(len(s.idx))
    scale = sd_scale(model, 1.0 / dt, scheme=opts.scheme, process=opts.process)
    k_sd, c_sd, kh_sd, km_sd = factors(
        calibrated=opts.sd_calibration, scheme=opts.scheme, process=opts.process, noise=scale
    )
    shift_digit, shift_var, shift_axis = finger_shift(model.marker_set, opts.finger_shift_sd_mm)
    lo, hi = bounds if opts.joint_limits else (np.full(N_STATES, -np.inf), np.full(N_STATES, np.inf))

    def offsets(parts):
        return np.cumsum([0] + [len(p) for p in parts]).astype(np.int64)

    return FilterBank(
        p3=p0.copy(),
        p0=p0,
        qd=qd,
        sizes=np.array([s.size for s in specs], dtype=np.int64),
        idx_flat=np.concatenate([s.idx for s in specs]),
        idx_off=offsets([s.idx for s in specs]),
        rows_flat=np.concatenate([s.rows for s in specs]),
        rows_off=offsets([s.rows for s in specs]),
        stage=np.array([s.stage for s in specs], dtype=np.int64),
        lo=np.ascontiguousarray(lo, dtype=np.float64),
        hi=np.ascontiguousarray(hi, dtype=np.float64),
        r_var=marker_variances(model, opts.marker_sd_mm, opts.knuckle_sd_mm),
        slide_state=skin_slide_states(model.marker_set),
        slide_var=skin_slide_variances(model, opts),
        shift_digit=shift_digit,
        shift_var=shift_var,
        shift_axis=shift_axis,
        sd_filter=sd_filter,
        sd_row=sd_row,
        sd_k=np.ascontiguousarray(k_sd, dtype=np.float64),
        sd_c=np.ascontiguousarray(c_sd, dtype=np.float64),
        sd_kh=np.ascontiguousarray(kh_sd, dtype=np.float64),
        sd_km=np.ascontiguousarray(km_sd, dtype=np.float64),
        sd_digit=STATE_DIGIT.astype(np.int64),
    )
