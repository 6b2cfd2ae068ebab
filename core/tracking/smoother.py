"""Rauch-Tung-Striebel smoothing (offline, ``--smooth``).

:func:`rts_smooth` is the backward pass over one forward run's history — the prior and posterior
mean and covariance of every frame (a :class:`~core.tracking.bundles.FrameLog` kept with history)
and the transition Jacobian of every filter, as filterpy's ``rts_smoother(Xs, Ps, Fs, Qs)`` takes
them. Random walk: ``F = I``; constant velocity: ``F = [[I, dt I], [0, I]]``. Frames before
initialisation stay as they are. A filter re-initialised at a frame (a digit back after a long gap, or one its
markers stopped fitting) is smoothed across the restart: the frames before it are pulled toward the re-solved
estimate through the prediction the filter would have made without the restart
(:func:`_prediction_before_reset`), so a gap that ended in a re-initialisation is bridged like any other.

For the cascade, each downstream filter was conditioned on the *forward* estimate of the
filters upstream (the wrist absorbs part of the root's noise, and so on), so smoothing every
filter on its own pairs smoothed upstream states with downstream states that compensated
other, forward values — worse positions. :func:`smooth_trial` therefore smooths in cascade order:
the root; then a forward run of the rest with the smoothed root held, smoothed; then thumb
and ring-little with root and wrist held, smoothed. The full filter needs one pass.

Across a gap where the interphalangeal coupling held a hidden joint (``core.tracking.coupling``), the
forward run kept the joint's offset from the learned line as it was before the gap, frame after frame:
one error, repeated, that the backward pass treats as many independent measurements and so cannot
undo. Offline, the offset after the gap is known too: :func:`coupling_bridge` reads both ends off the
first pass's smoothed states and the passes are run again with the offset going linearly from one
to the other across the gap (the smoothed estimate of an offset that drifts as a random walk).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from handtrack.model.layout import N_STATES
from handtrack.tracking.bundles import FrameLog
from handtrack.tracking.filters import FilterSpec


def transition(spec: FilterSpec, cv: bool, dt: float) -> np.ndarray:
    """The transition Jacobian F of one filter's state (its positions, then its rates)."""
    fmat = np.eye(spec.size)
    if cv:
        n = len(spec.idx)
        fmat[:n, n:] = dt * np.eye(n)
    return fmat


def _filter_history(log: FrameLog, spec: FilterSpec, offset: int, cv: bool):
    """Means (T, 2, m) and covariances (T, 2, m, m) of one filter: prior [:, 0], posterior [:, 1]."""
    n, m = len(spec.idx), spec.size
    xs = log.hist_x[:, :, spec.idx]
    if cv:
        xs = np.concatenate([xs, log.hist_v[:, :, spec.idx]], axis=2)
    ps = log.hist_p[:, :, offset : offset + m * m].reshape(len(log.kind), 2, m, m)
    assert xs.shape[2] == m and n <= m
    return xs, ps


def _prediction_before_reset(xs_all, ps_all, kind, reset, t: int, fmat: np.ndarray):
    """The prior of frame ``t + 1`` as the filter would have predicted it from frame ``t`` had it not restarted there
    (its logged prior is the prediction from the re-solved state, which knows nothing of frame ``t``): ``F x_t`` and
    ``F P_t F' + Q``, with ``Q`` the process noise of frame ``t``'s own prediction (the pace factor of that moment
    included), read back from the log as ``P_prior(t) - F P_post(t-1) F'``. None where frame ``t`` was itself a
    start (no prediction to read ``Q`` from)."""
    if t < 1 or kind[t] != 2 or kind[t - 1] == 0 or reset[t]:
        return None
    pf_prev = ps_all[t - 1, 1]
    q = ps_all[t, 0] - fmat @ pf_prev @ fmat.T
    q = 0.5 * (q + q.T)
    pf = ps_all[t, 1]
    return fmat @ xs_all[t, 1], fmat @ pf @ fmat.T + q


