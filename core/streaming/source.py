"""A marker stream read in its own thread: states, gaps, loss and reconnection, consumers.

The source owns its thread. Every chunk that arrives is handed, in that thread, to each
consumer (the recorder, the live tracker) and kept in a ring buffer that a GUI can poll on a
timer. What happens to the stream (connected, a gap, lost, back, failed) goes to an event
queue as plain text that the caller shows to the operator.

Run states: idle -> connecting -> running <-> lost -> stopped | ended | failed.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handtrack.io.markerdata import TrialFormatError
from handtrack.streaming.channels import MarkerLayout
from handtrack.streaming.lsl import LostError, MarkerInlet, StreamSummary, find_marker_streams
from handtrack.streaming.ring import RingBuffer

Consumer = Callable[[np.ndarray, np.ndarray], None]  # (timestamps (k,), points (k, markers, 3) mm)


@dataclass(frozen=True)
class StreamEvent:
    """Something the operator should know; ``kind``: connected, gap, nan, lost, back, failed or ended."""

    kind: str
    message: str
    at_sample: int


class MarkerSource:
    """Read one LSL marker stream until :meth:`stop`.

    Parameters
    ----------
    summary : the stream (from :func:`find_marker_streams`).
    consumers : called with every chunk, in the reader thread, in order.
    ended_after_s : with no sample for this long the stream counts as lost even if the connection
        survives (a closed connection counts at once).
    give_up_s : with no sample for this long the reader stops (state ``ended``); None waits forever.
    ring_s : seconds of samples kept for display.
    poll_s : 0 (default) wakes up for every sample, for the lowest latency; a display that only
        redraws every 30 ms reads in batches every ``poll_s`` instead, and costs far less CPU.
    """

    def __init__(
        self,
        summary: StreamSummary,
        consumers: list[Consumer] | None = None,
        ended_after_s: float = 2.0,
        give_up_s: float | None = None,
        ring_s: float = 30.0,
        poll_s: float = 0.0,
    ) -> None:
        self.summary = summary
        self.consumers = list(consumers or [])
        self.ended_after_s = ended_after_s
        self.give_up_s = give_up_s
        self.poll_s = poll_s
        self.events: queue.Queue[StreamEvent] = queue.Queue()
        self.state = "idle"
        self.received = 0
        self.gaps = 0
        self.gap_samples = 0
        self.error: str | None = None
        self.exception: BaseException | None = None  # what made a consumer fail (a full disk, ...)
        self.layout: MarkerLayout | None = None
        self._ring_s = ring_s
        self.ring: RingBuffer | None = None  # rows: timestamp, then x, y, z per marker
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_ts: float | None = None
        self.nan_check_s = 2.0
        self._consumers_lock = threading.Lock()

    # -- control -------------------------------------------------------------------
    def open(self, wait_s: float = 3.0) -> MarkerLayout:
        """Connect now (in the caller's thread) so that layout errors reach the caller; return the layout."""
        self.state = "connecting"
        try:
            self._inlet = MarkerInlet(self.summary, wait_s)
        except TrialFormatError as exc:
            self.state = "failed"
            self.error = str(exc)
            raise
        self.layout = self._inlet.layout
        n_m = len(self.layout.labels)
        self.seen = np.zeros(n_m, dtype=bool)
        self._nan_checked = False
        rate = self.summary.rate_hz if self.summary.rate_hz > 0 else 100.0
        self.ring = RingBuffer(max(64, int(self._ring_s * rate)), 1 + 3 * n_m)
        return self.layout

    def start(self) -> None:
        """Start the data and the reader thread (after :meth:`open` and adding consumers)."""
        if self.layout is None:
            self.open()
        self._inlet.open()
        self.state = "running"
        self._post("connected", f"connected to {self.summary.text()}")
        self._thread = threading.Thread(target=self._run, name=f"lsl-{self.summary.name}", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        if self.state not in ("failed", "ended"):
            self.state = "stopped"

    def add_consumer(self, consumer: Consumer) -> None:
        """Hand every later chunk to ``consumer`` too (safe while running)."""
        with self._consumers_lock:
            self.consumers.append(consumer)

    def remove_consumer(self, consumer: Consumer) -> None:
        """Stop handing chunks to ``consumer``; when this returns it is not being called."""
        with self._consumers_lock:
            if consumer in self.consumers:
                self.consumers.remove(consumer)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the reader to end (stream gone for ``give_up_s``, or stopped); True if it ended."""
        if self._thread is not None:
            self._thread.join(timeout_s)
        return not self.alive

    def drain_events(self) -> list[StreamEvent]:
        out = []
        while True:
            try:
                out.append(self.events.get_nowait())
            except queue.Empty:
                return out

    # -- the reader thread -------------------------------------------------------------
    def _post(self, kind: str, message: str) -> None:
        self.events.put(StreamEvent(kind, message, self.received))

    def _run(self) -> None:
        last_data = time.monotonic()
        try:
            while not self._stop.is_set():
                if self.state == "lost":
                    if self.give_up_s is not None and time.monotonic() - last_data > self.give_up_s:
                        self._post("ended", f"no sample from {self.summary.name!r} for {self.give_up_s:g} s: stopped")
                        self.state = "ended"
                        break
                    if self._reconnect():
                        last_data = time.monotonic()
                    continue
                try:
                    if self.poll_s > 0:
                        self._stop.wait(self.poll_s)
                        ts, pts = self._inlet.pull(timeout_s=0.0)
                    else:
                        ts, pts = self._inlet.pull(timeout_s=0.05)
                except LostError:
                    ts = None
                if ts is None or (len(ts) == 0 and time.monotonic() - last_data > self.ended_after_s):
                    self.state = "lost"
                    self._post(
                        "lost",
                        f"stream {self.summary.name!r} lost after {self.received} samples; everything received is "
                        "kept; waiting for it to return",
                    )
                    continue
                if len(ts) == 0:
                    continue
                last_data = time.monotonic()
                self._deliver(ts, pts)
        except Exception as exc:  # a consumer failed (disk full, ...): stop and say why
            self.state = "failed"
            self.exception = exc
            self.error = f"{type(exc).__name__}: {exc}"
            self._post("failed", f"stream {self.summary.name!r}: {self.error}")
        finally:
            try:
                self._inlet.close()
            except Exception:  # noqa: BLE001 (closing a dead inlet may fail; nothing to save)
                pass

    def _deliver(self, ts: np.ndarray, pts: np.ndarray) -> None:
        rate = self.summary.rate_hz
        if rate > 0:
            prev = self._last_ts if self._last_ts is not None else ts[0] - 1.0 / rate
            dt = np.diff(np.concatenate([[prev], ts])) * rate
            big = dt > 1.5
            if big.any():
                missed = int(np.rint(dt[big]).sum() - big.sum())
                self.gaps += int(big.sum())
                self.gap_samples += missed
                self._post("gap", f"{missed} sample(s) missing before sample {self.received + int(np.argmax(big))}")
        self._last_ts = float(ts[-1])
        self.received += len(ts)
        self._check_nan_only(pts)
        with self._consumers_lock:
            for consume in self.consumers:
                consume(ts, pts)
        rows = np.empty((len(ts), 1 + 3 * pts.shape[1]))
        rows[:, 0] = ts
        rows[:, 1:] = pts.reshape(len(ts), -1)
        self.ring.extend(rows)

    def _check_nan_only(self, pts: np.ndarray) -> None:
        """Warn once if some markers have sent nothing but NaN over the first ``nan_check_s``."""
        if self._nan_checked:
            return
        self.seen |= np.isfinite(pts).all(axis=2).any(axis=0)
        rate = self.summary.rate_hz if self.summary.rate_hz > 0 else 100.0
        if self.received >= self.nan_check_s * rate:
            self._nan_checked = True
            dead = [lab for lab, s in zip(self.layout.labels, self.seen) if not s]
            if dead:
                self._post(
                    "nan",
                    f"marker(s) {', '.join(dead)} sent only NaN in the first {self.nan_check_s:g} s "
                    "(occluded, or not tracked by the capture system)",
                )

    def _reconnect(self) -> bool:
        if self._stop.wait(0.2):
            return False
        for s in find_marker_streams(0.5, name=self.summary.name):
            try:
                inlet = MarkerInlet(s, 1.0)
            except (TrialFormatError, LostError, RuntimeError, TimeoutError):
                continue
            if inlet.layout.labels != self.layout.labels:
                self._post(
                    "failed",
                    f"a stream named {s.name!r} returned with other markers; not mixing it into this recording",
                )
                inlet.close()
                continue
            inlet.open()
            try:
                self._inlet.close()  # the old connection (stalled or broken) is not read again
            except Exception:  # noqa: BLE001 (a dead inlet may fail to close; nothing to save)
                pass
            self._inlet = inlet
            self.summary = s
            self.state = "running"
            self._post("back", f"stream {s.name!r} is back after {self.received} samples; recording resumes")
            return True
        return False
