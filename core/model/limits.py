"""Physiological joint ranges (deg), generous enough for most healthy hands, and per-subject limits.

The ranges keep the simulator's motions plausible. Calibration searches ``CALIBRATION_MARGIN_DEG``
beyond them (far enough for a subject whose zero posture sits elsewhere, e.g. the thumb's TM, whose
zero is the calibration's rest frame; still far from wrapped or mirrored solutions) and stores the
subject's limits in the model: the physiological range, widened to the range the calibration trial
showed plus ``LEARNED_MARGIN_DEG``. The tracker's optional joint-limit constraint uses the model's
limits, so it never clips a posture the subject's own calibration showed.
"""

from __future__ import annotations

import numpy as np

from handtrack.model.layout import FINGERS, N_STATES, STATE_INDEX

# A finger's MCP hyperextends up to about 45 deg in healthy adults (the AAOS norms' MCP extension, 45 deg), more in
# loose-jointed hands. A 30 deg bound was too tight for the real Qualisys subject: the study's own marker lines put
# the little finger's MCP at -32 deg in Pinky_flexion_trial1, past it.
MCP_HYPEREXTENSION_DEG = 45

LIMITS_DEG: dict[str, tuple[float, float]] = {
    "wrist_flex": (-80, 85), "wrist_dev": (-40, 30),
    **{f"{d}_MCP_flex": (-MCP_HYPEREXTENSION_DEG, 100) for d in FINGERS}, **{f"{d}_MCP_abd": (-30, 30) for d in FINGERS},
    **{f"{d}_PIP_flex": (-10, 115) for d in FINGERS}, **{f"{d}_DIP_flex": (-20, 90) for d in FINGERS},
    "T_TM_flex": (-60, 80), "T_TM_abd": (-60, 80), "T_TM_rot": (-60, 60),
    "T_MCP_flex": (-30, 90), "T_IP_flex": (-30, 100),
    # the 5th CMC: active flexion about 25 deg, passive up to about 44 (issue 15's sources); a little extension
    "L_CMC_flex": (-10, 45),
}  # fmt: skip


CALIBRATION_MARGIN_DEG = 20.0
LEARNED_MARGIN_DEG = 10.0
# The thumb's TM has no anatomical zero (its rest frame is a calibration pose), so its degrees mean something
# else on every subject: its learned limits keep a wider margin past what the calibration showed (a population
# subject's grasp took TM abduction 20 deg past its calibration's range, and a 10 deg margin clipped it: the
# thumb tip went 15 mm off its markers).
TM_LEARNED_MARGIN_DEG = 30.0
LIMITS_KEY = "joint_limits_deg"  # in a model's meta: {state: [lo, hi]} learned by calibration


def state_bounds(model=None, widen_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (29,) in internal units (mm unbounded, rad), root unbounded: the
    physiological ranges widened by ``widen_deg``, or the limits calibration learned for ``model``."""
    limits = dict(LIMITS_DEG)
    meta = getattr(model, "meta", None)
    if isinstance(meta, dict) and isinstance(meta.get(LIMITS_KEY), dict):
        limits |= {k: tuple(v) for k, v in meta[LIMITS_KEY].items() if k in LIMITS_DEG}
    lo = np.full(N_STATES, -np.inf)
    hi = np.full(N_STATES, np.inf)
    for name, (a, b) in limits.items():
        lo[STATE_INDEX[name]], hi[STATE_INDEX[name]] = np.radians(a - widen_deg), np.radians(b + widen_deg)
    return lo, hi


def learned_limits(angles_deg: np.ndarray, names: tuple[str, ...]) -> tuple[dict[str, list[float]], list[str]]:
    """Per-subject limits from the calibration's angles (T, len(names); deg): each physiological range
    widened to the 1st-99th percentile of the angles plus ``LEARNED_MARGIN_DEG`` (the TM's: ``TM_LEARNED_MARGIN_DEG``);
    and a note per widened joint."""
    limits, notes = {}, []
    for k, name in enumerate(names):
        a, b = LIMITS_DEG[name]
        p_lo, p_hi = np.nanpercentile(angles_deg[:, k], [1, 99])
        margin = TM_LEARNED_MARGIN_DEG if name.startswith("T_TM") else LEARNED_MARGIN_DEG
        lo = round(min(a, float(p_lo) - margin), 0)  # whole degrees: a hair past the range is not news
        hi = round(max(b, float(p_hi) + margin), 0)
        limits[name] = [lo, hi]
        if lo < a or hi > b:
            notes.append(f"{name} limits {lo:.0f}..{hi:.0f} deg (physiological {a}..{b}): the calibration reached "
                         f"{p_lo:.0f}..{p_hi:.0f}")  # fmt: skip
    return limits, notes
