"""The one compiled frame step of the tracker, and the loop that runs it over a stretch of frames.

Per frame (:func:`frame_step`): read the frame; unless the caller has planned it, give every
filter the plan ``AUTO`` (or ``HOLD`` where the caller holds all its states) and return -1 when
the frame needs Python's decision — a chain or digit back after a long occlusion (re-solved by
frame-wise least squares) or the paper's extrapolation of a partly missing chain. Then the
bookkeeping (missing runs, coasting, gates), the prediction, the updates filter by filter (the
filters of one stage share one evaluation of the model at the markers they observe), the
interphalangeal coupling, the lost- and misfit-digit checks, and each finger's pace (the adaptive process noise
of the next prediction). :func:`run` loops over frames, writes the
:class:`~core.tracking.bundles.FrameLog`, and returns at the first frame that needs a plan.
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.model.fk import points_jacobian_rows
from handtrack.tracking.bundles import AUTO, HOLD, RESET
from handtrack.tracking.coupling import coupling_step
from handtrack.tracking.ekf import predict, update
from handtrack.tracking.uncertainty import sd_from_covariance

# adaptive process noise (``TrackerOptions.adaptive_noise``, the fingers): a finger's innovations, over what its
# covariance expects, as a short running mean against its usual level; over PACE_OVER times that level its process
# variance grows with the ratio, up to PACE_MAX times (4x the speed), unless its markers sit beyond its misfit
# distance. The random walk trails a 500 deg/s flexion far enough for the gate to reject the markers that show it
# (README, *A simulated trial as fast as the real flexions*).
PACE_SHORT_S = 0.04  # s: about 5 frames at 120 Hz, so it acts within a movement of 0.2-0.5 s
PACE_LONG_S = 4.0  # s: the digit's usual level (its own misfit, the markers' noise against the modelled one)
PACE_OVER = 2.0
PACE_MAX = 16.0
PACE_LEAST = 0.05  # the least usual level, of the modelled one (noise-free markers would make it 0)


@numba.njit(cache=True, nogil=True, inline="always")
def read_frame(z, book) -> None:
    """Validity and zero-filled copy of the frame ``z`` (M, 3; NaN = missing); every sample accepted."""
    valid, accepted, zc, resid2 = book.valid, book.accepted, book.zc, book.resid2
    book.nis[:] = np.nan
    for r in range(z.shape[0]):
        ok = np.isfinite(z[r, 0]) and np.isfinite(z[r, 1]) and np.isfinite(z[r, 2])
        valid[r] = ok
        accepted[r] = True  # the updates clear it for every row they process
        resid2[r] = np.nan
        for i in range(3):
            zc[r, i] = z[r, i] if ok else 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _present(rows_flat, rows_off, valid, f) -> int:
    n = 0
    for k in range(rows_off[f], rows_off[f + 1]):
        if valid[rows_flat[k]]:
            n += 1
    return n


@numba.njit(cache=True, nogil=True, inline="always")
def _digit_seen(digit_rows, valid, d) -> bool:
    for k in range(digit_rows.shape[1]):
        r = digit_rows[d, k]
        if r >= 0 and valid[r]:
            return True
    return False


@numba.njit(cache=True, nogil=True, inline="always")
def default_plan(held, bank, book, cfg) -> bool:
    """Plan ``AUTO`` for every filter (``HOLD`` where ``held`` (29,; NaN = free) holds all its states);
    clear the targets. Returns True when the frame needs Python's plan instead."""
    book.target[:] = np.nan
    needs = False
    for f in range(bank.sizes.shape[0]):
        book.mode[f] = AUTO
        if held.shape[0] > 0:
            all_held = True
            for k in range(bank.idx_off[f], bank.idx_off[f + 1]):
                if not np.isfinite(held[bank.idx_flat[k]]):
                    all_held = False
            if all_held:
                book.mode[f] = HOLD
                continue
        present = _present(bank.rows_flat, bank.rows_off, book.valid, f)
        n_rows = bank.rows_off[f + 1] - bank.rows_off[f]
        if present > 0 and book.missing_run[f] >= cfg.reinit_frames:
            needs = True
        if cfg.extrapolate and 0 < present < n_rows:
            needs = True
    for d in range(book.digit_rows.shape[0]):
        if _digit_seen(book.digit_rows, book.valid, d) and book.digit_missing[d] >= cfg.reinit_frames:
            needs = True
    return needs


