"""The hand as a tree of frames: the builder and the flat arrays the compiled kinematics read.

Each frame has a parent, a constant offset (rotation ``R0``, translation ``t0`` in the parent
frame) and optionally one revolute joint about a fixed local axis, driven by ``scale * q[state]``.
The skin-stretch marker model (alpha = theta / 2) is a frame of its own per joint marker: it
shares the joint's state with ``scale = 0.5``. Points (markers, joint centres, fingertip
centres) are fixed in a frame. A left hand is the mirror image of a right hand: a reflection
``diag(-1, 1, 1)`` sits between the root frame and the wrist (``det0`` is -1 below it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from handtrack.model.layout import ARCH_POINTS, ARCH_STATE, DIGITS, POSITION_POINTS, STATE_INDEX
from handtrack.model.params import HandModel

_X, _Y, _Z = np.eye(3)
MIRROR = np.diag([-1.0, 1.0, 1.0])
_EYE = np.eye(3)  # read-only constants the builder stacks into new arrays (one np.eye per frame cost a fifth of it)
_EYE.setflags(write=False)
_NO_AXIS = np.zeros(3)
_NO_AXIS.setflags(write=False)


class TreeArrays(NamedTuple):
    """The arrays of a :class:`KinematicTree` that compiled code reads (numba takes named tuples)."""

    parent: np.ndarray  # (F,) int64, -1 for the root
    rot0: np.ndarray  # (F, 3, 3)
    trans0: np.ndarray  # (F, 3)
    axis: np.ndarray  # (F, 3) local unit axis (zeros: no joint)
    state: np.ndarray  # (F,) int64 state index, -1 for no joint
    scale: np.ndarray  # (F,)
    det0: np.ndarray  # (F,) determinant of rot0 (-1 for the left-hand mirror)
    point_frame: np.ndarray  # (P,) int64
    point_local: np.ndarray  # (P, 3)
    ancestors: np.ndarray  # (F, D) int64 joint frames on the path root->frame (incl.), -1 padded


@dataclass(frozen=True)
class KinematicTree:
    """The hand as a frame tree (see module docstring): its arrays and the names of its frames and points."""

    arrays: TreeArrays
    frame_names: tuple[str, ...]
    point_names: tuple[str, ...]


class _TreeBuilder:
    def __init__(self) -> None:
        self.frames: list[tuple[str, int, np.ndarray, np.ndarray, np.ndarray, int, float]] = []
        self.points: list[tuple[str, int, np.ndarray]] = []
        self.index: dict[str, int] = {}

    def frame(self, name, parent, rot0=None, trans0=(0, 0, 0), axis=None, state=None, scale=1.0) -> str:
        p = -1 if parent is None else self.index[parent]
        r = _EYE if rot0 is None else np.asarray(rot0, float)
        ax = _NO_AXIS if axis is None else np.asarray(axis, float)
        s = -1 if state is None else STATE_INDEX[state]
        self.index[name] = len(self.frames)
        self.frames.append((name, p, r, np.asarray(trans0, float), ax, s, float(scale)))
        return name

    def point(self, name, frame, local=(0, 0, 0)) -> None:
        self.points.append((name, self.index[frame], np.asarray(local, float)))

    def build(self) -> KinematicTree:
        """Assemble the arrays; the topology (same for every model of one hand) is cached."""
        # the key holds the points too: marker sets differ in their points, not their frames
        key = (tuple((f[0], f[1], f[5]) for f in self.frames), tuple((q[0], q[1]) for q in self.points))
        topo = _TOPOLOGY.get(key)
        if topo is None:
            topo = _TOPOLOGY[key] = self._topology()
        parent, state, anc, point_frame = topo
        rot0 = np.array([f[2] for f in self.frames])
        arrays = TreeArrays(
            parent=parent,
            rot0=rot0,
            trans0=np.array([f[3] for f in self.frames]),
            axis=np.array([f[4] for f in self.frames]),  # axes and scales are geometry (the arch's are fitted)
            state=state,
            scale=np.array([f[6] for f in self.frames]),
            det0=np.sign(np.linalg.det(rot0)),  # geometry, not topology: -1 below a left hand's mirror
            point_frame=point_frame,
            point_local=np.array([p[2] for p in self.points]),
            ancestors=anc,
        )
        return KinematicTree(
            arrays=arrays,
            frame_names=tuple(f[0] for f in self.frames),
            point_names=tuple(p[0] for p in self.points),
        )

    def _topology(self):
        n = len(self.frames)
        parent = np.array([f[1] for f in self.frames], np.int64)
        state = np.array([f[5] for f in self.frames], np.int64)
        chains = []
        for k in range(n):
            path, j = [], k
            while j >= 0:
                if state[j] >= 0:
                    path.append(j)
                j = parent[j]
            chains.append(path[::-1])
        depth = max(len(c) for c in chains)
        anc = -np.ones((n, depth), np.int64)
        for k, c in enumerate(chains):
            anc[k, : len(c)] = c
        point_frame = np.array([p[1] for p in self.points], np.int64)
        return parent, state, anc, point_frame


_TOPOLOGY: dict[tuple, tuple] = {}


def rotvec_matrix(rotvec) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues); cheaper than scipy for one vector."""
    v = np.asarray(rotvec, float)
    angle = float(np.sqrt(v @ v))
    if angle < 1e-12:
        return _EYE.copy()
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return _EYE + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def matrix_rotvec(rot) -> np.ndarray:
    """Rotation vector (angle in [0, pi]) of a rotation matrix, through its unit quaternion taken from the largest of
    its four squared components (Shepperd 1978, as scipy's ``Rotation.from_matrix``); cheaper than scipy for one."""
    m = np.asarray(rot, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    k = int(np.argmax([m[0, 0], m[1, 1], m[2, 2], tr]))
    if k == 3:
        quat = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1], 1.0 + tr])
    else:
        i, j, n = k, (k + 1) % 3, (k + 2) % 3
        quat = np.empty(4)
        quat[i] = 1.0 - tr + 2.0 * m[i, i]
        quat[j] = m[j, i] + m[i, j]
        quat[n] = m[n, i] + m[i, n]
        quat[3] = m[n, j] - m[j, n]
    quat /= np.sqrt(quat @ quat)
    if quat[3] < 0.0:
        quat = -quat
    s = float(np.sqrt(quat[:3] @ quat[:3]))
    angle = 2.0 * np.arctan2(s, quat[3])
    # small angles: angle / sin(angle / 2) -> 2 (its series), where the division would lose digits
    scale = 2.0 + angle**2 / 12.0 + 7.0 * angle**4 / 2880.0 if angle < 1e-3 else angle / s
    return scale * quat[:3]


