"""Frame-wise least-squares inverse kinematics on the hand model (Levenberg-Marquardt).

The baseline the EKF is compared against, the tracker's first-frame initialisation, and its
re-initialisation of a sub-chain after a long occlusion. Compiled with numba like the filter,
so speed comparisons are like for like.
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.model.fk import points_jacobian
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import N_STATES


@numba.njit(cache=True, nogil=True)
def lsq_frame(q0, z, valid, states, rows, lo, hi, iterations, tol, tree):
    """Minimise the squared marker residuals over ``states`` (others fixed) from ``q0``.

    Returns the solution (29,) and the RMS residual (mm) of the markers in ``rows`` that are valid.
    """
    n = states.shape[0]
    pts = np.empty((tree.point_frame.shape[0], 3))
    n_jac = 0  # Jacobian rows up to the last marker used (the markers come first among the points)
    for k in range(rows.shape[0]):
        n_jac = max(n_jac, rows[k] + 1)
    jac = np.empty((n_jac, 3, N_STATES))
    q = q0.copy()
    trial = q0.copy()
    lam = 1e-3
    cost = _cost(q, z, valid, rows, pts, jac, tree)
    for _ in range(iterations):
        # normal equations at q (pts/jac hold the linearisation at q)
        jtj = np.zeros((n, n))
        jtr = np.zeros(n)
        for k in range(rows.shape[0]):
            r = rows[k]
            if not valid[r]:
                continue
            for c in range(3):
                res = pts[r, c] - z[r, c]
                for i in range(n):
                    ji = jac[r, c, states[i]]
                    jtr[i] += ji * res
                    for j in range(i, n):
                        jtj[i, j] += ji * jac[r, c, states[j]]
        for i in range(n):
            for j in range(i):
                jtj[i, j] = jtj[j, i]
        accepted = False
        while lam < 1e7:
            damped = jtj.copy()
            for i in range(n):
                damped[i, i] += lam * (jtj[i, i] + 1e-9)
            step = np.linalg.solve(damped, -jtr)
            for i in range(n):
                s = states[i]
                trial[s] = min(max(q[s] + step[i], lo[s]), hi[s])
            c_new = _cost(trial, z, valid, rows, pts, jac, tree)
            if c_new < cost:
                q[:] = trial
                cost = c_new
                lam = max(lam / 3.0, 1e-7)
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        if np.abs(step).max() < tol:
            break
    # leave pts/jac at the solution and report its RMS
    cost = _cost(q, z, valid, rows, pts, jac, tree)
    nv = 0
    for k in range(rows.shape[0]):
        if valid[rows[k]]:
            nv += 1
    return q, np.sqrt(cost / max(nv, 1))


@numba.njit(cache=True, nogil=True)
def _cost(q, z, valid, rows, pts, jac, tree):
    points_jacobian(q, tree, jac.shape[0], pts, jac)
    c = 0.0
    for k in range(rows.shape[0]):
        r = rows[k]
        if valid[r]:
            for i in range(3):
                d = pts[r, i] - z[r, i]
                c += d * d
    return c


class FramewiseSolver:
    """Frame-wise least squares over all the model's states, warm-started from the previous frame."""

    def __init__(
        self, kin: HandKinematics, lo: np.ndarray, hi: np.ndarray, iterations: int = 20, tol: float = 1e-6
    ) -> None:
        self.kin = kin
        self.lo, self.hi = lo, hi
        self.iterations, self.tol = iterations, tol
        self.all_states = kin.active_states  # the arch's state only where the model has it
        self.all_rows = np.arange(kin.n_markers, dtype=np.int64)

    def solve_trial(self, points: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """(T, N_STATES): each frame of ``points`` (T, M, 3; NaN = missing) solved alone, warm-started from the
        previous frame's solution (the first from ``q0``)."""
        valid = np.isfinite(points).all(axis=2)
        z = np.where(valid[..., None], points, 0.0)
        q, out = np.asarray(q0, dtype=np.float64).copy(), np.empty((len(points), len(q0)))
        for t in range(len(points)):
            q, _ = self.solve(q, z[t], valid[t])
            out[t] = q
        return out

    def solve(
        self,
        q0: np.ndarray,
        z: np.ndarray,
        valid: np.ndarray,
        states: np.ndarray | None = None,
        rows: np.ndarray | None = None,
        iterations: int | None = None,
    ) -> tuple[np.ndarray, float]:
        return lsq_frame(
            np.ascontiguousarray(q0, dtype=np.float64),
            z,
            valid,
            self.all_states if states is None else states,
            self.all_rows if rows is None else rows,
            self.lo,
            self.hi,
            self.iterations if iterations is None else iterations,
            self.tol,
            self.kin.arrays,
        )
