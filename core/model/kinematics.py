"""Forward kinematics and Jacobians of the hand model (29 DoF, 30 with the palm arch), for one :class:`HandModel`.

The hand is a tree of frames (:mod:`core.model.tree`); the compiled kernels that pose it live in
:mod:`core.model.fk`. :class:`HandKinematics` is the Python face: points and Jacobians of a state,
or of a stack of states.
"""

from __future__ import annotations

import numpy as np

from handtrack.model.fk import jacobians_many, points_jacobian, points_many
from handtrack.model.layout import FINGERS, MARKER_LABELS, N_MARKERS, N_STATES, POSITION_POINTS
from handtrack.model.params import HandModel
from handtrack.model.tree import MIRROR, KinematicTree, TreeArrays, build_tree, rotvec_matrix

N_POINTS = N_MARKERS + len(POSITION_POINTS)  # markers first, then the positions-CSV points


class HandKinematics:
    """Forward kinematics and Jacobians of one :class:`HandModel`.

    Points are indexed as :attr:`point_names`: the model's markers (:attr:`marker_labels`: the
    24 of the protocol by default), then the 21 points of the positions CSV (wrist, joint
    centres, fingertip centres); ``points(q)[kin.n_markers:]`` are the latter. :attr:`arrays`
    is the tree as compiled code takes it (``core.model.fk``).
    """

    def __init__(self, model: HandModel) -> None:
        self.model = model
        self.tree = build_tree(model)
        self.arrays: TreeArrays = self.tree.arrays
        self.point_names = self.tree.point_names
        self.marker_set = model.marker_set
        self.marker_labels = self.marker_set.labels
        self.n_markers = len(self.marker_labels)
        self.has_arch = model.arch is not None
        # the states that move anything: the paper's 29, and the arch's where the model has it
        self.active_states = np.array([0, 1, 2] + sorted({int(k) for k in self.arrays.state if k >= 0}), dtype=np.int64)
        self._pts = np.empty((len(self.point_names), 3))
        self._jac = np.empty((self.n_markers, 3, N_STATES))

    def points(self, q: np.ndarray) -> np.ndarray:
        """All points for one state ``q`` (29,: mm, rad), returned as a new (P, 3) array in mm."""
        out = np.empty((len(self.point_names), 3))
        points_jacobian(np.ascontiguousarray(q, dtype=np.float64), self.arrays, 0, out, self._jac)
        return out

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The markers' Jacobian (M, 3, 29) at ``q``, as a new array (mm per mm or per rad)."""
        return self.markers_and_jacobian(q)[1].copy()

    def markers_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Marker positions (M, 3) and their Jacobian (M, 3, 29) for one state (M = n_markers).

        The returned arrays are views of internal buffers, overwritten by the next call;
        copy them to keep them.
        """
        q = np.ascontiguousarray(q, dtype=np.float64)
        points_jacobian(q, self.arrays, self.n_markers, self._pts, self._jac)
        return self._pts[: self.n_markers], self._jac

    def markers_and_jacobians_many(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Marker positions (T, M, 3) and their Jacobians (T, M, 3, 29) for a stack of states (T, 29), as new arrays:
        :meth:`markers_and_jacobian` per state, in one compiled loop."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        pts = np.empty((qs.shape[0], len(self.point_names), 3))
        jac = np.empty((qs.shape[0], self.n_markers, 3, N_STATES))
        jacobians_many(qs, self.arrays, pts, jac)
        return pts[:, : self.n_markers], jac

    def points_many(self, qs: np.ndarray) -> np.ndarray:
        """Points for a stack of states (T, 29) -> (T, P, 3)."""
        qs = np.ascontiguousarray(qs, dtype=np.float64)
        out = np.empty((qs.shape[0], len(self.point_names), 3))
        points_many(qs, self.arrays, out)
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
__all__ = [
    "HandKinematics",
    "KinematicTree",
    "TreeArrays",
    "build_tree",
    "rotvec_matrix",
    "MIRROR",
    "POINT_NAMES",
    "N_POINTS",
    "FINGERS",
]
