"""The fixed protocol: marker labels, state names, the four EKF sub-chains, CSV columns.

Everything here mirrors ``shared/design/interfaces.md``; other modules import these names
instead of spelling labels out again.
"""

from __future__ import annotations

import functools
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

# The paper's 29 states, in the order of the joint-angle CSV (interfaces.md). Internally radians / mm.
PAPER_STATE_NAMES: tuple[str, ...] = (
    ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz", "wrist_flex", "wrist_dev")
    + tuple(f"{d}_{j}" for d in FINGERS for j in ("MCP_flex", "MCP_abd", "PIP_flex", "DIP_flex"))
    + ("T_TM_flex", "T_TM_abd", "T_TM_rot", "T_MCP_flex", "T_IP_flex")
)
N_PAPER_STATES = len(PAPER_STATE_NAMES)  # 29
# The optional palm arch (core.model.params.PalmArch): one state, the 5th carpometacarpal joint's flexion; the
# 4th flexes by the model's ratio times it. Every state vector has it (30 states); a model without the arch
# never moves it, and no output shows it.
ARCH_STATE = "L_CMC_flex"
STATE_NAMES: tuple[str, ...] = PAPER_STATE_NAMES + (ARCH_STATE,)
N_STATES = len(STATE_NAMES)  # 30
STATE_INDEX: dict[str, int] = {s: i for i, s in enumerate(STATE_NAMES)}
ARCH = STATE_INDEX[ARCH_STATE]  # 29
ANGLE_COLUMNS: tuple[str, ...] = (
    ("frame", "time_s")
    + tuple(s + ("_mm" if s in ("root_tx", "root_ty", "root_tz") else "_deg") for s in PAPER_STATE_NAMES)
    + ("n_missing",)
)
ARCH_COLUMNS: tuple[str, ...] = ("R_CMC_flex_deg", "L_CMC_flex_deg")  # after n_missing, with the arch only

# Points of the positions CSV, in order; the arch's joint centres follow them when the model has it.
POSITION_POINTS: tuple[str, ...] = ("wrist",) + tuple(
    f"{d}_{j}" for d in DIGITS for j in (("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip"))
)
ARCH_POINTS: tuple[str, ...] = ("R_CMC", "L_CMC")
POSITION_COLUMNS: tuple[str, ...] = ("frame", "time_s") + tuple(f"{p}_{a}_mm" for p in POSITION_POINTS for a in "xyz")
ARCH_POSITION_COLUMNS: tuple[str, ...] = tuple(f"{p}_{a}_mm" for p in ARCH_POINTS for a in "xyz")


def angle_columns(arch: bool) -> tuple[str, ...]:
    """The joint-angle CSV's columns up to the quality columns: the arch's two after ``n_missing`` if present."""
    return ANGLE_COLUMNS + (ARCH_COLUMNS if arch else ())


def position_columns(arch: bool) -> tuple[str, ...]:
    return POSITION_COLUMNS + (ARCH_POSITION_COLUMNS if arch else ())


def finger_state_slice(digit: str) -> slice:
    """Indices of a digit's states in the state vector (the arch is no digit's)."""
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


# Label-map targets that are roles rather than protocol labels: a marker mapped to ``forearm``
# is one of the markers rigid on the forearm that carry the root frame instead of the bracelet;
# one mapped to ``palm`` is rigid on the palm (e.g. the bases of the 2nd and 5th metacarpals).
# Such markers keep their own label.
ROLE_FOREARM = "forearm"
ROLE_PALM = "palm"
ROLES: tuple[str, ...] = (ROLE_FOREARM, ROLE_PALM)
DIGIT_MARKER_LABELS: tuple[str, ...] = MARKER_LABELS[4:]
MIN_ROOT_MARKERS = 3


@dataclass(frozen=True)
class DigitMarker:
    """One marker on a digit and what it rides.

    ``joint`` 0-2 (MCP, PIP, DIP; thumb TM, MCP, IP): a skin marker over that joint, on the sphere of
    its thickness about the joint centre, turned by half the joint's flexion (the paper's alpha =
    theta / 2). ``joint`` -1: a marker rigid on ``segment`` 0-2 (proximal, middle, distal phalanx;
    thumb metacarpal, proximal, distal), dorsal of the point ``along`` its length from its proximal
    joint (1 on the distal segment: over the fingertip centre, the protocol's nail marker).
    """

    label: str
    joint: int = -1
    segment: int = 2
    along: float = 1.0

    def __post_init__(self) -> None:
        if self.joint not in (-1, 0, 1, 2) or (self.joint < 0 and self.segment not in (0, 1, 2)):
            raise ValueError(f"{self.label}: a digit marker rides joint 0-2 or is rigid on segment 0-2")

    def beyond(self, joint: int) -> bool:
        """Does the whole of ``joint``'s flexion move this marker (it sits distal of that joint)?"""
        return self.joint > joint if self.joint >= 0 else self.segment >= joint


@functools.cache
def protocol_digit_markers(digit: str) -> tuple[DigitMarker, ...]:
    """The protocol's four: one over each joint, one on the nail (built once per digit: it is asked for often)."""
    labels = digit_marker_labels(digit)
    return tuple(DigitMarker(lab, k) for k, lab in enumerate(labels[:3])) + (DigitMarker(labels[3], -1, 2, 1.0),)


