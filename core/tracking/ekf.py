"""Compiled EKF building blocks (numba): one filter's prediction and measurement update.

A filter owns a subset ``idx`` of the 29 model states. Its own state vector is
``[x[idx]]`` (random walk) or ``[x[idx], v[idx]]`` (constant velocity), with covariance ``P``
(the top-left ``m x m`` block of the array passed in).

The measurement update works on lab-frame marker residuals with the upstream states held at
their current estimates. With isotropic marker noise this equals the paper's formulation on
markers transformed into the root or palm frame (a rotation leaves the weighted least squares
unchanged), without transforming covariances. The markers are taken one after another, each a
3-row Kalman update ``K = P H^T S^-1``, ``P -= K H P`` with ``S = H P H^T + R`` inverted in closed form
(3 x 3). Every loop over the covariance runs along its rows, over contiguous memory (``P H^T`` is kept
transposed); ``P`` is symmetrised once the filter's markers are done. Each marker's innovation is gated
first: a sample whose Mahalanobis distance ``nu^T S^-1 nu`` exceeds ``gate`` is rejected (mislabelled or ghost
marker).
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def predict(p: np.ndarray, n: int, cv: bool, dt: float, q_diag: np.ndarray) -> None:
    """Covariance prediction in place. ``q_diag`` (n,): random walk: velocity SD^2 * dt^2 per state;
    constant velocity: acceleration spectral density per state (white-noise acceleration model)."""
    if not cv:
        for i in range(n):
            p[i, i] += q_diag[i]
        return
    # P <- F P F^T with F = [[I, dt I], [0, I]]
    m = 2 * n
    for i in range(n):  # rows: P[x] += dt * P[v]
        for j in range(m):
            p[i, j] += dt * p[n + i, j]
    for j in range(n):  # columns
        for i in range(m):
            p[i, j] += dt * p[i, n + j]
    for i in range(n):
        q = q_diag[i]
        p[i, i] += q * dt**3 / 3.0
        p[i, n + i] += q * dt**2 / 2.0
        p[n + i, i] += q * dt**2 / 2.0
        p[n + i, n + i] += q * dt


@numba.njit(cache=True, nogil=True, inline="always")
def _inv3(a: np.ndarray, out: np.ndarray) -> None:
    """Inverse of a symmetric positive definite 3x3 matrix (adjugate / determinant)."""
    c00 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]
    c01 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
    c02 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
    det = a[0, 0] * c00 + a[0, 1] * c01 + a[0, 2] * c02
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[1, 0] = c01 * inv
    out[2, 0] = c02 * inv
    out[0, 1] = (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2]) * inv
    out[1, 1] = (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0]) * inv
    out[2, 1] = (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1]) * inv
    out[0, 2] = (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1]) * inv
    out[1, 2] = (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2]) * inv
    out[2, 2] = (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]) * inv


@numba.njit(cache=True, nogil=True, inline="always")
def _innovation(r, idx, z, pts, jac, dx, h, nu, nz) -> int:
    """Marker ``r``'s Jacobian block ``h`` (3, n) and innovation ``nu``, corrected linearly for the
    state change ``dx`` of the markers before it this frame. ``nz`` gets the columns of ``h`` that are
    not zero (the states the marker hangs on); returns how many."""
    n_nz = 0
    for j in range(idx.shape[0]):
        c = idx[j]
        h[0, j], h[1, j], h[2, j] = jac[r, 0, c], jac[r, 1, c], jac[r, 2, c]
        if h[0, j] != 0.0 or h[1, j] != 0.0 or h[2, j] != 0.0:
            nz[n_nz] = j
            n_nz += 1
    for i in range(3):
        acc = z[r, i] - pts[r, i]
        for q in range(n_nz):
            acc -= h[i, nz[q]] * dx[nz[q]]
        nu[i] = acc
    return n_nz


@numba.njit(cache=True, nogil=True, inline="always")
def _innovation_cov(p, m, h, nz, n_nz, r_var, slide, tan, pht, s) -> None:
    """``pht = (P H^T)^T`` (3, m) and ``S = H P H^T + r I + slide t t^T`` (3, 3), over the non-zero columns.
    ``P`` is symmetric, so its column ``j`` is read as its row: every inner loop runs along a row."""
    for c in range(3):
        for i in range(m):
            pht[c, i] = 0.0
    for q in range(n_nz):
        j = nz[q]
        h0, h1, h2 = h[0, j], h[1, j], h[2, j]
        row = p[j]
        for i in range(m):
            pji = row[i]
            pht[0, i] += pji * h0
            pht[1, i] += pji * h1
            pht[2, i] += pji * h2
    for c1 in range(3):
        for c2 in range(3):
            acc = 0.0
            for q in range(n_nz):
                acc += h[c1, nz[q]] * pht[c2, nz[q]]
            s[c1, c2] = acc + (r_var if c1 == c2 else 0.0) + slide * tan[c1] * tan[c2]


@numba.njit(cache=True, nogil=True, inline="always")
def _correct(p, m, pht, sinv, nu, k, dx) -> None:
    """``K^T = S^-1 (P H^T)^T`` (3, m, into ``k``); ``dx += K nu``; ``P -= K (P H^T)^T``, row by row over the whole
    square (:func:`symmetrise` evens out the rounding once the filter's markers are done)."""
    for i in range(m):
        a0, a1, a2 = pht[0, i], pht[1, i], pht[2, i]
        for c in range(3):
            k[c, i] = a0 * sinv[0, c] + a1 * sinv[1, c] + a2 * sinv[2, c]
    for i in range(m):
        dx[i] += k[0, i] * nu[0] + k[1, i] * nu[1] + k[2, i] * nu[2]
    for i in range(m):
        k0, k1, k2 = k[0, i], k[1, i], k[2, i]
        row = p[i]
        for j in range(m):
            row[j] -= k0 * pht[0, j] + k1 * pht[1, j] + k2 * pht[2, j]


@numba.njit(cache=True, nogil=True, inline="always")
def symmetrise(p, m) -> None:
    """``P = (P + P^T) / 2`` over its first ``m`` rows and columns."""
    for i in range(m):
        for j in range(i + 1, m):
            val = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = val
            p[j, i] = val


@numba.njit(cache=True, nogil=True, inline="always")
def _slide_tangent(r, jac, slide_state, slide_var, tan) -> float:
    """A skin-stretch joint marker is less certain along its arc (alpha = theta / 2 is only an
    approximation of skin stretch): the arc's unit tangent into ``tan``, and the extra variance."""
    ss = slide_state[r]
    if ss < 0 or slide_var[r] <= 0.0:
        return 0.0
    norm = np.sqrt(jac[r, 0, ss] ** 2 + jac[r, 1, ss] ** 2 + jac[r, 2, ss] ** 2)
    if norm <= 1e-9:
        return 0.0
    for i in range(3):
        tan[i] = jac[r, i, ss] / norm
    return slide_var[r]


@numba.njit(cache=True, nogil=True, inline="always")
def _residual_after(sinv, nu, r_var, slide, tan) -> float:
    """Squared distance of a marker from the model after its own update: the posterior residual of a
    Kalman update is ``R S^-1 nu`` (``R = r I + slide t t^T``), no further model evaluation needed."""
    w0 = sinv[0, 0] * nu[0] + sinv[0, 1] * nu[1] + sinv[0, 2] * nu[2]
    w1 = sinv[1, 0] * nu[0] + sinv[1, 1] * nu[1] + sinv[1, 2] * nu[2]
    w2 = sinv[2, 0] * nu[0] + sinv[2, 1] * nu[1] + sinv[2, 2] * nu[2]
    tw = slide * (tan[0] * w0 + tan[1] * w1 + tan[2] * w2)
    e0, e1, e2 = r_var * w0 + tw * tan[0], r_var * w1 + tw * tan[1], r_var * w2 + tw * tan[2]
    return e0 * e0 + e1 * e1 + e2 * e2


@numba.njit(cache=True, nogil=True, inline="always")
def _clear_spare(p, m) -> None:
    """Drop the state in the covariance's spare row and column ``m`` (marginalise it)."""
    for i in range(m + 1):
        p[m, i] = 0.0
        p[i, m] = 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _shift_axis(pts, a, b, axis) -> bool:
    """The unit vector from model point ``a`` to ``b`` into ``axis`` (a finger's knuckle to PIP marker: along its
    proximal phalanx); False if they coincide."""
    norm = 0.0
    for i in range(3):
        axis[i] = pts[b, i] - pts[a, i]
        norm += axis[i] ** 2
    if norm <= 1e-12:
        return False
    norm = np.sqrt(norm)
    for i in range(3):
        axis[i] /= norm
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def update(x, v, p, idx, rows, book, bank, gate, cv, residuals) -> int:
    """One EKF measurement update of the filter owning ``idx`` (states) and ``rows`` (markers).

    ``x``/``v`` are the 29-vectors of positions/velocities (updated in place at ``idx``); the model's
    marker positions and Jacobian at the current state are ``book.pts``/``book.jac``; ``book.zc`` and
    ``book.valid`` hold the frame; ``book.accepted`` is set per marker. Returns how many samples
    were gated out. With ``residuals``, each present marker's squared distance from the model after its own
    update (the innovation itself if it was gated out) goes to ``book.resid2`` (the misfit check).

    The markers are taken in ``rows`` order (proximal to distal within a digit), each gated against
    the covariance already conditioned on the markers before it: a fingertip's uncertainty then no
    longer carries the whole finger's prediction error, so a ghost or mislabelled tip sample is told
    from a fast movement. With nothing gated out this equals the batch update.
    """
    zc, valid, accepted, pts, jac = book.zc, book.valid, book.accepted, book.pts, book.jac
    r_var, slide_state, slide_var = bank.r_var, bank.slide_state, bank.slide_var
    n = idx.shape[0]
    m = 2 * n if cv else n
    # a finger's common shift (``TrackerOptions.finger_shift_sd_mm``): an extra state while its shifting markers are
    # updated, white, zero mean, along its proximal phalanx, in the covariance's spare row and column (index m); once
    # its markers are done it is dropped (marginalised: no other marker carries it; a digit's rows are consecutive).
    # Only for a finger whose shifting markers are all present: with one hidden, the rest no longer tell the shift
    # from the flexion (a hidden DIP marker: PIP and DIP would share the bend as the shift pleases)
    eligible = np.ones(bank.shift_var.shape[0], dtype=np.bool_)
    for q in range(rows.shape[0]):
        d = bank.shift_digit[rows[q]]
        if d >= 0 and (not valid[rows[q]] or bank.shift_var[d] <= 0.0):
            eligible[d] = False
    dx = np.zeros(m + 1)
    h = np.zeros((3, m + 1))
    pht = np.empty((3, m + 1))
    s = np.empty((3, 3))
    sinv = np.empty((3, 3))
    k = np.empty((3, m + 1))
    nu = np.empty(3)
    tan = np.zeros(3)
    axis = np.zeros(3)
    nz = np.empty(n + 1, dtype=np.int64)
    rejected = 0
    holder = -1  # the finger whose shift is in the spare row
    for q in range(rows.shape[0]):
        r = rows[q]
        d = bank.shift_digit[r]
        if d >= 0 and not eligible[d]:
            d = -1
        if d != holder:
            if holder >= 0:
                _clear_spare(p, m)
            if d >= 0 and not _shift_axis(pts, bank.shift_axis[d, 0], bank.shift_axis[d, 1], axis):
                d = -1
            if d >= 0:
                p[m, m] = bank.shift_var[d]
                dx[m] = 0.0
            holder = d
        ma = m + 1 if holder >= 0 else m
        accepted[r] = False
        if not valid[r]:
            continue
        n_nz = _innovation(r, idx, zc, pts, jac, dx, h, nu, nz)
        if holder >= 0:
            for i in range(3):
                h[i, m] = axis[i]
                nu[i] -= axis[i] * dx[m]
            nz[n_nz] = m
            n_nz += 1
        slide = _slide_tangent(r, jac, slide_state, slide_var, tan)
        _innovation_cov(p, ma, h, nz, n_nz, r_var[r], slide, tan, pht, s)
        _inv3(s, sinv)
        if gate > 0.0:
            d2 = 0.0
            for c1 in range(3):
                for c2 in range(3):
                    d2 += nu[c1] * sinv[c1, c2] * nu[c2]
            if d2 > gate:
                rejected += 1
                if residuals:  # not used: its distance from the model is the innovation itself
                    book.resid2[r] = nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2]
                continue
        accepted[r] = True
        if gate > 0.0:
            book.nis[r] = d2
        if residuals:
            book.resid2[r] = _residual_after(sinv, nu, r_var[r], slide, tan)
        _correct(p, ma, pht, sinv, nu, k, dx)
    if holder >= 0:
        _clear_spare(p, m)
    symmetrise(p, m)
    for i in range(n):
        x[idx[i]] += dx[i]
        if cv:
            v[idx[i]] += dx[n + i]
    return rejected
