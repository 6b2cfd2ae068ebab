"""Compiled EKF building blocks (numba).

A filter owns a subset ``idx`` of the 29 model states. Its own state vector is
``[x[idx]]`` (random walk) or ``[x[idx], v[idx]]`` (constant velocity), with covariance ``P``.

The measurement update works on lab-frame marker residuals with the upstream states held at
their current estimates. With isotropic marker noise this equals the paper's formulation on
markers transformed into the root or palm frame (a rotation leaves the weighted least squares
unchanged), without transforming covariances. It is the Kalman update in Woodbury form:
with ``A = H^T H / r`` and ``b = H^T nu / r`` over the accepted markers,
``P+ = P - P E (I + A Pxx)^-1 A E^T P`` and ``dx = P+ E b`` (``E`` selects the position
states) — one ``n x n`` solve instead of inverting the innovation covariance.
Each marker's innovation is gated first: a sample whose Mahalanobis distance
``nu^T (H P H^T + r I)^-1 nu`` exceeds ``gate`` is rejected (mislabelled or ghost marker).
"""

from __future__ import annotations

import numba
import numpy as np

from core.model.kinematics import _fk_jac_rows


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


@numba.njit(cache=True, nogil=True)
def update(
    x: np.ndarray,
    v: np.ndarray,
    p: np.ndarray,
    idx: np.ndarray,
    cv: bool,
    rows: np.ndarray,
    pts: np.ndarray,
    jac: np.ndarray,
    z: np.ndarray,
    valid: np.ndarray,
    r_var: np.ndarray,
    gate: float,
    accepted: np.ndarray,
    slide_state: np.ndarray,
    slide_var: float,
) -> int:
    """One EKF measurement update of the filter owning ``idx``; returns how many samples were gated out.

    ``x``/``v`` are the 29-vectors of positions/velocities (updated in place at ``idx``),
    ``rows`` the marker indices observed by this filter, ``pts``/``jac`` the model's marker
    positions (M, 3) and Jacobian (M, 3, 29) at the current state, ``z`` (M, 3) observed
    markers, ``valid`` (M,) which are present. ``accepted`` (M,) is set per marker.

    Measurement noise per marker is ``r_var[r] I + slide_var t t^T``: a skin-stretch joint marker
    (``slide_state[r]`` = the joint whose half-angle turns it) is less certain along its arc,
    ``t`` being the arc's tangent (that joint's Jacobian column); alpha = theta / 2 is only an
    approximation of skin stretch.

    The markers are taken one after another in ``rows`` order (proximal to distal within a
    digit), each gated against the covariance already conditioned on the markers before it. A
    fingertip's uncertainty then no longer carries the whole finger's prediction error (its
    MCP/PIP markers of the same frame have pinned those), so a ghost or mislabelled tip sample is
    told from a fast movement. With nothing gated out this equals the batch update (same
    linearisation; innovations corrected linearly for the state change so far).
    """
    n = idx.shape[0]
    m = 2 * n if cv else n
    dx = np.zeros(m)
    h = np.empty((3, n))
    pht = np.empty((m, 3))
    s = np.empty((3, 3))
    sinv = np.empty((3, 3))
    k = np.empty((m, 3))
    nu = np.empty(3)
    tan = np.zeros(3)
    rejected = 0
    for q in range(rows.shape[0]):
        r = rows[q]
        accepted[r] = False
        if not valid[r]:
            continue
        for i in range(3):
            acc = z[r, i] - pts[r, i]
            for j in range(n):
                h[i, j] = jac[r, i, idx[j]]
                acc -= h[i, j] * dx[j]
            nu[i] = acc
        slide = 0.0
        ss = slide_state[r]
        if ss >= 0 and slide_var > 0.0:
            norm = np.sqrt(jac[r, 0, ss] ** 2 + jac[r, 1, ss] ** 2 + jac[r, 2, ss] ** 2)
            if norm > 1e-9:
                slide = slide_var
                for i in range(3):
                    tan[i] = jac[r, i, ss] / norm
        for i in range(m):  # P H^T
            for c in range(3):
                acc = 0.0
                for j in range(n):
                    acc += p[i, j] * h[c, j]
                pht[i, c] = acc
        for c1 in range(3):  # S = H P H^T + R
            for c2 in range(3):
                acc = 0.0
                for j in range(n):
                    acc += h[c1, j] * pht[j, c2]
                s[c1, c2] = acc + (r_var[r] if c1 == c2 else 0.0) + slide * tan[c1] * tan[c2]
        _inv3(s, sinv)
        if gate > 0.0:
            d2 = 0.0
            for c1 in range(3):
                for c2 in range(3):
                    d2 += nu[c1] * sinv[c1, c2] * nu[c2]
            if d2 > gate:
                rejected += 1
                continue
        accepted[r] = True
        for i in range(m):  # K = P H^T S^-1
            for c in range(3):
                k[i, c] = pht[i, 0] * sinv[0, c] + pht[i, 1] * sinv[1, c] + pht[i, 2] * sinv[2, c]
        for i in range(m):
            dx[i] += k[i, 0] * nu[0] + k[i, 1] * nu[1] + k[i, 2] * nu[2]
        for i in range(m):  # P -= K (P H^T)^T, symmetrised
            for j in range(i, m):
                d_ij = k[i, 0] * pht[j, 0] + k[i, 1] * pht[j, 1] + k[i, 2] * pht[j, 2]
                d_ji = k[j, 0] * pht[i, 0] + k[j, 1] * pht[i, 1] + k[j, 2] * pht[i, 2]
                val = 0.5 * ((p[i, j] - d_ij) + (p[j, i] - d_ji))
                p[i, j] = val
                p[j, i] = val
    for i in range(n):
        x[idx[i]] += dx[i]
        if cv:
            v[idx[i]] += dx[n + i]
    return rejected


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