@numba.njit(cache=True, nogil=True, inline="always")
def _bookkeeping(bank, book, cfg, active) -> None:
    """Gates (off for the first update after coasting), missing runs and coasting per the plan."""
    for d in range(book.digit_rows.shape[0]):
        book.digit_missing[d] = 0 if _digit_seen(book.digit_rows, book.valid, d) else book.digit_missing[d] + 1
    for f in range(bank.sizes.shape[0]):
        mode = book.mode[f]
        book.gates[f] = 0.0 if book.coasting[f] else cfg.gate
        active[f] = mode == AUTO and _present(bank.rows_flat, bank.rows_off, book.valid, f) > 0
        if mode == HOLD:
            continue
        if active[f] or mode == RESET:
            book.missing_run[f] = 0
            book.coasting[f] = False
        else:  # AUTO without markers, or COAST
            book.missing_run[f] += 1
            book.coasting[f] = True


@numba.njit(cache=True, nogil=True, inline="always")
def _predict(x, v, held, bank, book, cfg) -> None:
    """States forward by the process model, then the plan's targets and the held states; covariances."""
    if cfg.cv:
        for i in range(x.shape[0]):
            x[i] += v[i] * cfg.dt
    for i in range(x.shape[0]):
        if held.shape[0] > 0 and np.isfinite(held[i]):
            x[i] = held[i]
        elif np.isfinite(book.target[i]):
            x[i] = book.target[i]
    for f in range(bank.sizes.shape[0]):
        n = bank.idx_off[f + 1] - bank.idx_off[f]
        q = bank.qd[f]
        if cfg.pace_keep > 0.0:  # a digit moving faster than the model expects: its own process noise grows
            q = book.q_scratch
            for k in range(n):
                d = bank.sd_digit[bank.idx_flat[bank.idx_off[f] + k]]
                q[k] = bank.qd[f, k] * (book.digit_qf[d] if d >= 0 else 1.0)
        predict(bank.p3[f], n, cfg.cv, cfg.dt, q)
    if cfg.history:
        book.prior_x[:] = x
        book.prior_v[:] = v
        book.prior_p[:] = bank.p3


@numba.njit(cache=True, nogil=True, inline="always")
def _evaluate(x, tree, bank, book, active, f) -> None:
    """The model at ``x`` for the markers of the active filters of ``f``'s stage."""
    n_eval = 0
    for g in range(f, bank.sizes.shape[0]):
        if active[g] and bank.stage[g] == bank.stage[f]:
            for k in range(bank.rows_off[g], bank.rows_off[g + 1]):
                book.eval_rows[n_eval] = bank.rows_flat[k]
                n_eval += 1
    points_jacobian_rows(x, tree, book.eval_rows, n_eval, book.pts, book.jac, book.fk)


@numba.njit(cache=True, nogil=True, inline="always")
def _update_all(x, v, tree, bank, book, cfg, active) -> int:
    """Update the active filters in order, clipping to the joint limits; returns the gated-out count."""
    rejected = 0
    evaluated = -1
    dirty = True
    for f in range(bank.sizes.shape[0]):
        if not active[f]:
            continue
        if dirty and bank.stage[f] != evaluated:
            _evaluate(x, tree, bank, book, active, f)
            evaluated = bank.stage[f]
            dirty = False
        idx = bank.idx_flat[bank.idx_off[f] : bank.idx_off[f + 1]]
        rows = bank.rows_flat[bank.rows_off[f] : bank.rows_off[f + 1]]
        rejected += update(x, v, bank.p3[f], idx, rows, book, bank, book.gates[f], cfg.cv, cfg.misfit_frames > 0)
        dirty = True
        if cfg.clip:
            for j in range(idx.shape[0]):
                s = idx[j]
                if x[s] < bank.lo[s]:
                    x[s] = bank.lo[s]
                    v[s] = 0.0
                elif x[s] > bank.hi[s]:
                    x[s] = bank.hi[s]
                    v[s] = 0.0
    return rejected


@numba.njit(cache=True, nogil=True, inline="always")
def _count_run(runs, d, bad, frames, missing, reinit_frames) -> None:
    """Digit ``d``'s run of ``bad`` frames; after ``frames`` of them (0: never) it is re-solved on its next
    frame (marked as back from a long occlusion) and the run starts again."""
    runs[d] = runs[d] + 1 if bad else 0
    if frames > 0 and runs[d] >= frames:
        missing[d] = reinit_frames
        runs[d] = 0