def rts_smooth(log: FrameLog, specs: list[FilterSpec], cv: bool, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed states (T, 29; NaN where not tracked) from a forward run's ``log``, and the smoothed SD
    of every state (T, 29)."""
    if not len(log.kind):
        raise ValueError("the forward run kept no history (make its log with history=True)")
    out = log.states.copy()
    sd = np.full(out.shape, np.nan)
    kind, offset = log.kind, 0
    for k, spec in enumerate(specs):
        n = len(spec.idx)
        xs_all, ps_all = _filter_history(log, spec, offset, cv)
        offset += spec.size**2
        fmat = transition(spec, cv, dt)
        xs = ps = None
        for t in range(len(kind) - 1, -1, -1):
            if kind[t] == 0:
                xs = None
                continue
            xf, pf = xs_all[t, 1], ps_all[t, 1]
            if xs is None or kind[t + 1] != 2:
                prior = None
            elif log.reset[t + 1, k]:
                prior = _prediction_before_reset(xs_all, ps_all, kind, log.reset[:, k], t, fmat)
            else:
                prior = xs_all[t + 1, 0], ps_all[t + 1, 0]
            if prior is None:
                xs, ps = xf, pf
            else:
                xp, pp = prior
                gain = np.linalg.solve(pp, fmat @ pf).T  # C = Pf F^T Pp^-1 (both symmetric)
                xs = xf + gain @ (xs - xp)
                ps = pf + gain @ (ps - pp) @ gain.T
            out[t, spec.idx] = xs[:n]
            sd[t, spec.idx] = np.sqrt(np.diag(ps)[:n])
    return out, sd


def coupling_bridge(log: FrameLog, tracker, smoothed: np.ndarray) -> np.ndarray | None:
    """(T, C, 2) slope and target for every frame where a coupling held its joint in the run ``log``
    (NaN elsewhere), or None if none did. Over a gap ``s..e-1`` the target goes linearly from the
    smoothed residual ``x_j - a x_i`` at frame ``s-1`` to the one at ``e`` (``a`` the gap's slope);
    a gap at the start or end of the trial holds the one end it has."""
    coupled = log.coupled
    applied = np.isfinite(coupled[:, :, 0])
    if not applied.any():
        return None
    cp, n = tracker.coupling, len(coupled)
    bridge = np.full(coupled.shape, np.nan)
    for c in range(coupled.shape[1]):
        idx = tracker.filters[cp.filt[c]].idx
        gi, gj = idx[cp.i[c]], idx[cp.j[c]]
        on = np.flatnonzero(applied[:, c])
        for gap in np.split(on, np.flatnonzero(np.diff(on) > 1) + 1) if len(on) else []:
            s, e = gap[0], gap[-1] + 1
            a = coupled[s, c, 0]
            ends = [smoothed[k, gj] - a * smoothed[k, gi] if 0 <= k < n else np.nan for k in (s - 1, e)]
            pre, post = (ends[0] if np.isfinite(ends[0]) else ends[1]), (ends[1] if np.isfinite(ends[1]) else ends[0])
            if not np.isfinite(pre):
                continue  # neither end tracked: the run's own line
            w = (gap - s + 1) / (e - s + 1)
            bridge[gap, c, 0] = coupled[gap, c, 0]
            bridge[gap, c, 1] = pre + w * (post - pre)
    return bridge


def smooth_trial(
    make_tracker: Callable[[], object], points: np.ndarray, forward: tuple[object, FrameLog] | None = None
) -> tuple[np.ndarray, np.ndarray, object]:
    """Forward pass(es) and RTS smoothing of a whole trial (points (T, M, 3)).

    ``make_tracker()`` returns a fresh tracker. ``forward``, optional: a tracker that has already run the whole
    trial from a fresh start, and its log with history (the first pass, not run again). Returns the smoothed
    states, their SDs (each group's from the pass that smoothed it) and the first forward tracker. Where a
    coupling held a hidden joint, the first pass is run again with the gaps bridged (:func:`coupling_bridge`).
    """
    n = len(points)
    held = np.full((n, N_STATES), np.nan)
    smoothed = np.full((n, N_STATES), np.nan)
    smoothed_sd = np.full((n, N_STATES), np.nan)
    first = bridge = None
    stage = 0
    while True:
        if forward is not None and first is None:
            tracker, log = forward
            if not len(log.kind):
                raise ValueError("the forward run kept no history (make its log with history=True)")
        else:
            tracker = make_tracker()
            if bridge is not None:
                tracker.coupling = tracker.coupling._replace(bridge=bridge)
            log = tracker.log(n, history=True)
            tracker.run(points, log, held=None if stage == 0 else held)
        first = first or tracker
        # filters grouped by the stage whose evaluation they use: 0 root, 1 wrist, 2 palm
        stages = sorted({f.stage for f in tracker.filters})
        result, sd = rts_smooth(log, tracker.filters, tracker.cv, tracker.dt)
        if bridge is None and (bridge := coupling_bridge(log, tracker, result)) is not None:
            coupled = {tracker.filters[f].stage for f in tracker.coupling.filt}
            if stages[stage] in coupled:
                continue  # the same stage again, its coupled gaps bridged (a stage without couplings, the
                # cascade's root, does not depend on them: the later stages' passes take the bridge)
        for f in tracker.filters:
            if f.stage == stages[stage]:
                smoothed[:, f.idx] = result[:, f.idx]
                smoothed_sd[:, f.idx] = sd[:, f.idx]
                held[:, f.idx] = result[:, f.idx]
        stage += 1
        if stage == len(stages):  # a state no filter owns (a rigid palm's arch) keeps the forward value, 0
            owned = np.concatenate([f.idx for f in tracker.filters])
            rest = np.setdiff1d(np.arange(N_STATES), owned)
            smoothed[:, rest] = np.where(np.isfinite(smoothed[:, owned]).all(axis=1, keepdims=True), 0.0, np.nan)
            return smoothed, smoothed_sd, first