@numba.njit(cache=True, nogil=True)
def step_filters(
    x,
    v,
    p3,
    sizes,
    idx_flat,
    idx_off,
    rows_flat,
    rows_off,
    stage,
    qd3,
    active,
    cv,
    dt,
    z,
    valid,
    r_var,
    gates,
    lo,
    hi,
    clip,
    pts,
    jac,
    accepted,
    slide_state,
    slide_var,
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
):
    """Predict every filter, then update the ``active`` ones in order (one compiled call per frame).

    ``p3[f, :m, :m]`` is filter f's covariance (m = sizes[f]); filters of the same ``stage`` share
    one model evaluation; ``gates[f]`` is filter f's innovation gate (0: off). Returns the number
    of gated-out samples.
    """
    nf = sizes.shape[0]
    if cv:
        for i in range(x.shape[0]):
            x[i] += v[i] * dt
    for f in range(nf):
        n = idx_off[f + 1] - idx_off[f]
        pf = np.ascontiguousarray(p3[f, : sizes[f], : sizes[f]])
        predict(pf, n, cv, dt, qd3[f, :n])
        p3[f, : sizes[f], : sizes[f]] = pf
    rejected = 0
    evaluated = -1
    dirty = True
    n_fr = parent.shape[0]
    rw = np.empty((n_fr, 3, 3))
    ow = np.empty((n_fr, 3))
    aw = np.empty((n_fr, 3))
    det = np.empty(n_fr)
    m3 = np.empty((3, 3))
    r3 = np.empty((3, 3))
    eval_rows = np.empty(rows_flat.shape[0], dtype=np.int64)
    for f in range(nf):
        if not active[f]:
            continue
        if dirty and stage[f] != evaluated:
            # evaluate the model once for this stage, at the markers of its active filters only
            n_eval = 0
            for g in range(f, nf):
                if active[g] and stage[g] == stage[f]:
                    for k in range(rows_off[g], rows_off[g + 1]):
                        eval_rows[n_eval] = rows_flat[k]
                        n_eval += 1
            _fk_jac_rows(
                x,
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
                eval_rows,
                n_eval,
                pts,
                jac,
                rw,
                ow,
                aw,
                det,
                m3,
                r3,
            )
            evaluated = stage[f]
            dirty = False
        idx = idx_flat[idx_off[f] : idx_off[f + 1]]
        rows = rows_flat[rows_off[f] : rows_off[f + 1]]
        pf = np.ascontiguousarray(p3[f, : sizes[f], : sizes[f]])
        rejected += update(
            x, v, pf, idx, cv, rows, pts, jac, z, valid, r_var, gates[f], accepted, slide_state, slide_var
        )
        p3[f, : sizes[f], : sizes[f]] = pf
        dirty = True
        if clip:
            for j in range(idx.shape[0]):
                s = idx[j]
                if x[s] < lo[s]:
                    x[s] = lo[s]
                    v[s] = 0.0
                elif x[s] > hi[s]:
                    x[s] = hi[s]
                    v[s] = 0.0
    return rejected


