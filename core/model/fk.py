"""Compiled forward kinematics and analytic Jacobians over a :class:`~core.model.tree.TreeArrays`.

The public kernels, callable from other compiled code (the filter, the frame-wise solver):

- :func:`points_jacobian` — every point's lab position, and the Jacobian of the first ``n_jac``;
- :func:`points_jacobian_rows` — only the points ``rows[:n_rows]`` (the cascade's stages each need
  a few markers), with caller-owned scratch (:func:`new_scratch`);
- :func:`points_many` — the points of a stack of states.

The derivative of a point ``p`` with respect to a joint ``k`` is ``scale_k * a_k x (p - o_k)``
with ``a_k`` the joint axis and ``o_k`` the frame origin in the lab; the root translation has the
identity as Jacobian. Below a left hand's mirror the axes change sign (``det`` per frame), so
both hands are exact.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np


class FkScratch(NamedTuple):
    """Per-frame world poses, reused between calls (F frames)."""

    rw: np.ndarray  # (F, 3, 3) world rotation
    ow: np.ndarray  # (F, 3) world origin
    aw: np.ndarray  # (F, 3) effective joint axis in the lab
    det: np.ndarray  # (F,)
    m: np.ndarray  # (3, 3)
    rot: np.ndarray  # (3, 3)
    angle: np.ndarray  # (F,) the joint angle each local rotation was last made for (NaN: none yet)
    local: np.ndarray  # (F, 3, 3) that local rotation: the cascade's later stages reuse most of them


@numba.njit(cache=True, nogil=True)
def new_scratch(n_frames: int) -> FkScratch:
    return FkScratch(
        np.empty((n_frames, 3, 3)),
        np.empty((n_frames, 3)),
        np.empty((n_frames, 3)),
        np.empty(n_frames),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.full(n_frames, np.nan),
        np.empty((n_frames, 3, 3)),
    )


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


@numba.njit(cache=True, nogil=True, inline="always")
def frames_upto(q, tree, s, nf) -> None:
    """World rotation ``s.rw``, origin ``s.ow`` and joint axis ``s.aw`` of the first ``nf`` frames
    (a frame's parents come before it)."""
    rw, ow, aw, det, m, _, angle, local = s
    parent, rot0, trans0, axis, state, scale, det0 = (
        tree.parent,
        tree.rot0,
        tree.trans0,
        tree.axis,
        tree.state,
        tree.scale,
        tree.det0,
    )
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
        st = state[k]
        if st >= 0:
            ax = axis[k]
            theta = scale[k] * q[st]
            if theta != angle[k]:
                _axis_rotation(ax, theta, local[k])
                angle[k] = theta
            _matmul3(m, local[k], rw[k])
            for i in range(3):
                aw[k, i] = det[k] * (m[i, 0] * ax[0] + m[i, 1] * ax[1] + m[i, 2] * ax[2])
        else:
            rw[k] = m
            aw[k, 0] = 0.0
            aw[k, 1] = 0.0
            aw[k, 2] = 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _place_point(i, point_frame, point_local, ow, rw, pts) -> None:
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
def _point_jacobian(i, point_frame, ancestors, state, scale, ow, aw, pts, jac) -> None:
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
        st = state[k]
        sc = scale[k]
        dx = pts[i, 0] - ow[k, 0]
        dy = pts[i, 1] - ow[k, 1]
        dz = pts[i, 2] - ow[k, 2]
        ax, ay, az = aw[k, 0], aw[k, 1], aw[k, 2]
        jac[i, 0, st] += sc * (ay * dz - az * dy)
        jac[i, 1, st] += sc * (az * dx - ax * dz)
        jac[i, 2, st] += sc * (ax * dy - ay * dx)


@numba.njit(cache=True, nogil=True)
def points_jacobian(q, tree, n_jac, pts, jac) -> None:
    """All points of state ``q`` into ``pts`` (P, 3), and the Jacobian (n_jac, 3, 29) of the first ``n_jac``."""
    s = new_scratch(tree.parent.shape[0])
    frames_upto(q, tree, s, tree.parent.shape[0])
    for i in range(tree.point_frame.shape[0]):
        _place_point(i, tree.point_frame, tree.point_local, s.ow, s.rw, pts)
    for i in range(n_jac):
        _point_jacobian(i, tree.point_frame, tree.ancestors, tree.state, tree.scale, s.ow, s.aw, pts, jac)


@numba.njit(cache=True, nogil=True, inline="always")
def points_jacobian_rows(q, tree, rows, n_rows, pts, jac, s) -> None:
    """Positions and Jacobians of the points ``rows[:n_rows]`` only, using scratch ``s``.

    Frames are stored parents first: only those up to the last one these points hang on are posed.
    """
    point_frame, point_local, ancestors, state, scale = (
        tree.point_frame,
        tree.point_local,
        tree.ancestors,
        tree.state,
        tree.scale,
    )
    upto = 0
    for k in range(n_rows):
        upto = max(upto, point_frame[rows[k]] + 1)
    frames_upto(q, tree, s, upto)
    ow, rw, aw = s.ow, s.rw, s.aw
    for k in range(n_rows):
        _place_point(rows[k], point_frame, point_local, ow, rw, pts)
        _point_jacobian(rows[k], point_frame, ancestors, state, scale, ow, aw, pts, jac)


@numba.njit(cache=True, nogil=True)
def jacobians_many(qs, tree, pts, jac) -> None:
    """Points of a stack of states ``qs`` (T, 29) into ``pts`` (T, P, 3), and the Jacobians (T, M, 3, 29) of the
    first M points (M = ``jac.shape[1]``)."""
    for t in range(qs.shape[0]):
        points_jacobian(qs[t], tree, jac.shape[1], pts[t], jac[t])


@numba.njit(cache=True, nogil=True)
def points_many(qs, tree, out) -> None:
    """Points of a stack of states ``qs`` (T, 29) into ``out`` (T, P, 3)."""
    jac = np.empty((0, 3, qs.shape[1]))
    for t in range(qs.shape[0]):
        points_jacobian(qs[t], tree, 0, out[t], jac)