@numba.njit(cache=True, nogil=True, inline="always")
def mark_lost_digits(book, cfg) -> None:
    """A digit with half or more of its present markers (at least 2) gated out ``lost_frames`` frames
    in a row is lost.

    One ghost or mislabelled sample fails the gate alone; several of a digit's markers failing
    together means the filter's prediction is wrong (a movement faster than the process model expects).
    Such a digit is marked for re-initialisation by frame-wise least squares on its next frame,
    the same path as a digit back from a long occlusion.
    """
    rows, valid, accepted = book.digit_rows, book.valid, book.accepted
    lost, missing = book.digit_lost, book.digit_missing
    for d in range(rows.shape[0]):
        present = 0
        gated = 0
        for k in range(rows.shape[1]):
            r = rows[d, k]
            if r >= 0 and valid[r]:
                present += 1
                if not accepted[r]:
                    gated += 1
        _count_run(lost, d, gated >= 2 and 2 * gated >= present, cfg.lost_frames, missing, cfg.reinit_frames)


@numba.njit(cache=True, nogil=True, inline="always")
def _digit_total(rows, values, d):
    """Sum and count of ``values`` (M,; NaN: none) over digit ``d``'s markers ``rows[d]`` (-1 padded)."""
    total, n = 0.0, 0
    for k in range(rows.shape[1]):
        r = rows[d, k]
        if r >= 0 and values[r] == values[r]:
            total += values[r]
            n += 1
    return total, n


@numba.njit(cache=True, nogil=True, inline="always")
def mark_misfit_digits(book, cfg) -> None:
    """A digit whose updated markers (2 or more) sit, RMS, farther from the model than its misfit distance
    ``misfit_frames`` frames in a row is re-solved on its next frame, as a lost digit is. Gated markers
    count: a digit stuck off its markers may fail the gate, or (wide calibrated noise) pass it."""
    rows, resid2, limit = book.digit_rows, book.resid2, book.digit_misfit_mm
    over, missing = book.digit_over, book.digit_missing
    for d in range(rows.shape[0]):
        total, n = _digit_total(rows, resid2, d)
        _count_run(over, d, n >= 2 and np.sqrt(total / n) > limit[d], cfg.misfit_frames, missing, cfg.reinit_frames)


@numba.njit(cache=True, nogil=True, inline="always")
def track_pace(book, cfg) -> None:
    """Each digit's innovations against what its covariance expects, as two running means (``book.digit_pace``):
    short (``PACE_SHORT_S``) and the digit's usual level (``PACE_LONG_S``, fed at most ``pace_over`` times itself, so
    the fast movements it is there to tell apart do not become usual). Read from the markers the gate accepted (2 or
    more of the digit's; its squared Mahalanobis distances over their expectation, 3 each); a frame with fewer
    leaves both as they were. Then each digit's factor for the next prediction (``book.digit_qf``)."""
    if cfg.pace_keep <= 0.0:
        return
    rows, nis = book.digit_rows, book.nis
    for d in range(rows.shape[0]):
        total, n = _digit_total(rows, nis, d)
        if n < 2:
            continue
        ratio = total / (3.0 * n)
        pace = book.digit_pace[d]
        if not pace[1] == pace[1]:  # the digit's first frame
            pace[0] = ratio
            pace[1] = ratio
        pace[0] = cfg.pace_keep * pace[0] + (1.0 - cfg.pace_keep) * ratio
        pace[1] = cfg.pace_keep_long * pace[1] + (1.0 - cfg.pace_keep_long) * min(ratio, cfg.pace_over * pace[1])
    for d in range(rows.shape[0]):
        book.digit_qf[d] = pace_factor(book, cfg, d)