@numba.njit(cache=True, nogil=True)
def frame_step(
    z,
    zc,
    valid,
    missing_run,
    coasting,
    digit_rows,
    digit_missing,
    digit_lost,
    lost_frames,
    reinit_frames,
    extrapolate,
    gate,
    x,
    v,
    cp_filter,
    cp_i,
    cp_j,
    cp_tip,
    cp_rows,
    cp_stats,
    cp_forget,
    cp_min_n,
    cp_min_sd,
    p3,
    sizes,
    idx_flat,
    idx_off,
    rows_flat,
    rows_off,
    stage,
    qd3,
    active,
    gates,
    cv,
    dt,
    r_var,
    lo,
    hi,
    clip,
    pts,
    jac,
    accepted,
    slide_state,
    slide_var,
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
):
    """One ordinary frame in one call: validity, planning, prediction and updates.

    Fills ``zc``/``valid`` from ``z`` (NaN = missing). Returns -1, having changed no state, when
    a filter or a digit needs the tracker's slower path this frame (re-initialisation after a
    long occlusion, or the paper's extrapolation of a partly missing chain); otherwise the
    number of gated-out samples. ``missing_run``/``coasting`` (per filter), ``digit_missing`` and
    ``digit_lost`` (per digit, rows ``digit_rows``) are bookkeeping, updated here.
    """
    for r in range(z.shape[0]):
        ok = np.isfinite(z[r, 0]) and np.isfinite(z[r, 1]) and np.isfinite(z[r, 2])
        valid[r] = ok
        for i in range(3):
            zc[r, i] = z[r, i] if ok else 0.0
    nf = sizes.shape[0]
    for f in range(nf):
        n_rows = rows_off[f + 1] - rows_off[f]
        present = 0
        for k in range(rows_off[f], rows_off[f + 1]):
            if valid[rows_flat[k]]:
                present += 1
        if present > 0 and missing_run[f] >= reinit_frames:
            return -1
        if extrapolate and 0 < present < n_rows:
            return -1
        active[f] = present > 0
    for d in range(digit_rows.shape[0]):
        seen = False
        for k in range(digit_rows.shape[1]):
            if valid[digit_rows[d, k]]:
                seen = True
        if seen and digit_missing[d] >= reinit_frames:
            return -1
    for d in range(digit_rows.shape[0]):
        seen = False
        for k in range(digit_rows.shape[1]):
            if valid[digit_rows[d, k]]:
                seen = True
        digit_missing[d] = 0 if seen else digit_missing[d] + 1
    for f in range(nf):
        gates[f] = 0.0 if coasting[f] else gate  # first update after coasting: not gated
        if active[f]:
            missing_run[f] = 0
            coasting[f] = False
        else:
            missing_run[f] += 1
            coasting[f] = True
    rejected = step_filters(
        x,
        v,
        p3,
        sizes,
        idx_flat,
        idx_off,
        rows_flat,
        rows_off,
        stage,
        qd3,
        active,
        cv,
        dt,
        zc,
        valid,
        r_var,
        gates,
        lo,
        hi,
        clip,
        pts,
        jac,
        accepted,
        slide_state,
        slide_var,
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
    )
    coupling_step(
        x,
        v,
        p3,
        sizes,
        idx_flat,
        idx_off,
        cv,
        valid,
        accepted,
        cp_filter,
        cp_i,
        cp_j,
        cp_tip,
        cp_rows,
        cp_stats,
        cp_forget,
        cp_min_n,
        cp_min_sd,
    )
    mark_lost_digits(valid, accepted, digit_rows, digit_lost, digit_missing, lost_frames, reinit_frames)
    return rejected


@numba.njit(cache=True, nogil=True)
def mark_lost_digits(valid, accepted, digit_rows, digit_lost, digit_missing, lost_frames, reinit_frames):
    """A digit with half or more of its present markers (at least 2) gated out ``lost_frames`` frames
    in a row is lost.

    One ghost or mislabelled sample fails the gate alone; several of a digit's markers failing
    together means the filter's prediction is wrong (a movement faster than the process model expects).
    Such a digit is marked for re-initialisation by frame-wise least squares on its next frame,
    the same path as a digit back from a long occlusion.
    """
    for d in range(digit_rows.shape[0]):
        present = 0
        gated = 0
        for k in range(digit_rows.shape[1]):
            r = digit_rows[d, k]
            if valid[r]:
                present += 1
                if not accepted[r]:
                    gated += 1
        if gated >= 2 and 2 * gated >= present:
            digit_lost[d] += 1
        else:
            digit_lost[d] = 0
        if lost_frames > 0 and digit_lost[d] >= lost_frames:
            digit_missing[d] = reinit_frames
            digit_lost[d] = 0


