"""The fixed protocol: marker labels, state names, the four EKF sub-chains, CSV columns.

Everything here mirrors ``shared/design/interfaces.md``; other modules import these names
instead of spelling labels out again.
"""

from __future__ import annotations

from dataclasses import dataclass

DIGITS: tuple[str, ...] = ("T", "I", "M", "R", "L")
FINGERS: tuple[str, ...] = ("I", "M", "R", "L")
DIGIT_NAMES: dict[str, str] = {"T": "thumb", "I": "index", "M": "middle", "R": "ring", "L": "little"}

BRACELET_LABELS: tuple[str, ...] = ("WR1", "WR2", "WR3", "WR4")
THUMB_JOINTS: tuple[str, ...] = ("TM", "MCP", "IP", "TIP")
FINGER_JOINTS: tuple[str, ...] = ("MCP", "PIP", "DIP", "TIP")


def digit_marker_labels(digit: str) -> tuple[str, ...]:
    """The four marker labels of one digit, proximal to distal."""
    joints = THUMB_JOINTS if digit == "T" else FINGER_JOINTS
    return tuple(f"{digit}_{j}" for j in joints)


MARKER_LABELS: tuple[str, ...] = BRACELET_LABELS + tuple(lab for d in DIGITS for lab in digit_marker_labels(d))
N_MARKERS = len(MARKER_LABELS)  # 24
MARKER_INDEX: dict[str, int] = {lab: i for i, lab in enumerate(MARKER_LABELS)}
THICKNESS_LABELS: tuple[str, ...] = MARKER_LABELS[4:]  # one caliper thickness per digit marker

# State vector, in the order of the joint-angle CSV (interfaces.md). Internally radians / mm.
STATE_NAMES: tuple[str, ...] = (
    ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz", "wrist_flex", "wrist_dev")
    + tuple(f"{d}_{j}" for d in FINGERS for j in ("MCP_flex", "MCP_abd", "PIP_flex", "DIP_flex"))
    + ("T_TM_flex", "T_TM_abd", "T_TM_rot", "T_MCP_flex", "T_IP_flex")
)
N_STATES = len(STATE_NAMES)  # 29
STATE_INDEX: dict[str, int] = {s: i for i, s in enumerate(STATE_NAMES)}
ANGLE_COLUMNS: tuple[str, ...] = (
    ("frame", "time_s")
    + tuple(s + ("_mm" if s in ("root_tx", "root_ty", "root_tz") else "_deg") for s in STATE_NAMES)
    + ("n_missing",)
)

# Points of the positions CSV, in order.
POSITION_POINTS: tuple[str, ...] = ("wrist",) + tuple(
    f"{d}_{j}" for d in DIGITS for j in (("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip"))
)
POSITION_COLUMNS: tuple[str, ...] = ("frame", "time_s") + tuple(f"{p}_{a}_mm" for p in POSITION_POINTS for a in "xyz")


def finger_state_slice(digit: str) -> slice:
    """Indices of a digit's states in the 29-state vector."""
    if digit == "T":
        return slice(24, 29)
    base = 8 + 4 * FINGERS.index(digit)
    return slice(base, base + 4)


@dataclass(frozen=True)
class SubChain:
    """One of the paper's four EKF sub-spaces.

    ``frame`` names the frame its observations are expressed in: ``lab`` (raw markers),
    ``root`` (after the root estimate) or ``palm`` (after root and wrist estimates).
    """

    name: str
    states: tuple[int, ...]
    markers: tuple[int, ...]
    frame: str


def _markers(*digits: str) -> tuple[int, ...]:
    return tuple(MARKER_INDEX[lab] for d in digits for lab in digit_marker_labels(d))


SUBCHAINS: tuple[SubChain, ...] = (
    SubChain("root", tuple(range(0, 6)), tuple(range(0, 4)), "lab"),
    SubChain("index_middle_wrist", tuple(range(6, 16)), _markers("I", "M"), "root"),
    SubChain("thumb", tuple(range(24, 29)), _markers("T"), "palm"),
    SubChain("ring_little", tuple(range(16, 24)), _markers("R", "L"), "palm"),
)
SUBCHAIN_BY_NAME: dict[str, SubChain] = {c.name: c for c in SUBCHAINS}
