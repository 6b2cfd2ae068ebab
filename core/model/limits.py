"""Physiological joint ranges (deg), generous enough for any healthy hand.

Used by the simulator to keep motions plausible, by calibration's frame-wise inverse
kinematics to stay out of wrapped or mirrored solutions, and by the tracker's optional
joint-limit constraint.
"""

from __future__ import annotations

import numpy as np

from handtrack.model.layout import FINGERS, N_STATES, STATE_INDEX

LIMITS_DEG: dict[str, tuple[float, float]] = {
    "wrist_flex": (-80, 85), "wrist_dev": (-40, 30),
    **{f"{d}_MCP_flex": (-30, 100) for d in FINGERS}, **{f"{d}_MCP_abd": (-30, 30) for d in FINGERS},
    **{f"{d}_PIP_flex": (-10, 115) for d in FINGERS}, **{f"{d}_DIP_flex": (-20, 90) for d in FINGERS},
    "T_TM_flex": (-60, 80), "T_TM_abd": (-60, 80), "T_TM_rot": (-60, 60),
    "T_MCP_flex": (-30, 90), "T_IP_flex": (-30, 100),
}  # fmt: skip


def state_bounds() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds (29,) in internal units (mm unbounded, rad), root unbounded."""
    lo = np.full(N_STATES, -np.inf)
    hi = np.full(N_STATES, np.inf)
    for name, (a, b) in LIMITS_DEG.items():
        lo[STATE_INDEX[name]], hi[STATE_INDEX[name]] = np.radians(a), np.radians(b)
    return lo, hi
