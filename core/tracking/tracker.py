"""The tracker: the paper's four-filter cascade or one full EKF, stepping frame by frame.

Per frame (cascade): predict every filter; evaluate the model at the prediction and update
the root filter on the bracelet markers; evaluate again and update index-middle-wrist on the
index and middle markers; evaluate again and update thumb and ring-little (independent given
the palm) on their markers. The full filter does one evaluation and one update on all 24.

There is one frame step, compiled (``core.tracking.kernels``). Python decides what the unusual
frames need and the step runs them: the first frame (initialisation by frame-wise least squares),
a chain or digit back after a long occlusion (re-solved, its covariance restarted), the paper's
extrapolation of a partly missing chain, states the caller holds (the cascaded smoother).
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.geometry.rigid import rigid_fit
from handtrack.model.fk import new_scratch
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import (
    ARCH,
    DIGITS,
    MIN_ROOT_MARKERS,
    N_STATES,
    PROTOCOL_MARKER_SET,
    MarkerSet,
    finger_state_slice,
)
from handtrack.model.limits import state_bounds
from handtrack.model.params import HandModel
from handtrack.tracking import kernels
from handtrack.tracking.baseline import FramewiseSolver
from handtrack.tracking.bundles import COAST, HOLD, RESET, FrameBook, FrameLog, StepConfig, new_log
from handtrack.tracking.coupling import build_coupling
from handtrack.tracking.filters import DEG, build_bank, filter_specs
from handtrack.tracking.kernels import PACE_LONG_S, PACE_MAX, PACE_OVER, PACE_SHORT_S
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.quality import misfit_distances
from handtrack.tracking.uncertainty import factors, sd_from_covariance

_NO_HOLD = np.empty((0, N_STATES))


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
    """A frame can start the tracker: 3+ root markers and 3+ of every digit's markers."""
    if valid[list(ms.root_rows)].sum() < MIN_ROOT_MARKERS:
        return False
    return all(valid[list(ms.digit_rows(d))].sum() >= min(3, len(ms.digit_rows(d))) for d in DIGITS)