@dataclass(frozen=True)
class MarkerSet:
    """Which markers a model observes, in the order of every internal marker array.

    ``root``: 3 or more markers rigid on the forearm (the bracelet WR1-WR4 by default); then each
    digit's markers (T, I, M, R, L; proximal to distal); then ``palm``: optional markers rigid on the
    palm. ``digits`` describes each digit's markers (:class:`DigitMarker`); empty: the protocol's four.
    """

    root: tuple[str, ...] = BRACELET_LABELS
    palm: tuple[str, ...] = ()
    digits: tuple[tuple[DigitMarker, ...], ...] = ()

    def __post_init__(self) -> None:
        if len(self.root) < MIN_ROOT_MARKERS:
            raise ValueError(f"the root frame needs {MIN_ROOT_MARKERS} or more forearm markers, got {len(self.root)}")
        if self.digits and len(self.digits) != len(DIGITS):
            raise ValueError("a marker set describes all five digits (T, I, M, R, L)")
        for d, markers in zip(DIGITS, self.digits):
            if len(markers) < 2 or markers[-1].joint >= 0:
                raise ValueError(f"digit {d}: two or more markers, the last one rigid on a segment (the nail)")
        clash = sorted((set(self.root) | set(self.palm)) & set(self.digit_labels))
        labels = self.labels
        if clash or len(set(labels)) != len(labels):
            raise ValueError(f"forearm, palm and digit markers must have distinct labels: {clash}")

    def digit_markers(self, digit: str) -> tuple[DigitMarker, ...]:
        return self.digits[DIGITS.index(digit)] if self.digits else protocol_digit_markers(digit)

    @property
    def digit_labels(self) -> tuple[str, ...]:
        return tuple(m.label for d in DIGITS for m in self.digit_markers(d))

    @property
    def is_protocol(self) -> bool:
        """Each digit carries the protocol's four markers."""
        return self.digit_labels == DIGIT_MARKER_LABELS

    @classmethod
    def from_labels(cls, labels: tuple[str, ...]) -> MarkerSet:
        """The marker set whose :attr:`labels` are ``labels`` (root, the 20 digit markers, palm)."""
        n = len(DIGIT_MARKER_LABELS)
        for start in range(len(labels) - n + 1):
            if tuple(labels[start : start + n]) == DIGIT_MARKER_LABELS:
                return cls(tuple(labels[:start]), tuple(labels[start + n :]))
        raise ValueError("the labels do not hold the 20 digit markers in protocol order")

    @property
    def is_bracelet(self) -> bool:
        return self.root == BRACELET_LABELS

    @property
    def labels(self) -> tuple[str, ...]:
        return self.root + self.digit_labels + self.palm

    @property
    def n(self) -> int:
        return len(self.labels)

    @property
    def index(self) -> dict[str, int]:
        return {lab: i for i, lab in enumerate(self.labels)}

    @property
    def root_rows(self) -> tuple[int, ...]:
        return tuple(range(len(self.root)))

    @property
    def palm_rows(self) -> tuple[int, ...]:
        start = len(self.root) + len(self.digit_labels)
        return tuple(range(start, start + len(self.palm)))

    @property
    def digit_slice(self) -> slice:
        return slice(len(self.root), len(self.root) + len(self.digit_labels))

    def digit_rows(self, *digits: str) -> tuple[int, ...]:
        idx = self.index
        return tuple(idx[m.label] for d in digits for m in self.digit_markers(d))

    def subchains(self, arch: bool = False) -> tuple[SubChain, ...]:
        """The paper's four sub-filters; palm markers join index-middle-wrist (they see the wrist); the palm
        arch, if the model has it, joins ring-little (only the ring and little fingers' markers see it).

        Markers are listed in the order the filters take them in (see ``core.tracking.ekf.update``): palm
        markers before the fingers, each digit proximal to distal.
        """
        return (
            SubChain("root", tuple(range(0, 6)), self.root_rows, "lab"),
            SubChain("index_middle_wrist", tuple(range(6, 16)), self.palm_rows + self.digit_rows("I", "M"), "root"),
            SubChain("thumb", tuple(range(24, 29)), self.digit_rows("T"), "palm"),
            SubChain(
                "ring_little", tuple(range(16, 24)) + ((ARCH,) if arch else ()), self.digit_rows("R", "L"), "palm"
            ),
        )


PROTOCOL_MARKER_SET = MarkerSet()


def marker_set_from_map(label_map: dict[str, str] | None) -> MarkerSet:
    """The marker set a label map describes: its ``forearm`` markers (if any) replace the bracelet,
    its ``palm`` markers are added; both in the map's order. Raises ValueError for 1-2 forearm markers."""
    label_map = label_map or {}
    root = tuple(k for k, v in label_map.items() if v == ROLE_FOREARM)
    palm = tuple(k for k, v in label_map.items() if v == ROLE_PALM)
    return MarkerSet(root or BRACELET_LABELS, palm)


SUBCHAINS: tuple[SubChain, ...] = PROTOCOL_MARKER_SET.subchains()
SUBCHAIN_BY_NAME: dict[str, SubChain] = {c.name: c for c in SUBCHAINS}
