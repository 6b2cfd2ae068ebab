"""Interphalangeal coupling, learned online: holds a hidden joint to its neighbour's movement.

Coupling c ties a driven state (DIP, thumb IP; row ``j`` in filter ``filt``) to its driver
(PIP, thumb MCP; row ``i``). While all the digit's markers are present, the posterior pair enters
exponentially weighted sums ``stats[c, :6]`` = (n, sx, sy, sxx, sxy, syy) (factor ``forget`` per
frame). The coupling holds the *change* of the pair along the regression line: a digit whose DIP
sat off the line (a firm grip, a curled tip) keeps that offset ``stats[c, 6]`` (its residual at the
last frame the coupling did not hold it, whatever else of the digit was hidden: a DIP whose MCP marker went
first keeps following the nail) while the tip is hidden, and DIP follows PIP by the slope from there.
While the markers ``hidden[c]`` are all missing or gated out and ``n >= min_n``, the scalar
pseudo-measurement ``x_j - a x_i - b - offset = 0`` is applied; its noise grows from ``min_sd^2``
to the regression's residual variance over ``min_n`` frames of the gap (``stats[c, 7]`` counts them).
The slope and target applied are left in ``stats[c, 8:10]`` (NaN when not applied) for the log. A
``bridge`` row for the frame (the smoother's second pass, ``core.tracking.smoother.coupling_bridge``)
replaces them with the ones the whole trial shows.
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.model.layout import DIGITS, STATE_INDEX, MarkerSet
from handtrack.tracking.bundles import Coupling


def coupling_prior(
    n0: float, slope: float = 2 / 3, mean_deg: float = 30.0, sd_deg: float = 20.0, scatter_deg: float = 8.0
) -> np.ndarray:
    """Sufficient statistics of ``n0`` pseudo-samples on the line last = ``slope`` x previous joint.

    The interphalangeal coupling of real hands (DIP flexion ~ 2/3 of PIP); the trial's own frames
    replace it as they accumulate (the sums are forgotten with a time constant).
    """
    mx, vx, res = np.radians(mean_deg), np.radians(sd_deg) ** 2, np.radians(scatter_deg) ** 2
    my = slope * mx
    return n0 * np.array([1.0, mx, my, vx + mx**2, slope * vx + mx * my, slope**2 * vx + res + my**2])


def build_coupling(marker_set: MarkerSet, filter_states: list[np.ndarray], rate_hz: float, on: bool) -> Coupling:
    """Driver/driven state pairs and their filters, applied in this order while markers are hidden:

    MCP->PIP per finger (thumb: TM->MCP) while every marker distal of the PIP is hidden (protocol:
    the DIP marker and the nail; the PIP is then seen only through its own marker's half-angle
    slide), then PIP->DIP per finger and MCP->IP for the thumb while every marker distal of the DIP
    is hidden (the nail). Priors (replaced by the trial's own
    frames as they come): PIP ~ MCP (scatter 15 deg), DIP ~ 2/3 PIP. The marker set's description of
    each digit says which markers those are.
    """
    # (driver, driven, digit, the driven joint 0-2, slope prior, scatter prior)
    pairs = [(f"{d}_MCP_flex", f"{d}_PIP_flex", d, 1, 1.0, 15.0) for d in "IMRL"]
    pairs += [("T_TM_flex", "T_MCP_flex", "T", 1, 1.0, 15.0)]
    pairs += [(f"{d}_PIP_flex", f"{d}_DIP_flex", d, 2, 2 / 3, 8.0) for d in "IMRL"]
    pairs += [("T_MCP_flex", "T_IP_flex", "T", 2, 2 / 3, 8.0)]
    if not on:
        pairs = []
    width = max((len(marker_set.digit_rows(d)) for d in DIGITS), default=0)
    index = marker_set.index
    cf, ci, cj, tip, rows, prior = [], [], [], [], [], []
    for drv, dvn, d, beyond, slope, scatter in pairs:
        si, sj = STATE_INDEX[drv], STATE_INDEX[dvn]
        k = next(k for k, idx in enumerate(filter_states) if si in idx and sj in idx)
        cf.append(k)
        ci.append(int(np.flatnonzero(filter_states[k] == si)[0]))
        cj.append(int(np.flatnonzero(filter_states[k] == sj)[0]))
        digit_rows = list(marker_set.digit_rows(d))
        markers = marker_set.digit_markers(d)
        hidden = [index[m.label] for m in markers if m.beyond(beyond)]  # distal of the driven joint
        tip.append(hidden + [-1] * (width - len(hidden)))
        rows.append(digit_rows + [-1] * (width - len(digit_rows)))
        prior.append(np.r_[coupling_prior(rate_hz * 0.5, slope=slope, scatter_deg=scatter), 0.0, 0.0, np.nan, np.nan])
    n = len(pairs)
    return Coupling(
        np.array(cf, dtype=np.int64),
        np.array(ci, dtype=np.int64),
        np.array(cj, dtype=np.int64),
        np.array(tip, dtype=np.int64).reshape(n, width),
        np.array(rows, dtype=np.int64).reshape(n, width),
        np.array(prior, dtype=np.float64).reshape(n, 10),
        np.full((0, n, 2), np.nan),
    )


@numba.njit(cache=True, nogil=True, inline="always")
def _seen(valid, accepted, r) -> bool:
    return r >= 0 and valid[r] and accepted[r]


@numba.njit(cache=True, nogil=True, inline="always")
def _all_seen(valid, accepted, rs) -> bool:
    for k in range(rs.shape[0]):
        if not (rs[k] < 0 or _seen(valid, accepted, rs[k])):
            return False
    return True


@numba.njit(cache=True, nogil=True, inline="always")
def _line(st):
    """Slope, intercept and residual variance of the regression held in ``st``."""
    n_eff = max(st[0], 1e-9)
    mx, my = st[1] / n_eff, st[2] / n_eff
    vxx = st[3] / n_eff - mx * mx
    vxy = st[4] / n_eff - mx * my
    vyy = st[5] / n_eff - my * my
    a = min(max(vxy / vxx if vxx > 1e-8 else 0.0, 0.0), 1.5)
    return a, my - a * mx, vyy - 2.0 * a * vxy + a * a * vxx


@numba.njit(cache=True, nogil=True, inline="always")
def _pseudo_update(x, v, p, idx, m, cv, i, j, a, target, r_var) -> None:
    """The scalar update ``x_j - a x_i = target`` with noise ``r_var`` on a filter owning states ``idx``
    (covariance ``p``, size ``m``)."""
    n_pos = idx.shape[0]
    gi, gj = idx[i], idx[j]
    s = p[j, j] - 2.0 * a * p[i, j] + a * a * p[i, i] + r_var  # h P h^T + r, h = e_j - a e_i
    innov = target - (x[gj] - a * x[gi])
    hp = np.empty(m)
    for col in range(m):
        hp[col] = p[j, col] - a * p[i, col]
    for r in range(m):
        k_r = hp[r] / s  # P h^T = (h P)^T by symmetry
        if r < n_pos:
            x[idx[r]] += k_r * innov
        elif cv:
            v[idx[r - n_pos]] += k_r * innov
    for r in range(m):
        for col in range(m):
            p[r, col] -= hp[r] * hp[col] / s


@numba.njit(cache=True, nogil=True, inline="always")
def coupling_step(x, v, bank, book, cp, cfg, t) -> int:
    """Apply the couplings of hidden joints and learn from fully seen digits (after the frame's
    filter updates) at frame ``t`` (the row of ``cp.bridge``, when it has one). Returns how many were applied."""
    # the bundles unpacked once: a named tuple handed to a helper is copied, references and all
    filt, ci, cj, tip, rows, stats, bridge = cp
    valid, accepted = book.valid, book.accepted
    idx_flat, idx_off, sizes, p3 = bank.idx_flat, bank.idx_off, bank.sizes, bank.p3
    min_n, floor, forget, cv = cfg.min_n, cfg.min_sd * cfg.min_sd, cfg.forget, cfg.cv
    applied = 0
    for c in range(filt.shape[0]):
        st = stats[c]
        f = filt[c]
        idx = idx_flat[idx_off[f] : idx_off[f + 1]]
        gi, gj = idx[ci[c]], idx[cj[c]]
        a, b, res_var = _line(st)
        slope, target = a, b + st[6]
        if t < bridge.shape[0] and np.isfinite(bridge[t, c, 0]):  # the smoother's bridge across this gap
            slope, target = bridge[t, c, 0], bridge[t, c, 1]
        st[8] = np.nan
        st[9] = np.nan
        hidden = True
        for k in range(tip.shape[1]):
            if _seen(valid, accepted, tip[c, k]):
                hidden = False
        if hidden and st[0] >= min_n:
            grow = min(st[7] / min_n, 1.0)
            r_var = floor + grow * (max(res_var, floor) - floor)
            st[7] += 1.0
            _pseudo_update(x, v, p3[f], idx, sizes[f], cv, ci[c], cj[c], slope, target, r_var)
            st[8] = slope
            st[9] = target
            applied += 1
        if not hidden:  # the joint is seen, not held: where it sits off the line is kept for the next gap
            st[6] = x[gj] - a * x[gi] - b
            st[7] = 0.0
        if _all_seen(valid, accepted, rows[c]):
            xi, xj = x[gi], x[gj]
            g = forget
            st[0] = g * st[0] + 1.0
            st[1] = g * st[1] + xi
            st[2] = g * st[2] + xj
            st[3] = g * st[3] + xi * xi
            st[4] = g * st[4] + xi * xj
            st[5] = g * st[5] + xj * xj
    return applied