class Tracker:
    """Steps an EKF over marker frames of one subject's model.

    :meth:`step` takes one (M, 3) frame (live data; the order of the model's ``marker_set.labels``,
    M = 24 for the protocol; lab mm, NaN for missing) and returns the state, or None until a frame
    usable for initialisation arrives. :meth:`run` steps a stretch of a whole trial into a
    :class:`~core.tracking.bundles.FrameLog` (``core.tracking.api.track`` uses it).
    """

    def __init__(self, model: HandModel, rate_hz: float, options: TrackerOptions | None = None) -> None:
        self.model = model
        self.options = opts = options or TrackerOptions()
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.kin = HandKinematics(model)
        self.marker_set = ms = self.kin.marker_set
        self.n_markers = self.kin.n_markers
        self.cv = opts.process == "constant_velocity"
        bounds = state_bounds(model)  # the subject's limits where calibration learned them
        self.solver = FramewiseSolver(self.kin, *bounds)
        self.reinit_frames = max(1, int(round(opts.reinit_after_s * self.rate_hz)))
        self.filters = filter_specs(ms, opts.scheme, self.cv, self.kin.has_arch)
        self.bank = build_bank(model, opts, self.filters, self.dt, bounds)
        self.coupling = build_coupling(ms, [f.idx for f in self.filters], self.rate_hz, opts.coupling)
        lost = int(opts.lost_after_frames) if opts.gate > 0 else 0
        forget = 1.0 - 1.0 / (opts.coupling_memory_s * self.rate_hz)
        self.config = StepConfig(
            self.cv, self.dt, float(opts.gate), bool(opts.joint_limits),
            self.reinit_frames, lost, int(opts.misfit_after_frames), opts.missing == "extrapolate", False,
            forget, 0.5 * self.rate_hz, opts.coupling_min_sd_deg * DEG,
            float(np.exp(-self.dt / PACE_SHORT_S)) if opts.adaptive_noise and not self.cv else 0.0,  # random walk only
            float(np.exp(-self.dt / PACE_LONG_S)),
            PACE_OVER, PACE_MAX,
        )  # fmt: skip
        self.book = self._new_book()
        # a digit's states, re-solved when it comes back or misfits
        self._digit_states = [np.arange(N_STATES)[finger_state_slice(d)] for d in DIGITS]
        # ... and which states restart when a digit is re-solved: its own, and for the ring or little finger of a model
        # with the palm's arch the arch too (it moves both; a little finger thrown off with its arch, the arch left
        # with its covariance, crawled back over 10 frames while the finger's MCP carried its error)
        self._restart = list(self._digit_states)
        if model.arch is not None:
            for d in ("R", "L"):
                self._restart[DIGITS.index(d)] = np.r_[self._digit_states[DIGITS.index(d)], ARCH]
        # what step() logged
        self.last_log = new_log(1, self.n_markers, self.bank.sizes, len(self.coupling.filt), history=False)
        self._entry = None  # the compiled frame loop's entry point for this tracker's argument types
        self.initialised = False
        self.frame = -1
        self.init_frame = -1
        self.rejected_total = 0
        self.last_rejected = 0
        self.reinit_count = 0
        self.events: list[str] = []  # what was unusual in the last frame ("reinit:T"), for the flags column
        self.frame_events: dict[int, list[str]] = {}  # the same per frame of the last run

    def _new_book(self) -> FrameBook:
        ms, nf, n = self.marker_set, len(self.filters), self.n_markers
        width = max(len(ms.digit_rows(d)) for d in DIGITS)
        digit_rows = [list(ms.digit_rows(d)) + [-1] * (width - len(ms.digit_rows(d))) for d in DIGITS]
        return FrameBook(
            x=np.zeros(N_STATES), v=np.zeros(N_STATES), zc=np.zeros((n, 3)),
            valid=np.zeros(n, dtype=np.bool_), accepted=np.ones(n, dtype=np.bool_),
            pts=np.empty((len(self.kin.point_names), 3)), jac=np.empty((n, 3, N_STATES)),
            eval_rows=np.empty(len(self.bank.rows_flat), dtype=np.int64), fk=new_scratch(len(self.kin.arrays.parent)),
            mode=np.zeros(nf, dtype=np.int64), gates=np.zeros(nf), missing_run=np.zeros(nf, dtype=np.int64),
            coasting=np.zeros(nf, dtype=np.bool_), digit_rows=np.array(digit_rows, dtype=np.int64),
            digit_missing=np.zeros(len(DIGITS), dtype=np.int64), digit_lost=np.zeros(len(DIGITS), dtype=np.int64),
            digit_misfit_mm=misfit_distances(self.model), digit_over=np.zeros(len(DIGITS), dtype=np.int64),
            resid2=np.full(n, np.nan), nis=np.full(n, np.nan), digit_pace=np.full((len(DIGITS), 2), np.nan),
            digit_adapts=np.array([d != "T" for d in DIGITS]),  # not the thumb: see TrackerOptions.adaptive_noise
            digit_qf=np.ones(len(DIGITS)), q_scratch=np.empty(self.bank.qd.shape[1]),
            target=np.full(N_STATES, np.nan), prev=np.zeros((2, N_STATES)), prior_x=np.zeros(N_STATES),
            prior_v=np.zeros(N_STATES), prior_p=np.zeros_like(self.bank.p3),
        )  # fmt: skip

    @property
    def x(self) -> np.ndarray:
        """The current state (29,: mm, rad); a view, updated in place by every frame."""
        return self.book.x

    # -- the frame loop -----------------------------------------------------------------
    def log(self, n_frames: int, history: bool = False) -> FrameLog:
        """An empty log for :meth:`run` over ``n_frames`` (with the smoother's history if asked)."""
        return new_log(n_frames, self.n_markers, self.bank.sizes, len(self.coupling.filt), history)

    def run(self, points: np.ndarray, log: FrameLog, start: int = 0, stop: int | None = None, held=None) -> None:
        """Frames ``start:stop`` of ``points`` (T, M, 3) into ``log`` (rows at the same index).

        ``held`` (T, 29), optional: states to hold at the given values (NaN = free); a filter all of
        whose states are held is skipped. The cascaded smoother uses it. Keeps the smoother's history
        when ``log`` has it. Reinitialisations are listed in :attr:`frame_events`.
        """
        stop = len(points) if stop is None else stop
        points = np.ascontiguousarray(points, dtype=np.float64)
        held = _NO_HOLD if held is None else np.ascontiguousarray(held, dtype=np.float64)
        if self.config.history != bool(len(log.kind)):
            self.config = self.config._replace(history=bool(len(log.kind)))
        t = start
        while t < stop:
            if not self.initialised:
                self._try_initialise(points[t], log, t, self.frame + 1 + t - start)
                t += 1
                continue
            t_next = self._kernel(points, held, t, stop, False, log)
            if t_next < stop:  # this frame needs a plan: Python decides, the same step runs it
                self._plan(t_next, held[t_next] if len(held) else None, log)
                self._kernel(points, held, t_next, t_next + 1, True, log)
                t_next += 1
            t = t_next
        n = stop - start
        self.frame += n
        if n:
            self.last_rejected = int(log.rejected[stop - 1])
            self.rejected_total += int(log.rejected[start:stop].sum())

    def _kernel(self, points, held, start: int, stop: int, planned: bool, log: FrameLog) -> int:
        """``kernels.run`` on this tracker's bundles. After the first call, its compiled entry point for
        these argument types is called directly: the types never change for a tracker (C-contiguous
        float64 frames, the same bundles), and resolving them again costs 9 of a live frame's ~25 us."""
        args = (points, held, int(start), int(stop), planned, self.kin.arrays, self.bank, self.book)
        args += (self.coupling, self.config, log)
        if self._entry is not None:
            return self._entry(*args)
        t = kernels.run(*args)
        compiled = kernels.run.overloads.get(tuple(numba.typeof(a) for a in args))
        self._entry = compiled.entry_point if compiled is not None else kernels.run
        return t

    def step(self, z: np.ndarray, fixed: np.ndarray | None = None) -> np.ndarray | None:
        """Process one frame; returns the state (29,: mm, rad) or None before initialisation.

        ``fixed`` (29,), optional: states to hold at the given values this frame (NaN = free).
        """
        z = np.ascontiguousarray(z, dtype=np.float64)[None]
        self.frame_events = {}
        self.run(z, self.last_log, held=None if fixed is None else np.asarray(fixed, dtype=np.float64)[None])
        self.events = self.frame_events.get(0, [])
        return self.book.x.copy() if self.initialised else None

    # -- what Python decides -----------------------------------------------------------
    def _try_initialise(self, z: np.ndarray, log: FrameLog, t: int, frame: int) -> None:
        """Root from its markers (the geometric rigid fit), then every angle by frame-wise least squares."""
        valid = np.isfinite(z).all(axis=1)
        if len(log.kind):
            log.kind[t] = 0
        if not usable_for_init(valid, self.marker_set):
            return
        zc = np.where(valid[:, None], z, 0.0)
        q, _ = self.solver.solve(root_from_markers(self.kin, zc, valid), zc, valid, iterations=60)
        b = self.book
        b.x[:] = q
        b.v[:] = 0.0
        self.bank.p3[:] = self.bank.p0
        for arr in (b.missing_run, b.digit_missing, b.digit_lost, b.digit_over):
            arr[:] = 0
        b.coasting[:] = False
        b.prev[:] = q
        b.valid[:] = valid
        b.accepted[:] = True
        self.initialised = True
        self.init_frame = frame
        log.states[t] = q
        log.rejected[t] = 0
        log.gated[t] = False
        kernels.log_sd(self.bank, b, N_STATES, log.sd[t])
        if len(log.kind):
            log.kind[t] = 1
            log.hist_x[t, 1] = q
            log.hist_v[t, 1] = 0.0
            kernels.pack_covariances(self.bank.p3, self.bank.sizes, log.hist_p[t, 1])

    def _plan(self, t: int, held: np.ndarray | None, log: FrameLog) -> None:
        """The plan of a frame the step could not run alone: re-solve what returns after a long absence,
        extrapolate what the paper extrapolates; ``book.mode``/``book.target`` tell the step."""
        b, cfg, events = self.book, self.config, []
        zc, valid = b.zc, b.valid
        held_mask = np.zeros(N_STATES, dtype=bool) if held is None else np.isfinite(held)
        for d in range(len(DIGITS)):
            rows = b.digit_rows[d][b.digit_rows[d] >= 0]
            if (
                valid[rows].any()
                and b.digit_missing[d] >= cfg.reinit_frames
                and not held_mask[self._digit_states[d]].all()
            ):
                # solved with the whole hand free, only its own states restarting: held by the rest of the hand, a
                # digit can be re-solved into the same wrong valley it was in (Pinky_flexion_trial0's little finger,
                # held 17 mm off its tip marker by the palm and its arch for 50 frames)
                free = self.solver.all_states[~held_mask[self.solver.all_states]]  # what the caller holds stays
                self._reinit_states(self._restart[d], self.solver.all_rows, zc, valid, log, t, free)
                events.append(f"reinit:{DIGITS[d]}")
        for k, f in enumerate(self.filters):
            if b.mode[k] == HOLD:
                continue
            present = valid[f.rows]
            if not present.any():
                continue
            if b.missing_run[k] >= cfg.reinit_frames and present.sum() >= min(3, len(f.rows)):
                self._reinit_states(f.idx, f.rows, zc, valid, log, t)
                b.mode[k] = RESET
                touched = [d for d, st in zip(DIGITS, self._digit_states) if np.isin(st, f.idx).any()]
                events += [f"reinit:{d}" for d in touched] or ["reinit:root"]
            elif cfg.extrapolate and not present.all():
                b.target[f.idx] = 2 * b.prev[0][f.idx] - b.prev[1][f.idx]  # continue the last change
                b.mode[k] = COAST
        if events:  # a digit re-solved and the filter holding it restarted: one word for it
            self.frame_events[t] = list(dict.fromkeys(events))

    def _reinit_states(self, states, rows, zc, valid, log: FrameLog, t: int, solve=None) -> None:
        """Frame-wise least squares for ``states`` on ``rows``; their rates and covariances restart. With ``solve``
        (more states, e.g. all of them) those are solved together and all take the solution, but only ``states``
        restart (a digit held in a wrong valley by the rest of the hand: the whole hand moves a little to free it)."""
        b = self.book
        fit = states if solve is None else solve
        q, _ = self.solver.solve(b.x, zc, valid, states=fit, rows=np.asarray(rows, dtype=np.int64), iterations=30)
        b.x[fit] = q[fit]
        b.v[states] = 0.0
        b.prev[0][states] = q[states]  # no rate across the jump for these: extrapolation restarts them at rest
        for k, f in enumerate(self.filters):
            local = np.flatnonzero(np.isin(f.idx, states))
            if not len(local):
                continue
            rows_p = np.r_[local, local + len(f.idx)] if self.cv else local
            p, p0 = self.bank.p3[k], self.bank.p0[k]
            p[rows_p, :] = 0.0
            p[:, rows_p] = 0.0
            p[rows_p, rows_p] = p0[rows_p, rows_p]
            if len(log.reset):
                log.reset[t, k] = True
        self.reinit_count += 1

    # -- what the last frame left ------------------------------------------------------
    def state_sd(self, raw: bool = False, degrees: bool = False) -> np.ndarray:
        """(29,) the standard deviation of every state after the last frame (mm, rad; with ``degrees`` the
        angles in degrees, as the CSVs): calibrated per joint group (``core.tracking.uncertainty``) unless
        ``raw`` or the options turn that off."""
        out = np.empty(N_STATES)
        degrees_from = 3 if degrees else N_STATES
        if not raw:
            kernels.log_sd(self.bank, self.book, degrees_from, out)
            return out
        one, zero, _, _ = factors(scheme=self.options.scheme, process=self.options.process, calibrated=False)
        bank, book = self.bank, self.book
        sd_from_covariance(bank.p3, bank.sd_filter, bank.sd_row, one, zero, one, one, bank.sd_digit, book.digit_rows,
                           book.valid, degrees_from, out)  # fmt: skip
        return out

    def gated(self) -> np.ndarray:
        """(M,) the samples of the last frame that the innovation gate rejected."""
        return self.book.valid & ~self.book.accepted
