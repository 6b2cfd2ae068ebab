"""Rauch-Tung-Striebel smoothing (offline, ``--smooth``).

``rts_smooth`` is the backward pass over one forward run's stored history, per filter.
Random walk: ``F = I``; constant velocity: ``F = [[I, dt I], [0, I]]``. Frames before
initialisation stay as they are; a re-initialised chain restarts its pass.

For the cascade, each downstream filter was conditioned on the *forward* estimate of the
filters upstream (the wrist absorbs part of the root's noise, and so on), so smoothing every
filter on its own pairs smoothed upstream states with downstream states that compensated
other, forward values — worse positions. ``smooth_trial`` therefore smooths in cascade order:
the root; then a forward run of the rest with the smoothed root held, smoothed; then thumb
and ring-little with root and wrist held, smoothed. The full filter needs one pass.
"""

from __future__ import annotations

import numpy as np

from core.model.layout import N_STATES


def rts_smooth(tracker, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed copy of ``states`` (T, 29) from ``tracker.history`` (same length), and the smoothed SD of
    every state (T, 29; NaN where not tracked)."""
    hist = tracker.history
    if hist is None or len(hist) != len(states):
        raise ValueError("the tracker kept no history for these frames (create it with keep_history=True)")
    out = states.copy()
    sd = np.full(states.shape, np.nan)
    cv = tracker.cv
    dt = tracker.dt
    for k, f in enumerate(tracker.filters):
        n = len(f.idx)
        m = 2 * n if cv else n
        fmat = np.eye(m)
        if cv:
            fmat[:n, n:] = dt * np.eye(n)
        xs = None
        ps = None
        for t in range(len(hist) - 1, -1, -1):
            h = hist[t]
            if h is None:
                xs = None
                continue
            post = h[-1][k]
            xf = np.r_[post[0], post[1]] if cv else post[0]
            pf = post[2]
            if xs is None or t + 1 >= len(hist) or hist[t + 1] is None or hist[t + 1][0] != "step":
                xs, ps = xf, pf
            else:
                prior = hist[t + 1][1][k]
                xp = np.r_[prior[0], prior[1]] if cv else prior[0]
                pp = prior[2]
                gain = np.linalg.solve(pp, fmat @ pf).T  # C = Pf F^T Pp^-1 (both symmetric)
                xs = xf + gain @ (xs - xp)
                ps = pf + gain @ (ps - pp) @ gain.T
            out[t, f.idx] = xs[:n]
            sd[t, f.idx] = np.sqrt(np.diag(ps)[:n])
    assert out.shape[1] == N_STATES
    return out, sd


def smooth_trial(make_tracker, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, object]:
    """Forward pass(es) and RTS smoothing of a whole trial (points (T, 24, 3)).

    ``make_tracker()`` returns a fresh tracker keeping history. Returns the smoothed states, their
    SDs (each group's from the pass that smoothed it) and the first forward tracker.
    """
    n = len(points)
    held = np.full((n, N_STATES), np.nan)
    smoothed = np.full((n, N_STATES), np.nan)
    smoothed_sd = np.full((n, N_STATES), np.nan)
    first = None
    groups: list[list[int]] | None = None
    stage = 0
    while True:
        tracker = make_tracker()
        states = np.full((n, N_STATES), np.nan)
        for t in range(n):
            x = tracker.step(points[t], None if stage == 0 else held[t])
            if x is not None:
                states[t] = x
        if first is None:
            first = tracker
            # filters grouped by the stage whose evaluation they use: 0 root, 1 wrist, 2 palm
            stages = sorted({f.stage for f in tracker.filters})
            groups = [[k for k, f in enumerate(tracker.filters) if f.stage == s] for s in stages]
        result, sd = rts_smooth(tracker, states)
        for k in groups[stage]:
            idx = tracker.filters[k].idx
            smoothed[:, idx] = result[:, idx]
            smoothed_sd[:, idx] = sd[:, idx]
            held[:, idx] = result[:, idx]
        stage += 1
        if stage == len(groups):
            return smoothed, smoothed_sd, first