def wrist_dev_axis_point(model: HandModel) -> np.ndarray | None:
    """A point of the wrist's deviation axis (which runs along the palm's z), palm frame at zero deviation, mm:
    ``wrist_dev_offset_mm`` from the wrist centre towards the middle finger's MCP centre; None for the paper's one
    wrist centre, where both axes cross."""
    if model.wrist_dev_offset_mm == 0.0:
        return None
    towards = np.asarray(model.digits["M"].base_mm, float)
    if towards[0] == 0.0 and towards[2] == 0.0:  # on the palm's y, as a calibrated model's middle MCP is (its
        # gauge): the offset along y exactly, so that the MCP's distance does not enter it by rounding
        return np.array([0.0, np.copysign(model.wrist_dev_offset_mm, towards[1]), 0.0])
    return model.wrist_dev_offset_mm * towards / np.linalg.norm(towards)


def build_tree(model: HandModel) -> KinematicTree:
    """Lay the model out as a frame tree; points: the model's markers, then :data:`POSITION_POINTS` (and, with
    the palm arch, :data:`ARCH_POINTS`). The arch's two frames sit between the palm and the ring and little
    fingers' rest frames: the finger's base hangs on its metacarpal, which turns about the CMC joint."""
    b = _TreeBuilder()
    ms = model.marker_set  # made (and checked) on every access: once here
    b.frame("root_t", None)  # origin = root translation state (handled in the kernel)
    b.frame("root_rx", "root_t", axis=_X, state="root_rx")
    b.frame("root_ry", "root_rx", axis=_Y, state="root_ry")
    b.frame("root", "root_ry", axis=_Z, state="root_rz")
    b.frame("hand", "root", rot0=np.eye(3) if model.hand == "right" else MIRROR)
    b.frame("wrist_flex", "hand", axis=-_X, state="wrist_flex")
    offset = wrist_dev_axis_point(model)
    if offset is None:
        b.frame("palm", "wrist_flex", axis=_Z, state="wrist_dev")
    else:  # the deviation axis (the palm's z) through that point, distal of the flexion axis
        b.frame("wrist_dev", "wrist_flex", trans0=offset, axis=_Z, state="wrist_dev")
        b.frame("palm", "wrist_dev", trans0=-offset)
    marker_frames: dict[str, tuple[str, tuple[float, float, float]]] = {}
    joint_frames: dict[str, str] = {}
    carrier = {d: ("palm", np.zeros(3)) for d in DIGITS}  # the frame a digit's base hangs on, and its origin
    arch = model.arch
    if arch is not None:
        axis = -np.asarray(arch.axis, float) / np.linalg.norm(arch.axis)
        for d, scale in (("R", arch.ratio), ("L", 1.0)):
            c = np.asarray(arch.centre_mm[d], float)
            turn = rotvec_matrix(axis * scale * arch.offset_rad)  # about the joint's own axis: it commutes with it
            b.frame(f"{d}_CMC", "palm", rot0=turn, trans0=c, axis=axis, state=ARCH_STATE, scale=scale)
            carrier[d] = (f"{d}_CMC", c)
            joint_frames[f"{d}_CMC"] = f"{d}_CMC"
    for d in DIGITS:
        g = model.digits[d]
        r0 = rotvec_matrix(g.base_rotvec)
        l1, l2, l3 = g.lengths_mm
        on, origin = carrier[d]
        base = np.asarray(g.base_mm, float) - origin
        if d == "T":
            b.frame("T_abd", on, rot0=r0, trans0=base, axis=_Z, state="T_TM_abd")
            b.frame("T_rot", "T_abd", axis=_Y, state="T_TM_rot")
            b.frame("T_TM", "T_rot", axis=-_X, state="T_TM_flex")
            b.frame("T_MCP", "T_TM", trans0=(0, l1, 0), axis=-_X, state="T_MCP_flex")
            b.frame("T_IP", "T_MCP", trans0=(0, l2, 0), axis=-_X, state="T_IP_flex")
            b.frame("T_tip", "T_IP", trans0=(0, l3, 0))
            joints = [
                ("T_rot", (0, 0, 0), "T_TM_flex"),
                ("T_TM", (0, l1, 0), "T_MCP_flex"),
                ("T_MCP", (0, l2, 0), "T_IP_flex"),
            ]
            segments = ("T_TM", "T_MCP", "T_IP")
            joint_frames.update({"T_TM": "T_abd", "T_MCP": "T_MCP", "T_IP": "T_IP", "T_tip": "T_tip"})
        else:
            b.frame(f"{d}_abd", on, rot0=r0, trans0=base, axis=_Z, state=f"{d}_MCP_abd")
            b.frame(f"{d}_MCP", f"{d}_abd", axis=-_X, state=f"{d}_MCP_flex")
            b.frame(f"{d}_PIP", f"{d}_MCP", trans0=(0, l1, 0), axis=-_X, state=f"{d}_PIP_flex")
            b.frame(f"{d}_DIP", f"{d}_PIP", trans0=(0, l2, 0), axis=-_X, state=f"{d}_DIP_flex")
            b.frame(f"{d}_tip", f"{d}_DIP", trans0=(0, l3, 0))
            joints = [
                (f"{d}_abd", (0, 0, 0), f"{d}_MCP_flex"),
                (f"{d}_MCP", (0, l1, 0), f"{d}_PIP_flex"),
                (f"{d}_PIP", (0, l2, 0), f"{d}_DIP_flex"),
            ]
            segments = (f"{d}_MCP", f"{d}_PIP", f"{d}_DIP")
            joint_frames.update(
                {f"{d}_MCP": f"{d}_abd", f"{d}_PIP": f"{d}_PIP", f"{d}_DIP": f"{d}_DIP", f"{d}_tip": f"{d}_tip"}
            )
        for m in ms.digit_markers(d):
            r = model.marker_radius_mm(m.label)
            c = float(model.marker_lateral_mm.get(m.label, 0.0))  # off the midline, along the flexion axis
            if m.joint >= 0:  # skin-stretch marker: turns about the joint by half the joint's flexion
                parent, offset, st = joints[m.joint]
                b.frame(f"mk_{m.label}", parent, trans0=offset, axis=-_X, state=st, scale=0.5)
                along = float(model.marker_along_mm.get(m.label, 0.0))
                if along == 0.0:
                    marker_frames[m.label] = (f"mk_{m.label}", (c, 0.0, r))
                else:  # off the joint line: that offset on the distal segment's skin, which turns at the whole
                    # angle; a second half turn about the marker's own position gives it (half + half)
                    b.frame(f"mk2_{m.label}", f"mk_{m.label}", trans0=(c, 0.0, r), axis=-_X, state=st, scale=0.5)
                    marker_frames[m.label] = (f"mk2_{m.label}", (0.0, along, 0.0))
            elif m.segment == 2 and m.along == 1.0:  # over the fingertip centre (the nail marker)
                marker_frames[m.label] = (f"{d}_tip", (c, 0.0, r))
            else:  # rigid on a segment, dorsal of a point along it
                marker_frames[m.label] = (segments[m.segment], (c, m.along * g.lengths_mm[m.segment], r))
    for lab, corner in zip(ms.root, model.root_template_mm()):
        marker_frames[lab] = ("hand", tuple(corner))
    for lab in ms.palm:
        marker_frames[lab] = ("palm", tuple(model.palm_markers_mm[lab]))
    for lab in ms.labels:
        b.point(lab, *marker_frames[lab])
    b.point("wrist", "wrist_flex")  # the wrist centre: on the flexion axis (the palm's origin at zero deviation)
    for name in POSITION_POINTS[1:] + (ARCH_POINTS if arch is not None else ()):
        b.point(name, joint_frames[name])
    return b.build()
