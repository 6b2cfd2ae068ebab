"""The tracker: the paper's four-filter cascade or one full EKF, stepping frame by frame.

Per frame (cascade): predict every filter; evaluate the model at the prediction and update
the root filter on the bracelet markers; evaluate again and update index-middle-wrist on the
index and middle markers; evaluate again and update thumb and ring-little (independent given
the palm) on their markers. The full filter does one evaluation and one update on all 24.

An ordinary frame is one compiled call (``kernels.frame_step``). The Python path here handles
the rest: initialisation, re-initialisation of a chain after a long occlusion, the paper's
extrapolation, held states (for the cascaded smoother) and history (for smoothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.calibration.geometry import rigid_fit
from core.model.kinematics import HandKinematics, _fk_jac
from core.model.layout import (
    DIGITS,
    MIN_ROOT_MARKERS,
    N_STATES,
    PROTOCOL_MARKER_SET,
    STATE_INDEX,
    MarkerSet,
    digit_marker_labels,
    finger_state_slice,
)
from core.model.limits import state_bounds
from core.model.params import HandModel
from core.tracking import kernels
from core.tracking.baseline import FramewiseSolver
from core.tracking.options import TrackerOptions
from core.tracking.uncertainty import factors, sd_from_covariance, sd_row_bytes

_DEG = np.pi / 180.0
_STAGES = {"root": 0, "index_middle_wrist": 1, "thumb": 2, "ring_little": 2}


@dataclass
class _Filter:
    name: str
    idx: np.ndarray  # model states it owns
    rows: np.ndarray  # markers it observes
    stage: int  # model evaluation it uses (0: prediction, 1: after root, 2: after wrist)
    p: np.ndarray  # covariance (a view into Tracker._p3)
    p0: np.ndarray  # covariance at (re-)initialisation
    q_diag: np.ndarray  # process noise per owned state


def _sd_per_state(opts: TrackerOptions, accel: bool) -> np.ndarray:
    """Per-state SD in internal units (mm, rad) for velocity (random walk) or acceleration."""
    suffix = "accel_sd" if accel else "velocity_sd"
    g = {k: getattr(opts, f"{k}_{suffix}") for k in ("root_translation", "root_rotation", "wrist", "finger", "thumb")}
    sd = np.empty(N_STATES)
    sd[0:3] = g["root_translation"]
    sd[3:6] = g["root_rotation"] * _DEG
    sd[6:8] = g["wrist"] * _DEG
    sd[8:24] = g["finger"] * _DEG
    sd[24:29] = g["thumb"] * _DEG
    return sd


def skin_slide_states(ms: MarkerSet = PROTOCOL_MARKER_SET) -> np.ndarray:
    """(M,) for each marker the flexion state whose half-angle slides it along its joint (-1: none)."""
    out = -np.ones(ms.n, dtype=np.int64)
    index = ms.index
    for d in DIGITS:
        labels = digit_marker_labels(d)
        flex = (
            ["T_TM_flex", "T_MCP_flex", "T_IP_flex"]
            if d == "T"
            else [f"{d}_MCP_flex", f"{d}_PIP_flex", f"{d}_DIP_flex"]
        )
        for lab, st in zip(labels[:3], flex):
            out[index[lab]] = STATE_INDEX[st]
    return out


def marker_variances(model: HandModel, marker_sd_mm: float) -> np.ndarray:
    """Measurement variance per marker (M,): the marker SD, or the calibration's fit residual if larger.

    The residual (RMS per axis of the calibrated model against that marker over the calibration
    frames, stored in the model's meta) is what the model cannot explain: real skin markers over
    a real thumb miss a 5-DoF chain by millimetres. Taking it as noise keeps the innovation gate
    from rejecting good samples of a digit the model only roughly fits.
    """
    labels = model.marker_set.labels
    fit = model.meta.get("marker_residual_mm", {}) if isinstance(model.meta, dict) else {}
    sd = np.array([max(marker_sd_mm, float(fit.get(lab, 0.0)) / np.sqrt(3.0)) for lab in labels])
    return sd**2


def _coupling_prior(
    n0: float, slope: float = 2 / 3, mean_deg: float = 30.0, sd_deg: float = 20.0, scatter_deg: float = 8.0
) -> np.ndarray:
    """Sufficient statistics of ``n0`` pseudo-samples on the line last = ``slope`` x previous joint.

    The interphalangeal coupling of real hands (DIP flexion ~ 2/3 of PIP); the trial's own frames
    replace it as they accumulate (the sums are forgotten with a time constant).
    """
    mx, vx, res = np.radians(mean_deg), np.radians(sd_deg) ** 2, np.radians(scatter_deg) ** 2
    my = slope * mx
    return n0 * np.array([1.0, mx, my, vx + mx**2, slope * vx + mx * my, slope**2 * vx + res + my**2])


def root_from_markers(kin: HandKinematics, z: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """A state (29,) with the root pose from a rigid fit of the root (bracelet or forearm) markers, angles zero."""
    q = np.zeros(N_STATES)
    k = len(kin.marker_set.root)
    local = kin.points(q)[:k]  # root markers in the root frame (mirrored for a left hand)
    rot, trans, _, _ = rigid_fit(local, np.where(valid[:k, None], z[:k], np.nan)[None])
    q[:3] = trans[0]
    q[3:6] = euler_xyz(rot[0])
    return q


def euler_xyz(r: np.ndarray) -> np.ndarray:
    """Intrinsic X-Y-Z Euler angles (rad) of a rotation matrix, R = Rx(a) Ry(b) Rz(c) (the root's convention)."""
    b = np.arcsin(np.clip(r[0, 2], -1.0, 1.0))
    return np.array([np.arctan2(-r[1, 2], r[2, 2]), b, np.arctan2(-r[0, 1], r[0, 0])])


def usable_for_init(valid: np.ndarray, ms: MarkerSet = PROTOCOL_MARKER_SET) -> bool:
    """A frame can start the tracker: 3+ root (bracelet) markers and 3+ of every digit's 4 markers."""
    k = len(ms.root)
    if valid[:k].sum() < MIN_ROOT_MARKERS:
        return False
    return all(valid[k + 4 * i : k + 4 + 4 * i].sum() >= 3 for i in range(5))


class Tracker:
    """Steps an EKF over marker frames of one subject's model.

    Use :meth:`step` for live data (one (M, 3) frame at a time in the order of the model's
    ``marker_set.labels``, M = 24 for the protocol; lab mm, NaN for missing) or
    ``core.tracking.api.track`` for a whole trial. Until a frame usable for initialisation
    arrives, ``step`` returns None.
    """

    def __init__(
        self, model: HandModel, rate_hz: float, options: TrackerOptions | None = None, keep_history: bool = False
    ) -> None:
        self.model = model
        self.options = opts = options or TrackerOptions()
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.kin = HandKinematics(model)
        self.marker_set = self.kin.marker_set
        self.n_markers = self.kin.n_markers
        self.cv = opts.process == "constant_velocity"
        bounds = state_bounds()
        self.lo, self.hi = bounds if opts.joint_limits else (np.full(N_STATES, -np.inf), np.full(N_STATES, np.inf))
        self.solver = FramewiseSolver(self.kin, *bounds)
        self.r_var = marker_variances(model, opts.marker_sd_mm)
        self.gate = float(opts.gate)
        self.reinit_frames = max(1, int(round(opts.reinit_after_s * self.rate_hz)))
        self.x = np.zeros(N_STATES)
        self.v = np.zeros(N_STATES)
        self.history: list | None = [] if keep_history else None
        self._prev = [np.zeros(N_STATES), np.zeros(N_STATES)]  # last two posteriors (extrapolation)
        self._extrapolate = opts.missing == "extrapolate"
        self.initialised = False
        self.frame = -1
        self.init_frame = -1
        self.rejected_total = 0
        self.last_rejected = 0
        self.reinit_count = 0
        self.events: list[str] = []  # what was unusual in the last frame ("reinit:T"), for the flags column
        self._build_filters()

    def _build_filters(self) -> None:
        if self.options.scheme == "cascade":
            specs = [(c.name, c.states, c.markers, _STAGES[c.name]) for c in self.marker_set.subchains()]
        else:
            ms = self.marker_set  # root, palm, then the digits proximal to distal (the update's order)
            rows = ms.root_rows + ms.palm_rows + ms.digit_rows(*DIGITS)
            specs = [("full", tuple(range(N_STATES)), rows, 0)]
        sd = _sd_per_state(self.options, accel=self.cv)
        init_sd = np.where(np.arange(N_STATES) < 3, 5.0, 5.0 * _DEG)
        self.filters: list[_Filter] = []
        for name, states, rows, stage in specs:
            idx = np.array(states, dtype=np.int64)
            if self.cv:  # rates start near zero; q_diag is the acceleration spectral density
                p0 = np.diag(np.r_[init_sd[idx] ** 2, (sd[idx] * 0.05) ** 2])
                q_diag = sd[idx] ** 2
            else:  # random walk: velocity SD x dt per step
                p0 = np.diag(init_sd[idx] ** 2)
                q_diag = (sd[idx] * self.dt) ** 2
            self.filters.append(_Filter(name, idx, np.array(rows, dtype=np.int64), stage, p0, p0, q_diag))
        nf = len(self.filters)
        sizes = [f.p0.shape[0] for f in self.filters]
        self._sizes = np.array(sizes, dtype=np.int64)
        self._p3 = np.zeros((nf, max(sizes), max(sizes)))
        self._qd3 = np.zeros((nf, max(sizes)))
        for k, f in enumerate(self.filters):
            self._p3[k, : sizes[k], : sizes[k]] = f.p0
            self._qd3[k, : len(f.idx)] = f.q_diag
            f.p = self._p3[k, : sizes[k], : sizes[k]]
        self._idx_flat = np.concatenate([f.idx for f in self.filters])
        # for each model state: the filter that owns it and its row in that filter's covariance
        self._sd_factors = factors(calibrated=self.options.sd_calibration)
        self._sd_buf = np.empty(64 + 24 * N_STATES, dtype=np.uint8)
        self._sd_scratch = np.empty(N_STATES)
        self._sd_filter = np.zeros(N_STATES, dtype=np.int64)
        self._sd_row = np.zeros(N_STATES, dtype=np.int64)
        for k, f in enumerate(self.filters):
            self._sd_filter[f.idx] = k
            self._sd_row[f.idx] = np.arange(len(f.idx))
        self._idx_off = np.cumsum([0] + [len(f.idx) for f in self.filters]).astype(np.int64)
        self._rows_flat = np.concatenate([f.rows for f in self.filters])
        self._rows_off = np.cumsum([0] + [len(f.rows) for f in self.filters]).astype(np.int64)
        self._stage = np.array([f.stage for f in self.filters], dtype=np.int64)
        self._active = np.zeros(nf, dtype=np.bool_)
        self._gates = np.zeros(nf)
        self._missing_run = np.zeros(nf, dtype=np.int64)  # frames since the filter last had a marker
        self._coasting = np.zeros(nf, dtype=np.bool_)  # not updated last frame
        # a digit whose 4 markers were all gone for reinit_after_s is re-solved when it returns
        self._digit_rows = np.array([self.marker_set.digit_rows(d) for d in DIGITS], dtype=np.int64)
        self._digit_states = [np.arange(N_STATES)[finger_state_slice(d)] for d in DIGITS]
        self._digit_missing = np.zeros(len(DIGITS), dtype=np.int64)
        # frames running with half or more of a digit's markers gated out
        self._digit_lost = np.zeros(len(DIGITS), dtype=np.int64)
        self._lost_frames = int(self.options.lost_after_frames) if self.gate > 0 else 0
        self._pts = np.empty((len(self.kin.point_names), 3))
        n = self.n_markers
        self._jac = np.empty((n, 3, N_STATES))
        self._accepted = np.zeros(n, dtype=np.bool_)
        self._zc = np.zeros((n, 3))
        self._valid = np.zeros(n, dtype=np.bool_)
        self._slide_state = skin_slide_states(self.marker_set)
        self._slide_var = self.options.skin_slide_sd_mm**2
        self._setup_coupling()

    def _setup_coupling(self) -> None:
        """Driver/driven state pairs and their filters, applied in this order while markers are hidden:

        MCP->PIP per finger (thumb: TM->MCP) while both the last joint's marker and the tip marker
        are hidden (the middle joint is then seen only through its own marker's half-angle slide),
        then PIP->DIP per finger and MCP->IP for the thumb while the tip marker is hidden. Priors
        (replaced by the trial's own frames as they come): PIP ~ MCP (scatter 15 deg), DIP ~ 2/3 PIP.
        """
        pairs = [(f"{d}_MCP_flex", f"{d}_PIP_flex", d, (2, 3), 1.0, 15.0) for d in "IMRL"]
        pairs += [("T_TM_flex", "T_MCP_flex", "T", (2, 3), 1.0, 15.0)]
        pairs += [(f"{d}_PIP_flex", f"{d}_DIP_flex", d, (3, 3), 2 / 3, 8.0) for d in "IMRL"]
        pairs += [("T_MCP_flex", "T_IP_flex", "T", (3, 3), 2 / 3, 8.0)]
        if not self.options.coupling:
            pairs = []
        cf, ci, cj, tip, rows, prior = [], [], [], [], [], []
        for drv, dvn, d, hidden, slope, scatter in pairs:
            si, sj = STATE_INDEX[drv], STATE_INDEX[dvn]
            k = next(k for k, f in enumerate(self.filters) if si in f.idx and sj in f.idx)
            cf.append(k)
            ci.append(int(np.flatnonzero(self.filters[k].idx == si)[0]))
            cj.append(int(np.flatnonzero(self.filters[k].idx == sj)[0]))
            digit_rows = self.marker_set.digit_rows(d)
            tip.append([digit_rows[hidden[0]], digit_rows[hidden[1]]])
            rows.append(list(digit_rows))
            prior.append(np.r_[_coupling_prior(self.rate_hz * 0.5, slope=slope, scatter_deg=scatter), 0.0, 0.0])
        self._cp_filter = np.array(cf, dtype=np.int64)
        self._cp_i = np.array(ci, dtype=np.int64)
        self._cp_j = np.array(cj, dtype=np.int64)
        self._cp_tip = np.array(tip, dtype=np.int64).reshape(len(pairs), 2)
        self._cp_rows = np.array(rows, dtype=np.int64).reshape(len(pairs), 4)
        # regression sums (6), then the offset from the line and the frames since the tip was seen
        self._cp_stats = np.array(prior, dtype=np.float64).reshape(len(pairs), 8)
        self._cp_forget = 1.0 - 1.0 / (self.options.coupling_memory_s * self.rate_hz)
        self._cp_min_n = 0.5 * self.rate_hz  # half a second of fully visible frames first
        self._cp_min_sd = self.options.coupling_min_sd_deg * _DEG

    def _couple(self, valid: np.ndarray) -> None:
        if len(self._cp_filter):
            kernels.coupling_step(
                self.x,
                self.v,
                self._p3,
                self._sizes,
                self._idx_flat,
                self._idx_off,
                self.cv,
                valid,
                self._accepted,
                self._cp_filter,
                self._cp_i,
                self._cp_j,
                self._cp_tip,
                self._cp_rows,
                self._cp_stats,
                self._cp_forget,
                self._cp_min_n,
                self._cp_min_sd,
            )

    # -- initialisation ---------------------------------------------------------------
    def initialise(self, z: np.ndarray, valid: np.ndarray) -> None:
        """Root from its markers (the geometric rigid fit), then every angle by frame-wise least squares."""
        q, _ = self.solver.solve(root_from_markers(self.kin, z, valid), z, valid, iterations=60)
        self.x = q
        self.v[:] = 0.0
        for f in self.filters:
            f.p[...] = f.p0
        self._missing_run[:] = 0
        self._coasting[:] = False
        self._digit_missing[:] = 0
        self._digit_lost[:] = 0
        self._prev = [q.copy(), q.copy()]
        self.initialised = True
        self.init_frame = self.frame

    # -- one frame -----------------------------------------------------------------------
    def step(self, z: np.ndarray, fixed: np.ndarray | None = None) -> np.ndarray | None:
        """Process one frame; returns the state (29,: mm, rad) or None before initialisation.

        ``fixed`` (29,), optional: states to hold at the given values this frame (NaN = free);
        a filter all of whose states are held is skipped. The cascaded smoother uses it.
        """
        self.frame += 1
        self.events = []
        self._accepted[:] = True  # the updates clear it for every row they process; True = not rejected
        z = np.ascontiguousarray(z, dtype=np.float64)
        if self.initialised and self.history is None and fixed is None:
            rejected = kernels.frame_step(
                z,
                self._zc,
                self._valid,
                self._missing_run,
                self._coasting,
                self._digit_rows,
                self._digit_missing,
                self._digit_lost,
                self._lost_frames,
                self.reinit_frames,
                self.options.missing == "extrapolate",
                self.gate,
                self.x,
                self.v,
                self._cp_filter,
                self._cp_i,
                self._cp_j,
                self._cp_tip,
                self._cp_rows,
                self._cp_stats,
                self._cp_forget,
                self._cp_min_n,
                self._cp_min_sd,
                self._p3,
                self._sizes,
                self._idx_flat,
                self._idx_off,
                self._rows_flat,
                self._rows_off,
                self._stage,
                self._qd3,
                self._active,
                self._gates,
                self.cv,
                self.dt,
                self.r_var,
                self.lo,
                self.hi,
                self.options.joint_limits,
                self._pts,
                self._jac,
                self._accepted,
                self._slide_state,
                self._slide_var,
                *self.kin._args,
            )
            if rejected >= 0:
                self._finish(rejected)
                return self.x.copy()
        valid = np.isfinite(z).all(axis=1)
        self._valid[:] = valid
        zc = np.where(valid[:, None], z, 0.0)
        if not self.initialised:
            if not usable_for_init(valid, self.marker_set):
                self._record(None)
                return None
            self.initialise(zc, valid)
            self._record(None, initial=True)
            return self.x.copy()
        self._slow_step(zc, valid, fixed)
        return self.x.copy()

    def _slow_step(self, zc: np.ndarray, valid: np.ndarray, fixed: np.ndarray | None) -> None:
        opts = self.options
        if self.cv:
            self.x += self.v * self.dt
        held = np.zeros(N_STATES, dtype=bool) if fixed is None else np.isfinite(fixed)
        if held.any():
            self.x[held] = fixed[held]
        for f in self.filters:
            kernels.predict(f.p, len(f.idx), self.cv, self.dt, f.q_diag)
        priors = self._snapshot() if self.history is not None else None
        for d in range(len(DIGITS)):
            rows = self._digit_rows[d]
            if valid[rows].any():
                if self._digit_missing[d] >= self.reinit_frames and not held[self._digit_states[d]].all():
                    self._reinit_digit(d, zc, valid)
                self._digit_missing[d] = 0
            else:
                self._digit_missing[d] += 1
        evaluated_stage, dirty = -1, True  # model evaluation at the current state, and for which stage
        rejected = 0
        for k, f in enumerate(self.filters):
            if held[f.idx].all():
                continue
            present = valid[f.rows]
            if not present.any():
                self._missing_run[k] += 1
                self._coasting[k] = True
                continue
            if self._missing_run[k] >= self.reinit_frames and present.sum() >= min(3, len(f.rows)):
                self._reinit_chain(k, zc, valid)
                dirty = True
                continue
            if opts.missing == "extrapolate" and not present.all():
                p1, p2 = self._prev  # the paper: continue the last change; re-solved after a long run
                self.x[f.idx] = 2 * p1[f.idx] - p2[f.idx]
                self._missing_run[k] += 1
                self._coasting[k] = True
                dirty = True
                continue
            if dirty and f.stage != evaluated_stage:
                _fk_jac(self.x, *self.kin._args, self.n_markers, self._pts, self._jac)
                evaluated_stage, dirty = f.stage, False
            gate = 0.0 if self._coasting[k] else self.gate  # first update after coasting: not gated
            rejected += kernels.update(
                self.x,
                self.v,
                f.p,
                f.idx,
                self.cv,
                f.rows,
                self._pts,
                self._jac,
                zc,
                valid,
                self.r_var,
                gate,
                self._accepted,
                self._slide_state,
                self._slide_var,
            )
            self._missing_run[k] = 0
            self._coasting[k] = False
            dirty = True
            if opts.joint_limits:
                clipped = np.clip(self.x[f.idx], self.lo[f.idx], self.hi[f.idx])
                self.v[f.idx] = np.where(clipped != self.x[f.idx], 0.0, self.v[f.idx])
                self.x[f.idx] = clipped
        self._couple(valid)
        kernels.mark_lost_digits(
            valid,
            self._accepted,
            self._digit_rows,
            self._digit_lost,
            self._digit_missing,
            self._lost_frames,
            self.reinit_frames,
        )
        self._finish(rejected)
        self._record(priors)

    def state_sd(self, raw: bool = False, degrees: bool = False) -> np.ndarray:
        """(29,) the standard deviation of every state after the last frame (mm, rad; with ``degrees`` the
        angles in degrees, as the CSVs): calibrated per joint group (``core.tracking.uncertainty``) unless
        ``raw`` or the options turn that off."""
        k, c = self._sd_factors if not raw else factors(calibrated=False)
        out = np.empty(N_STATES)
        sd_from_covariance(self._p3, self._sd_filter, self._sd_row, k, c, 3 if degrees else N_STATES, out)
        return out

    def sd_row(self, frame: int, time_s: float) -> bytes:
        """The SD CSV's row for the last frame (frame, time_s, 29 SDs in mm / deg), formatted in compiled code."""
        k, c = self._sd_factors
        n = sd_row_bytes(self._p3, self._sd_filter, self._sd_row, k, c, frame, time_s, self._sd_scratch, self._sd_buf)
        return self._sd_buf[:n].tobytes()

    def gated(self) -> np.ndarray:
        """(M,) the samples of the last frame that the innovation gate rejected."""
        return self._valid & ~self._accepted

    def _finish(self, rejected: int) -> None:
        self.rejected_total += rejected
        self.last_rejected = rejected
        if self._extrapolate:  # only the paper's extrapolation reads the last two states
            self._prev[1][:] = self._prev[0]
            self._prev[0][:] = self.x

    def _reinit_chain(self, k: int, z: np.ndarray, valid: np.ndarray) -> None:
        """Frame-wise least squares for one chain's states after a long occlusion; its P restarts."""
        f = self.filters[k]
        self.x, _ = self.solver.solve(self.x, z, valid, states=f.idx, rows=f.rows, iterations=30)
        self.v[f.idx] = 0.0
        self._prev[0][f.idx] = self.x[f.idx]  # no rate across the jump: extrapolation restarts at rest
        f.p[...] = f.p0
        self._missing_run[k] = 0
        self._coasting[k] = False
        self.reinit_count += 1
        self.events += [f"reinit:{d}" for d, st in zip(DIGITS, self._digit_states) if np.isin(st, f.idx).any()] or [
            "reinit:root"
        ]

    def _reinit_digit(self, d: int, z: np.ndarray, valid: np.ndarray) -> None:
        """A digit back after a long absence: its states by frame-wise least squares, its variances reset."""
        states = self._digit_states[d]
        self.x, _ = self.solver.solve(self.x, z, valid, states=states, rows=self._digit_rows[d], iterations=30)
        self.v[states] = 0.0
        self._prev[0][states] = self.x[states]
        for f in self.filters:
            local = np.flatnonzero(np.isin(f.idx, states))
            if len(local):
                n = len(f.idx)
                for offset in (0, n) if self.cv else (0,):
                    rows = local + offset
                    f.p[rows, :] = 0.0
                    f.p[:, rows] = 0.0
                    f.p[rows, rows] = f.p0[rows, rows]
        self.reinit_count += 1
        self.events.append(f"reinit:{DIGITS[d]}")

    def _snapshot(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        return [(self.x[f.idx].copy(), self.v[f.idx].copy(), f.p.copy()) for f in self.filters]

    def _record(self, priors, initial: bool = False) -> None:
        """History for the smoother: per frame None (not tracking), ("init", posterior) or ("step", prior, posterior)."""
        if self.history is None:
            return
        if priors is None:
            self.history.append(("init", self._snapshot()) if initial else None)
        else:
            self.history.append(("step", priors, self._snapshot()))