@numba.njit(cache=True, nogil=True, inline="always")
def pace_factor(book, cfg, d) -> float:
    """The factor on digit ``d``'s process variance for the next prediction: 1 while its short running mean of
    innovations stays within ``pace_over`` times its usual level, growing with it beyond, to ``pace_max``; 1 for a
    digit that does not adapt (``book.digit_adapts``), for the root and wrist (``d`` -1), and for a digit whose
    markers sit beyond its misfit distance (``book.digit_over``). Called by :func:`track_pace` only, with the
    adaptive noise on."""
    if d < 0 or not book.digit_adapts[d]:
        return 1.0
    pace = book.digit_pace[d]
    if not pace[1] == pace[1] or book.digit_over[d] > 0:  # not seen yet; or what runs large is the misfit, not the pace
        return 1.0
    usual = max(pace[1], PACE_LEAST)
    return min(max(pace[0] / (cfg.pace_over * usual), 1.0), cfg.pace_max)


@numba.njit(cache=True, nogil=True)
def frame_step(z, held, planned, tree, bank, book, cp, cfg, t) -> int:
    """One frame (see the module docstring): the number of gated-out samples, or -1 (nothing changed)
    when the frame needs a plan. ``held`` (29,; NaN = free, or empty): states the caller holds;
    ``planned``: ``book.mode``/``book.target`` are set for this frame (after a -1); ``t``: its index (the
    coupling's bridge row)."""
    if not planned:
        read_frame(z, book)
        if default_plan(held, bank, book, cfg):
            return -1
    x, v = book.x, book.v
    active = np.empty(bank.sizes.shape[0], dtype=np.bool_)
    _bookkeeping(bank, book, cfg, active)
    _predict(x, v, held, bank, book, cfg)
    rejected = _update_all(x, v, tree, bank, book, cfg, active)
    coupling_step(x, v, bank, book, cp, cfg, t)
    mark_lost_digits(book, cfg)
    mark_misfit_digits(book, cfg)
    track_pace(book, cfg)
    return rejected


@numba.njit(cache=True, nogil=True, inline="always")
def pack_covariances(p3, sizes, out) -> None:
    """Every filter's covariance block, one after another, into the flat ``out`` (the smoother's history)."""
    o = 0
    for f in range(sizes.shape[0]):
        for i in range(sizes[f]):
            for j in range(sizes[f]):
                out[o] = p3[f, i, j]
                o += 1


@numba.njit(cache=True, nogil=True, inline="always")
def log_sd(bank, book, degrees_from, out) -> None:
    """``out`` (29,): the calibrated SD of every state after this frame (``uncertainty.sd_from_covariance``)."""
    sd_from_covariance(bank.p3, bank.sd_filter, bank.sd_row, bank.sd_k, bank.sd_c, bank.sd_kh, bank.sd_km,
                       bank.sd_digit, book.digit_rows, book.valid, degrees_from, out)  # fmt: skip


@numba.njit(cache=True, nogil=True, inline="always")
def log_frame(t, rejected, bank, book, cfg, log) -> None:
    """Row ``t`` of the log: state, SDs, gated samples; prior and posterior for the smoother."""
    x, v = book.x, book.v
    log.states[t] = x
    log.rejected[t] = rejected
    for r in range(book.valid.shape[0]):
        log.gated[t, r] = book.valid[r] and not book.accepted[r]
    log_sd(bank, book, x.shape[0], log.sd[t])
    if cfg.extrapolate:
        book.prev[1] = book.prev[0]
        book.prev[0] = x
    if log.kind.shape[0] > 0:
        log.kind[t] = 2
        log.hist_x[t, 0] = book.prior_x
        log.hist_v[t, 0] = book.prior_v
        pack_covariances(book.prior_p, bank.sizes, log.hist_p[t, 0])
        log.hist_x[t, 1] = x
        log.hist_v[t, 1] = v
        pack_covariances(bank.p3, bank.sizes, log.hist_p[t, 1])


@numba.njit(cache=True, nogil=True)
def run(points, held, start, stop, planned, tree, bank, book, cp, cfg, log) -> int:
    """Frames ``start`` to ``stop`` of ``points`` (T, M, 3), logged at their index; ``held`` (T, 29) or
    empty. Returns ``stop``, or the first frame that needs a plan (not stepped)."""
    no_hold = np.empty(0)
    for t in range(start, stop):
        h = held[t] if held.shape[0] > 0 else no_hold
        rejected = frame_step(points[t], h, planned and t == start, tree, bank, book, cp, cfg, t)
        if rejected < 0:
            return t
        log_frame(t, rejected, bank, book, cfg, log)
        if log.coupled.shape[0] > 0:
            log.coupled[t] = cp.stats[:, 8:10]
    return stop
