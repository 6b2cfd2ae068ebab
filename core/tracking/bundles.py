"""The named bundles the compiled filter step takes (numba accepts named tuples of arrays).

- :class:`FilterBank` — the filters: which states and markers each owns, their covariances,
  process noise, limits, measurement noise;
- :class:`FrameBook` — one frame's working arrays and the per-filter / per-digit bookkeeping
  that carries over between frames (missing runs, coasting, lost digits, the plan);
- :class:`Coupling` — the interphalangeal couplings learned online;
- :class:`StepConfig` — the scalars of the options;
- :class:`FrameLog` — what a run of frames writes per frame (states, SDs, gated samples, and
  for the smoother the prior and posterior of every frame).

A field added to a bundle reaches every kernel that takes the bundle.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from handtrack.model.fk import FkScratch
from handtrack.model.layout import N_STATES

# what the plan says a filter does this frame
AUTO = 0  # update on its present markers; coast if it has none
HOLD = 1  # states held by the caller (the cascaded smoother): untouched, bookkeeping too
COAST = 2  # not updated, counted as coasting (the paper's extrapolation of a partly missing chain)
RESET = 3  # re-initialised this frame by frame-wise least squares: not updated, bookkeeping restarts


class FilterBank(NamedTuple):
    p3: np.ndarray  # (F, m + 1, m + 1) filter f's covariance in p3[f, :sizes[f], :sizes[f]], then a spare row/col
    p0: np.ndarray  # (F, m + 1, m + 1) the same at (re-)initialisation
    qd: np.ndarray  # (F, n) process noise per owned state
    sizes: np.ndarray  # (F,) int64 covariance size (n, or 2n with velocities)
    idx_flat: np.ndarray  # owned states of all filters, filter f at idx_off[f]:idx_off[f + 1]
    idx_off: np.ndarray  # (F + 1,)
    rows_flat: np.ndarray  # observed markers of all filters, in update order
    rows_off: np.ndarray  # (F + 1,)
    stage: np.ndarray  # (F,) model evaluation the filter uses (filters of one stage share it)
    lo: np.ndarray  # (29,) joint limits (+-inf: none)
    hi: np.ndarray  # (29,)
    r_var: np.ndarray  # (M,) measurement variance per marker, mm^2
    slide_state: np.ndarray  # (M,) flexion state whose half-angle slides the marker (-1: none)
    slide_var: np.ndarray  # (M,) mm^2 along the marker's arc (0: none)
    shift_digit: np.ndarray  # (M,) int64 the finger whose common shift the marker carries (-1: none)
    shift_var: np.ndarray  # (D,) mm^2 of each digit's common shift (0: none)
    shift_axis: np.ndarray  # (D, 2) int64 the markers whose model positions give the shift's direction (-1: none)
    sd_filter: np.ndarray  # (29,) filter owning each state
    sd_row: np.ndarray  # (29,) its row in that filter's covariance
    sd_k: np.ndarray  # (29,) calibrated SD factor
    sd_c: np.ndarray  # (29,) calibrated SD floor (mm, rad)
    sd_kh: np.ndarray  # (29,) the factor on a frame the state's digit has a marker hidden (same floor)
    sd_km: np.ndarray  # (29,) the factor on a frame it has two or more hidden (same floor)
    sd_digit: np.ndarray  # (29,) int64 each state's digit (index in DIGITS; -1: root, wrist, arch)


class FrameBook(NamedTuple):
    x: np.ndarray  # (29,) the state: mm, rad
    v: np.ndarray  # (29,) its rate (constant velocity; zeros for the random walk)
    zc: np.ndarray  # (M, 3) the frame, zeros where missing
    valid: np.ndarray  # (M,) bool
    accepted: np.ndarray  # (M,) bool: not rejected by the gate
    pts: np.ndarray  # (P, 3) model points at the last evaluation
    jac: np.ndarray  # (M, 3, 29)
    eval_rows: np.ndarray  # (R,) scratch: the markers a stage evaluates
    fk: FkScratch
    mode: np.ndarray  # (F,) AUTO / HOLD / COAST / RESET for this frame
    gates: np.ndarray  # (F,) this frame's gate per filter (0: off)
    missing_run: np.ndarray  # (F,) frames since the filter last had a marker
    coasting: np.ndarray  # (F,) bool: not updated last frame
    digit_rows: np.ndarray  # (D, K) int64 markers of each digit, -1 padded
    digit_missing: np.ndarray  # (D,) frames since any of the digit's markers was seen
    digit_lost: np.ndarray  # (D,) frames running with half or more of its markers gated out
    digit_misfit_mm: np.ndarray  # (D,) RMS distance of its markers from the model above which a digit misfits
    digit_over: np.ndarray  # (D,) frames running with the digit over that distance
    resid2: np.ndarray  # (M,) squared distance of each updated marker from the model after the update (NaN: none)
    nis: np.ndarray  # (M,) each accepted marker's squared Mahalanobis innovation this frame (NaN: none)
    digit_pace: np.ndarray  # (D, 2) running means (short, long) of the digit's innovations over their expectation
    digit_adapts: np.ndarray  # (D,) bool: the digit's process noise follows its pace (adaptive noise)
    digit_qf: np.ndarray  # (D,) the factor on each digit's process variance at the next prediction
    q_scratch: np.ndarray  # (n,) scratch: one filter's process noise with those factors
    target: np.ndarray  # (29,) states set by the plan after prediction (NaN: free)
    prev: np.ndarray  # (2, 29) the last two posteriors (the paper's extrapolation)
    prior_x: np.ndarray  # (29,) the last prediction (kept for the smoother)
    prior_v: np.ndarray  # (29,)
    prior_p: np.ndarray  # (F, m, m)


class Coupling(NamedTuple):
    filt: np.ndarray  # (C,) filter holding both states
    i: np.ndarray  # (C,) driver's row in that filter
    j: np.ndarray  # (C,) driven state's row
    tip: np.ndarray  # (C, K) markers whose absence turns the coupling on (-1 padded)
    rows: np.ndarray  # (C, K) the digit's markers (-1 padded): all seen, the frame enters the regression
    stats: np.ndarray  # (C, 10) regression sums, offset from the line, frames since the tip was seen, and the
    # slope and target applied this frame (NaN: not applied)
    bridge: np.ndarray  # (T, C, 2) or (0, C, 2): slope and target to apply at frame t instead (NaN: the line's)


class StepConfig(NamedTuple):
    cv: bool  # constant velocity (else random walk)
    dt: float  # s
    gate: float  # innovation gate (chi-square, 3 dof; 0: off)
    clip: bool  # joint limits on
    reinit_frames: int  # frames of absence after which a chain or digit is re-solved
    lost_frames: int  # frames of a digit mostly gated out before it is re-solved (0: never)
    misfit_frames: int  # frames of a digit far from its markers before it is re-solved (0: never)
    extrapolate: bool  # the paper's extrapolation of a partly missing chain
    history: bool  # keep the prior of every frame (the smoother)
    forget: float  # coupling: per-frame forgetting factor
    min_n: float  # coupling: frames of evidence before it applies
    min_sd: float  # coupling: rad, its tightest noise
    pace_keep: float  # adaptive process noise: per-frame weight of the short running mean (0: off)
    pace_keep_long: float  # ... of the long one (the digit's usual level)
    pace_over: float  # ... how far the short mean may run over the long one before the process noise grows with it
    pace_max: float  # ... the most it grows (a factor on the variance)


class FrameLog(NamedTuple):
    """Per frame t of a run: outputs, and (when ``kind`` is not empty) the smoother's history."""

    states: np.ndarray  # (T, 29)
    sd: np.ndarray  # (T, 29) mm, rad
    rejected: np.ndarray  # (T,) samples gated out
    gated: np.ndarray  # (T, M) bool
    kind: np.ndarray  # (H,) int8: 0 not tracking, 1 initialised, 2 stepped (H = T or 0)
    hist_x: np.ndarray  # (H, 2, 29) prior and posterior positions
    hist_v: np.ndarray  # (H, 2, 29) velocities
    hist_p: np.ndarray  # (H, 2, K) covariances packed filter by filter
    reset: np.ndarray  # (H, F) bool: the filter restarted at this frame
    coupled: np.ndarray  # (H, C, 2): slope and target of each coupling applied at this frame (NaN: none)


def new_log(n_frames: int, n_markers: int, sizes: np.ndarray, n_couplings: int, history: bool) -> FrameLog:
    h = n_frames if history else 0
    k = int((np.asarray(sizes) ** 2).sum())
    return FrameLog(
        np.full((n_frames, N_STATES), np.nan),
        np.full((n_frames, N_STATES), np.nan),
        np.zeros(n_frames, dtype=np.int64),
        np.zeros((n_frames, n_markers), dtype=np.bool_),
        np.zeros(h, dtype=np.int8),
        np.full((h, 2, N_STATES), np.nan),
        np.full((h, 2, N_STATES), np.nan),
        np.full((h, 2, k), np.nan),
        np.zeros((h, len(sizes)), dtype=np.bool_),
        np.full((h, n_couplings, 2), np.nan),
    )
