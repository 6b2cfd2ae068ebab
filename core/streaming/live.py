"""Track a live marker stream: step the EKF on every sample, write rows, publish, measure latency.

:class:`LiveTracker` is a consumer of :class:`core.streaming.source.MarkerSource`: it runs in the
reader thread, so an estimate exists as soon as its sample has been pulled. Latency is the LSL
local clock after the estimate minus the (clock-corrected) sample timestamp, i.e. transport plus
queueing plus the filter step.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

import numpy as np

from handtrack.geometry.handedness import CalibrationError
from handtrack.io.markerdata import MarkerData
from handtrack.io.results import QUALITY_COLUMNS, sd_columns
from handtrack.io.unfinished import PARTIAL, hold
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import ARCH, N_PAPER_STATES, N_STATES, angle_columns, position_columns
from handtrack.model.params import HandModel
from handtrack.streaming.channels import protocol_index
from handtrack.streaming.lsl import angles_outlet, local_clock
from handtrack.streaming.ring import RingBuffer
from handtrack.tracking.api import check_model_fits_trial
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.sink import RowSink
from handtrack.tracking.tracker import Tracker

_N_LINEAR = 3  # root_tx..tz stay mm; the other states go out in degrees
HAND_CHECK_S = 2.0  # the hand check of a live stream looks at its first 2 s ...
HAND_CHECK_MAX_S = 10.0  # ... or, while no fingertip is seen with its MCP marker, up to 10 s


def warm_up(model: HandModel, rate_hz: float, options: TrackerOptions | None = None) -> None:
    """Run a throw-away tracker on synthetic frames so that compiled kernels are loaded before data comes."""
    kin = HandKinematics(model)
    z = kin.points(np.zeros(N_STATES))[: kin.n_markers]
    tracker = Tracker(model, rate_hz, options)
    gap = z.copy()
    gap[-1] = np.nan
    for frame in (z, z, gap, z):
        tracker.step(frame)


class RowWriter:
    """CSV rows written as they come to ``<path>.partial``, renamed to ``path`` by :meth:`close`.

    A process that dies leaves only the ``.partial`` file, which never looks complete; an existing
    ``.partial`` (a killed run's rows) is never opened for writing: recover it first
    (:func:`core.io.unfinished.recover_partial_rows`). The rows come formatted (``tracking.sink``).
    """

    def __init__(self, path: str | Path, columns: tuple[str, ...]) -> None:
        self.path = Path(path)
        self.partial = self.path.with_name(self.path.name + PARTIAL)
        self._fh = self.partial.open("x")  # exclusive: FileExistsError rather than truncating a killed run's rows
        hold(self._fh)  # while this run writes it, no recovery (another window on the session) moves it away
        self._fh.write(",".join(columns) + "\n")
        self.rows = 0
        self._flushed = 0.0

    def write(self, text: str) -> None:
        self._fh.write(text)
        self.rows += text.count("\n")

    def flush(self, every_s: float = 0.1) -> None:
        """Hand buffered rows to the OS, at most every ``every_s`` (one write call per sample is wasted CPU)."""
        now = time.monotonic()
        if now - self._flushed >= every_s:
            self._fh.flush()
            self._flushed = now

    def close(self, complete: bool = True) -> None:
        """Flush and sync; with ``complete`` rename to the final name, else leave the ``.partial`` for recovery.

        An incomplete close never raises (a full disk may refuse the last buffered rows; the
        whole rows already written stay, and recovery drops a torn last line).
        """
        if self._fh.closed:
            return
        if not complete:
            with contextlib.suppress(OSError):
                self._fh.flush()
                os.fsync(self._fh.fileno())
            with contextlib.suppress(OSError):
                self._fh.close()
            return
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        os.replace(self.partial, self.path)


class LiveTracker:
    """Consumer that tracks each sample of a stream whose markers are ``stream_labels``.

    Parameters
    ----------
    model, options : as for :class:`core.tracking.tracker.Tracker`.
    stream_labels : marker labels in stream order; ``label_map`` renames them to the protocol.
    rate_hz : the stream's nominal rate.
    angles_csv, positions_csv : written row by row when given.
    publish : name of a JointAngles LSL outlet to publish on (None: no outlet).
    display_s : seconds of estimates kept in :attr:`display` for plots.
    """

    def __init__(
        self,
        model: HandModel,
        stream_labels: tuple[str, ...],
        rate_hz: float,
        options: TrackerOptions | None = None,
        label_map: dict[str, str] | None = None,
        angles_csv: str | Path | None = None,
        positions_csv: str | Path | None = None,
        publish: str | None = None,
        display_s: float = 20.0,
        source: str = "stream",
        sd_csv: str | Path | None = None,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"{source}: the stream has no nominal rate; the filter needs one")
        self.labels = model.marker_set.labels
        n_markers = self.n_markers = len(self.labels)
        self.index = protocol_index(tuple(stream_labels), self.labels, label_map or {}, source)
        self.rate_hz = float(rate_hz)
        self.tracker = Tracker(model, rate_hz, options)
        arch = model.arch is not None
        self._arch_ratio = model.arch_ratio
        self.angles = RowWriter(angles_csv, angle_columns(arch) + QUALITY_COLUMNS) if angles_csv else None
        self.sd = RowWriter(sd_csv, sd_columns(arch)) if sd_csv else None
        self.positions = RowWriter(positions_csv, position_columns(arch)) if positions_csv else None
        self.sink = RowSink(model, rate_hz, self.angles, self.positions, self.sd)
        self.outlet = angles_outlet(publish, angle_columns(arch)[2:], rate_hz) if publish else None
        # display rows: time_s, 29 states (deg/mm), then one visibility flag per marker (24 for the protocol)
        self.display = RingBuffer(max(64, int(display_s * rate_hz)), 1 + N_STATES + n_markers)
        cap = 1 << 20
        self.latency_ms = RingBuffer(cap, 1)
        self.step_us = RingBuffer(cap, 1)
        self._nan_frame = np.full((n_markers, 3), np.nan)
        self.t0: float | None = None
        self._last_frame = -1
        self.samples = 0
        self.tracked = 0
        self.skipped_frames = 0
        self.model = model
        self.failure: str | None = None  # why tracking stopped (the stream is not this model's hand)
        self._hand_frames: list[np.ndarray] | None = []  # the first seconds, for the hand check; None: done
        self._source = source

    def _check_hand(self, pts: np.ndarray) -> None:
        """Once ``HAND_CHECK_S`` of frames are in: the check ``track`` makes (fingers flex palmar for this
        model's hand). A stream of the other hand stops tracking; a hand not yet in view is checked later,
        until ``HAND_CHECK_MAX_S``."""
        self._hand_frames.append(pts)
        n = sum(len(b) for b in self._hand_frames)
        if n < HAND_CHECK_S * self.rate_hz:
            return
        frames = np.concatenate(self._hand_frames)
        try:
            check_model_fits_trial(self.model, MarkerData(self.labels, self.rate_hz, frames, self._source))
        except CalibrationError as exc:
            if "another hand" in str(exc):
                self.failure = str(exc)
            elif n < HAND_CHECK_MAX_S * self.rate_hz:
                return  # no fingertip with its MCP marker yet: keep looking
        self._hand_frames = None

    def __call__(self, timestamps: np.ndarray, points: np.ndarray) -> None:
        if self.failure is not None:
            return  # the stream is not this model's hand: nothing more is tracked or written
        pts = points[:, self.index]
        if self._hand_frames is not None:
            self._check_hand(pts)
            if self.failure is not None:
                return
        k = len(timestamps)
        lat = np.empty(k)
        us = np.empty(k)
        disp = np.full((k, 1 + N_STATES + self.n_markers), np.nan)
        nan_frame = self._nan_frame
        for i in range(k):
            ts = float(timestamps[i])
            if self.t0 is None:
                self.t0 = ts
            frame = int(round((ts - self.t0) * self.rate_hz))
            missed = frame - self._last_frame - 1
            for _ in range(min(max(missed, 0), self.tracker.reinit_frames + 1)):
                self.tracker.step(nan_frame)  # keep the filter's clock: uncertainty grows over a gap
            self.skipped_frames += max(missed, 0)
            self._last_frame = max(frame, self._last_frame + 1)
            frame = self._last_frame
            z = pts[i]
            c0 = time.perf_counter()
            x = self.tracker.step(z)
            us[i] = (time.perf_counter() - c0) * 1e6
            visible = np.isfinite(z).all(axis=1)
            n_missing = int(self.n_markers - visible.sum())
            time_s = frame / self.rate_hz
            out = None
            if x is not None:
                out = x.copy()
                out[_N_LINEAR:] = np.degrees(out[_N_LINEAR:])
                self.tracked += 1
                if self.outlet is not None:
                    sample = np.r_[out[:N_PAPER_STATES], n_missing]  # the CSV's columns after time_s
                    if self._arch_ratio is not None:
                        sample = np.r_[sample, self._arch_ratio * out[ARCH], out[ARCH]]
                    self.outlet.push_sample(sample.astype(np.float32), ts)
            lat[i] = (local_clock() - ts) * 1e3
            self.sink.write(frame, self.tracker.last_log, z[None], {0: self.tracker.events})
            disp[i, 0] = time_s
            if out is not None:
                disp[i, 1 : 1 + N_STATES] = out
            disp[i, 1 + N_STATES :] = visible
        self.samples += k
        self.display.extend(disp)
        self.latency_ms.extend(lat[:, None])
        self.step_us.extend(us[:, None])
        for w in (self.angles, self.positions, self.sd):
            if w is not None:
                w.flush()

    def latency_summary(self) -> dict[str, float]:
        lat, _ = self.latency_ms.latest()
        us, _ = self.step_us.latest()
        if len(lat) == 0:
            return {"samples": 0}
        return {
            "samples": float(self.samples),
            "latency_p50_ms": float(np.percentile(lat, 50)),
            "latency_p99_ms": float(np.percentile(lat, 99)),
            "latency_max_ms": float(lat.max()),
            "step_median_us": float(np.median(us)),
        }

    def close(self, complete: bool = True) -> None:
        for w in (self.angles, self.positions, self.sd):
            if w is not None:
                w.close(complete)
        self.outlet = None
