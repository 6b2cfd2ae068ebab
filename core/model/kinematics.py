"""Forward kinematics and analytic Jacobians of the 29-DoF hand model.

The hand is built as a tree of frames. Each frame has a parent, a constant offset
(rotation ``R0``, translation ``t0`` in the parent frame) and optionally one revolute joint
about a fixed local axis, driven by ``scale * q[state]``. The skin-stretch marker model
(alpha = theta / 2) is a frame of its own per joint marker: it shares the joint's state with
``scale = 0.5``. Points (markers, joint centres, fingertip centres) are fixed in a frame.

The derivative of a point ``p`` with respect to a joint ``k`` is
``scale_k * a_k x (p - o_k)`` with ``a_k`` the joint axis and ``o_k`` the frame origin in
the lab; the root translation has the identity as Jacobian. A left hand is the mirror image
of a right hand: a reflection ``diag(-1, 1, 1)`` sits between the root frame and the wrist,
and the axes below it change sign (``det`` is tracked per frame), so both are exact.

The kernel is compiled with numba (cached on disk); a tree is built once per model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from core.model.layout import (
    DIGITS,
    FINGERS,
    MARKER_LABELS,
    N_MARKERS,
    N_STATES,
    POSITION_POINTS,
    STATE_INDEX,
    digit_marker_labels,
)
from core.model.params import HandModel

N_POINTS = N_MARKERS + len(POSITION_POINTS)  # markers first, then the positions-CSV points
_X, _Y, _Z = np.eye(3)
MIRROR = np.diag([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class KinematicTree:
    """Flat arrays describing the hand as a frame tree (see module docstring)."""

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
    frame_names: tuple[str, ...]
    point_names: tuple[str, ...]


class _TreeBuilder:
    def __init__(self) -> None:
        self.frames: list[tuple[str, int, np.ndarray, np.ndarray, np.ndarray, int, float]] = []
        self.points: list[tuple[str, int, np.ndarray]] = []
        self.index: dict[str, int] = {}

    def frame(self, name, parent, rot0=None, trans0=(0, 0, 0), axis=None, state=None, scale=1.0) -> str:
        p = -1 if parent is None else self.index[parent]
        r = np.eye(3) if rot0 is None else np.asarray(rot0, float)
        ax = np.zeros(3) if axis is None else np.asarray(axis, float)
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
        parent, state, axis, scale, anc, point_frame = topo
        rot0 = np.array([f[2] for f in self.frames])
        return KinematicTree(
            parent=parent,
            rot0=rot0,
            trans0=np.array([f[3] for f in self.frames]),
            axis=axis,
            state=state,
            scale=scale,
            det0=np.sign(np.linalg.det(rot0)),  # geometry, not topology: -1 below a left hand's mirror
            point_frame=point_frame,
            point_local=np.array([p[2] for p in self.points]),
            ancestors=anc,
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
        axis = np.array([f[4] for f in self.frames])
        scale = np.array([f[6] for f in self.frames])
        point_frame = np.array([p[1] for p in self.points], np.int64)
        return parent, state, axis, scale, anc, point_frame


_TOPOLOGY: dict[tuple, tuple] = {}


def rotvec_matrix(rotvec) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues); cheaper than scipy for one vector."""
    v = np.asarray(rotvec, float)
    angle = float(np.sqrt(v @ v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * (kx @ kx)


def build_tree(model: HandModel) -> KinematicTree:
    """Lay the model out as a frame tree; points: the model's markers, then :data:`POSITION_POINTS`."""
    b = _TreeBuilder()
    b.frame("root_t", None)  # origin = root translation state (handled in the kernel)
    b.frame("root_rx", "root_t", axis=_X, state="root_rx")
    b.frame("root_ry", "root_rx", axis=_Y, state="root_ry")
    b.frame("root", "root_ry", axis=_Z, state="root_rz")
    b.frame("hand", "root", rot0=np.eye(3) if model.hand == "right" else MIRROR)
    b.frame("wrist_flex", "hand", axis=-_X, state="wrist_flex")
    b.frame("palm", "wrist_flex", axis=_Z, state="wrist_dev")
    marker_frames: dict[str, tuple[str, tuple[float, float, float]]] = {}
    joint_frames: dict[str, str] = {}
    for d in DIGITS:
        g = model.digits[d]
        r0 = rotvec_matrix(g.base_rotvec)
        l1, l2, l3 = g.lengths_mm
        labels = digit_marker_labels(d)
        rad = [model.marker_radius_mm(lab) for lab in labels[:3]]
        rad_tip = model.marker_radius_mm(labels[3])
        if d == "T":
            b.frame("T_abd", "palm", rot0=r0, trans0=g.base_mm, axis=_Z, state="T_TM_abd")
            b.frame("T_rot", "T_abd", axis=_Y, state="T_TM_rot")
            b.frame("T_TM", "T_rot", axis=-_X, state="T_TM_flex")
            b.frame("T_MCP", "T_TM", trans0=(0, l1, 0), axis=-_X, state="T_MCP_flex")
            b.frame("T_IP", "T_MCP", trans0=(0, l2, 0), axis=-_X, state="T_IP_flex")
            b.frame("T_tip", "T_IP", trans0=(0, l3, 0))
            specs = [
                ("T_rot", (0, 0, 0), "T_TM_flex"),
                ("T_TM", (0, l1, 0), "T_MCP_flex"),
                ("T_MCP", (0, l2, 0), "T_IP_flex"),
            ]
            joint_frames.update({"T_TM": "T_abd", "T_MCP": "T_MCP", "T_IP": "T_IP", "T_tip": "T_tip"})
        else:
            b.frame(f"{d}_abd", "palm", rot0=r0, trans0=g.base_mm, axis=_Z, state=f"{d}_MCP_abd")
            b.frame(f"{d}_MCP", f"{d}_abd", axis=-_X, state=f"{d}_MCP_flex")
            b.frame(f"{d}_PIP", f"{d}_MCP", trans0=(0, l1, 0), axis=-_X, state=f"{d}_PIP_flex")
            b.frame(f"{d}_DIP", f"{d}_PIP", trans0=(0, l2, 0), axis=-_X, state=f"{d}_DIP_flex")
            b.frame(f"{d}_tip", f"{d}_DIP", trans0=(0, l3, 0))
            specs = [
                (f"{d}_abd", (0, 0, 0), f"{d}_MCP_flex"),
                (f"{d}_MCP", (0, l1, 0), f"{d}_PIP_flex"),
                (f"{d}_PIP", (0, l2, 0), f"{d}_DIP_flex"),
            ]
            joint_frames.update(
                {f"{d}_MCP": f"{d}_abd", f"{d}_PIP": f"{d}_PIP", f"{d}_DIP": f"{d}_DIP", f"{d}_tip": f"{d}_tip"}
            )
        for lab, (parent, offset, st), r in zip(labels[:3], specs, rad):
            # skin-stretch marker: turns about the joint by half the joint's flexion
            b.frame(f"mk_{lab}", parent, trans0=offset, axis=-_X, state=st, scale=0.5)
            marker_frames[lab] = (f"mk_{lab}", (0.0, 0.0, r))
        marker_frames[labels[3]] = (f"{d}_tip", (0.0, 0.0, rad_tip))
    ms = model.marker_set
    for lab, corner in zip(ms.root, model.root_template_mm()):
        marker_frames[lab] = ("hand", tuple(corner))
    for lab in ms.palm:
        marker_frames[lab] = ("palm", tuple(model.palm_markers_mm[lab]))
    for lab in ms.labels:
        b.point(lab, *marker_frames[lab])
    b.point("wrist", "palm")
    for name in POSITION_POINTS[1:]:
        b.point(name, joint_frames[name])
    return b.build()


@numba.njit(cache=True, inline="always")
def _axis_rotation(axis: np.ndarray, angle: float, out: np.ndarray) -> None:
    """Rodrigues rotation about a unit ``axis`` by ``angle`` written into ``out`` (3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    v = 1.0 - c
    out[0, 0] = c + x * x * v
    out[0, 1] = x * y * v - z * s
    out[0, 2] = x * z * v + y * s
    out[1, 0] = y * x * v + z * s
    out[1, 1] = c + y * y * v
    out[1, 2] = y * z * v - x * s
    out[2, 0] = z * x * v - y * s
    out[2, 1] = z * y * v + x * s
    out[2, 2] = c + z * z * v


@numba.njit(cache=True, inline="always")
def _matmul3(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@numba.njit(cache=True, nogil=True)
def _frames(q, parent, rot0, trans0, axis, state, scale, det0, rw, ow, aw, det, m, rot):
    """World rotation ``rw``, origin ``ow`` and effective joint axis ``aw`` of every frame.

    ``det``, ``m`` and ``rot`` are scratch buffers ((F,), (3, 3), (3, 3)).
    """
    _frames_upto(q, parent, rot0, trans0, axis, state, scale, det0, rw, ow, aw, det, m, rot, parent.shape[0])


@numba.njit(cache=True, nogil=True)
def _frames_upto(q, parent, rot0, trans0, axis, state, scale, det0, rw, ow, aw, det, m, rot, nf):
    """:func:`_frames` for the first ``nf`` frames only (a frame's parents come before it)."""
    for k in range(nf):
        p = parent[k]
        if p < 0:  # the root: lab frame turned by nothing, origin at the translation states
            for i in range(3):
                for j in range(3):
                    m[i, j] = rot0[k, i, j]
                ow[k, i] = q[i] + trans0[k, i]
            det[k] = det0[k]
        else:
            _matmul3(rw[p], rot0[k], m)
            det[k] = det[p] * det0[k]
            for i in range(3):
                ow[k, i] = (
                    ow[p, i] + rw[p, i, 0] * trans0[k, 0] + rw[p, i, 1] * trans0[k, 1] + rw[p, i, 2] * trans0[k, 2]
                )
        s = state[k]
        if s >= 0:
            _axis_rotation(axis[k], scale[k] * q[s], rot)
            _matmul3(m, rot, rw[k])
            for i in range(3):
                aw[k, i] = det[k] * (m[i, 0] * axis[k, 0] + m[i, 1] * axis[k, 1] + m[i, 2] * axis[k, 2])
        else:
            rw[k] = m
            aw[k, 0] = 0.0
            aw[k, 1] = 0.0
            aw[k, 2] = 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _place_point(i, ow, rw, point_frame, point_local, pts):
    """Lab position of point ``i`` from its frame's world pose."""
    f = point_frame[i]
    for r in range(3):
        pts[i, r] = (
            ow[f, r]
            + rw[f, r, 0] * point_local[i, 0]
            + rw[f, r, 1] * point_local[i, 1]
            + rw[f, r, 2] * point_local[i, 2]
        )


@numba.njit(cache=True, nogil=True, inline="always")
def _point_jacobian(i, ow, aw, point_frame, ancestors, state, scale, pts, jac):
    """Jacobian row block of point ``i`` (3, 29): identity for the root translation, ``scale a x lever`` per joint."""
    f = point_frame[i]
    for r in range(3):
        for c in range(jac.shape[2]):
            jac[i, r, c] = 0.0
        jac[i, r, r] = 1.0
    for a in range(ancestors.shape[1]):
        k = ancestors[f, a]
        if k < 0:
            break
        s = state[k]
        sc = scale[k]
        dx = pts[i, 0] - ow[k, 0]
        dy = pts[i, 1] - ow[k, 1]
        dz = pts[i, 2] - ow[k, 2]
        ax, ay, az = aw[k, 0], aw[k, 1], aw[k, 2]
        jac[i, 0, s] += sc * (ay * dz - az * dy)
        jac[i, 1, s] += sc * (az * dx - ax * dz)
        jac[i, 2, s] += sc * (ax * dy - ay * dx)


@numba.njit(cache=True, nogil=True)
def _fk_jac(q, parent, rot0, trans0, axis, state, scale, det0, point_frame, point_local, ancestors, n_jac, pts, jac):
    nf = parent.shape[0]
    rw = np.empty((nf, 3, 3))
    ow = np.empty((nf, 3))
    aw = np.empty((nf, 3))
    det = np.empty(nf)
    m = np.empty((3, 3))
    rot = np.empty((3, 3))
    _frames(q, parent, rot0, trans0, axis, state, scale, det0, rw, ow, aw, det, m, rot)
    for i in range(point_frame.shape[0]):
        _place_point(i, ow, rw, point_frame, point_local, pts)
    for i in range(n_jac):
        _point_jacobian(i, ow, aw, point_frame, ancestors, state, scale, pts, jac)


@numba.njit(cache=True, nogil=True)
def _fk_jac_rows(
    q,
    parent,
    rot0,
    trans0,
    axis,
    state,
    scale,
    det0,
    point_frame,
    point_local,
    ancestors,
    rows,
    n_rows,
    pts,
    jac,
    rw,
    ow,
    aw,
    det,
    m,
    rot,
):
    """Like :func:`_fk_jac` but only for the points ``rows[:n_rows]``, with caller-owned scratch.

    The cascade's filters each need a few markers' positions and Jacobians; evaluating every
    point at every stage was most of a frame's work.
    """
    upto = 0  # frames are stored parents first: only those up to the last one these points hang on
    for k in range(n_rows):
        upto = max(upto, point_frame[rows[k]] + 1)
    _frames_upto(q, parent, rot0, trans0, axis, state, scale, det0, rw, ow, aw, det, m, rot, upto)
    for k in range(n_rows):
        _place_point(rows[k], ow, rw, point_frame, point_local, pts)
        _point_jacobian(rows[k], ow, aw, point_frame, ancestors, state, scale, pts, jac)


@numba.njit(cache=True, nogil=True)
def _fk_many(qs, parent, rot0, trans0, axis, state, scale, det0, point_frame, point_local, ancestors, out):
    jac = np.empty((0, 3, qs.shape[1]))
    for t in range(qs.shape[0]):
        _fk_jac(
            qs[t], parent, rot0, trans0, axis, state, scale, det0, point_frame, point_local, ancestors, 0, out[t], jac
        )


class HandKinematics:
    """Forward kinematics and Jacobians of one :class:`HandModel`.

    Points are indexed as :attr:`point_names`: the model's markers (:attr:`marker_labels`: the
    24 of the protocol by default), then the 21 points of the positions CSV (wrist, joint
    centres, fingertip centres); ``points(q)[kin.n_markers:]`` are the latter.
    """

    def __init__(self, model: HandModel) -> None:
        self.model = model
        self.tree = build_tree(model)
        t = self.tree
        self._args = (
            t.parent,
            t.rot0,
            t.trans0,
            t.axis,
            t.state,
            t.scale,
            t.det0,
            t.point_frame,
            t.point_local,
            t.ancestors,
        )
        self.point_names = t.point_names
        self.marker_set = model.marker_set
        self.marker_labels = self.marker_set.labels
        self.n_markers = len(self.marker_labels)
        self._pts = np.empty((len(t.point_names), 3))
        self._jac = np.empty((self.n_markers, 3, N_STATES))

    def points(self, q: np.ndarray) -> np.ndarray:
        """All points for one state ``q`` (29,), returned as a new (45, 3) array in mm."""
        out = np.empty((len(self.point_names), 3))
        _fk_jac(np.ascontiguousarray(q, dtype=np.float64), *self._args, 0, out, self._jac)
        return out

    def markers_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Marker positions (M, 3) and their Jacobian (M, 3, 29) for one state (M = n_markers).

        The returned arrays are views of internal buffers, overwritten by the next call;
        copy them to keep them.
        """
        _fk_jac(np.ascontiguousarray(q, dtype=np.float64), *self._args, self.n_markers, self._pts, self._jac)
        return self._pts[: self.n_markers], self._jac

    def points_many(self, qs: np.ndarray) -> np.ndarray:
        """Points for a stack of states (T, 29) -> (T, 45, 3)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.empty((qs.shape[0], len(self.point_names), 3))
        _fk_many(qs, *self._args, out)
        return out

    def subchain_jacobian(self, q: np.ndarray, states, markers) -> tuple[np.ndarray, np.ndarray]:
        """Markers and Jacobian of one sub-chain in the frame its filter works in.

        ``q`` should hold zeros for the states upstream of the sub-chain's frame (root
        states zero: root frame; root and wrist zero: palm frame). Returns positions
        (m, 3) and the Jacobian (3m, n) with rows ordered marker-major (x, y, z per marker).
        """
        pts, jac = self.markers_and_jacobian(q)
        m = np.asarray(markers)
        return pts[m].copy(), jac[m][:, :, np.asarray(states)].reshape(3 * len(m), -1)


POINT_NAMES: tuple[str, ...] = MARKER_LABELS + POSITION_POINTS
__all__ = ["HandKinematics", "KinematicTree", "build_tree", "POINT_NAMES", "N_POINTS", "FINGERS"]
