"""Rauch-Tung-Striebel smoothing (offline, ``--smooth``).

:func:`rts_smooth` is the backward pass over one forward run's history — the prior and posterior
mean and covariance of every frame (a :class:`~core.tracking.bundles.FrameLog` kept with history)
and the transition Jacobian of every filter, as filterpy's ``rts_smoother(Xs, Ps, Fs, Qs)`` takes
them. Random walk: ``F = I``; constant velocity: ``F = [[I, dt I], [0, I]]``. Frames before
initialisation stay as they are; a filter re-initialised at a frame restarts its pass there.

For the cascade, each downstream filter was conditioned on the *forward* estimate of the
filters upstream (the wrist absorbs part of the root's noise, and so on), so smoothing every
filter on its own pairs smoothed upstream states with downstream states that compensated
other, forward values — worse positions. :func:`smooth_trial` therefore smooths in cascade order:
the root; then a forward run of the rest with the smoothed root held, smoothed; then thumb
and ring-little with root and wrist held, smoothed. The full filter needs one pass.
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
            if xs is None or kind[t + 1] != 2 or log.reset[t + 1, k]:
                xs, ps = xf, pf
            else:
                xp, pp = xs_all[t + 1, 0], ps_all[t + 1, 0]
                gain = np.linalg.solve(pp, fmat @ pf).T  # C = Pf F^T Pp^-1 (both symmetric)
                xs = xf + gain @ (xs - xp)
                ps = pf + gain @ (ps - pp) @ gain.T
            out[t, spec.idx] = xs[:n]
            sd[t, spec.idx] = np.sqrt(np.diag(ps)[:n])
    return out, sd


def smooth_trial(make_tracker: Callable[[], object], points: np.ndarray) -> tuple[np.ndarray, np.ndarray, object]:
    """Forward pass(es) and RTS smoothing of a whole trial (points (T, M, 3)).

    ``make_tracker()`` returns a fresh tracker. Returns the smoothed states, their SDs (each group's
    from the pass that smoothed it) and the first forward tracker.
    """
    n = len(points)
    held = np.full((n, N_STATES), np.nan)
    smoothed = np.full((n, N_STATES), np.nan)
    smoothed_sd = np.full((n, N_STATES), np.nan)
    first = None
    stage = 0
    while True:
        tracker = make_tracker()
        log = tracker.log(n, history=True)
        tracker.run(points, log, held=None if stage == 0 else held)
        first = first or tracker
        # filters grouped by the stage whose evaluation they use: 0 root, 1 wrist, 2 palm
        stages = sorted({f.stage for f in tracker.filters})
        result, sd = rts_smooth(log, tracker.filters, tracker.cv, tracker.dt)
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