@numba.njit(cache=True, nogil=True)
def coupling_step(
    x,
    v,
    p3,
    sizes,
    idx_flat,
    idx_off,
    cv,
    valid,
    accepted,
    cp_filter,
    cp_i,
    cp_j,
    cp_tip,
    cp_rows,
    stats,
    forget,
    min_n,
    min_sd,
):
    """Interphalangeal coupling, learned online (after the filter updates of a frame).

    Coupling c ties a driven state (DIP, thumb IP; local index ``cp_j[c]`` in filter
    ``cp_filter[c]``) to its driver (PIP, thumb MCP; ``cp_i[c]``). While all the digit's markers
    ``cp_rows[c]`` are present, the posterior pair enters exponentially weighted sums
    ``stats[c]`` = (n, sx, sy, sxx, sxy, syy) (factor ``forget`` per frame). The coupling holds
    the *change* of the pair along the regression line: a digit whose DIP sat off the line (a
    firm grip, a curled tip) keeps that offset ``stats[c, 6]`` (its residual at the last fully
    visible frame) while the tip is hidden, and DIP follows PIP by the slope from there. While the
    markers ``cp_tip[c, 0]`` and ``cp_tip[c, 1]`` are missing (or gated out; the same marker
    twice for the tip alone) and ``n >= min_n``, the scalar
    pseudo-measurement ``x_j - a x_i - b - offset = 0`` is applied; its noise grows from
    ``min_sd^2`` to the regression's residual variance over ``min_n`` frames of the gap
    (``stats[c, 7]`` counts them). Returns how many were applied.
    """
    applied = 0
    for c in range(cp_filter.shape[0]):
        st = stats[c]
        f = cp_filter[c]
        off = idx_off[f]
        n_pos = idx_off[f + 1] - off
        m = sizes[f]
        i, j = cp_i[c], cp_j[c]
        gi, gj = idx_flat[off + i], idx_flat[off + j]
        n_eff = max(st[0], 1e-9)
        mx, my = st[1] / n_eff, st[2] / n_eff
        vxx = st[3] / n_eff - mx * mx
        vxy = st[4] / n_eff - mx * my
        vyy = st[5] / n_eff - my * my
        a = min(max(vxy / vxx if vxx > 1e-8 else 0.0, 0.0), 1.5)
        b = my - a * mx
        hidden = not (valid[cp_tip[c, 0]] and accepted[cp_tip[c, 0]]) and not (
            valid[cp_tip[c, 1]] and accepted[cp_tip[c, 1]]
        )
        if hidden and st[0] >= min_n:
            res_var = max(vyy - 2.0 * a * vxy + a * a * vxx, min_sd * min_sd)
            grow = min(st[7] / min_n, 1.0)
            r_var = min_sd * min_sd + grow * (res_var - min_sd * min_sd)
            st[7] += 1.0
            p = p3[f]
            s = p[j, j] - 2.0 * a * p[i, j] + a * a * p[i, i] + r_var  # h P h^T + r, h = e_j - a e_i
            innov = -(x[gj] - a * x[gi] - b - st[6])
            hp = np.empty(m)
            for col in range(m):
                hp[col] = p[j, col] - a * p[i, col]
            for r in range(m):
                k_r = hp[r] / s  # P h^T = (h P)^T by symmetry
                if r < n_pos:
                    x[idx_flat[off + r]] += k_r * innov
                elif cv:
                    v[idx_flat[off + r - n_pos]] += k_r * innov
            for r in range(m):
                for col in range(m):
                    p[r, col] -= hp[r] * hp[col] / s
            applied += 1
        all_present = True
        for k in range(cp_rows.shape[1]):
            if not (valid[cp_rows[c, k]] and accepted[cp_rows[c, k]]):
                all_present = False
        if all_present:
            xi, xj = x[gi], x[gj]
            st[6] = xj - a * xi - b  # the offset the coupling keeps if the tip goes missing next
            st[7] = 0.0
            st[0] = forget * st[0] + 1.0
            st[1] = forget * st[1] + xi
            st[2] = forget * st[2] + xj
            st[3] = forget * st[3] + xi * xi
            st[4] = forget * st[4] + xi * xj
            st[5] = forget * st[5] + xj * xj
    return applied
