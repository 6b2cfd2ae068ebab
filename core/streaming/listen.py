"""Listen to a numeric LSL stream (e.g. our JointAngles output) into a ring buffer, in its own thread."""

from __future__ import annotations

import threading

import numpy as np

from handtrack.streaming.lsl import LostError, open_values_inlet
from handtrack.streaming.ring import RingBuffer


class StreamListener:
    """Rows ``[timestamp, values...]`` of the stream called ``name`` (of ``stream_type``), newest last."""

    def __init__(
        self, name: str, stream_type: str, seconds: float = 20.0, wait_s: float = 5.0, poll_s: float = 0.03
    ) -> None:
        self.poll_s = poll_s  # read in batches: a display needs no per-sample wake-ups
        self._inlet, self.channels, rate = open_values_inlet(name, stream_type, wait_s)
        self.ring = RingBuffer(max(64, int(seconds * (rate if rate > 0 else 100.0))), 1 + self.channels)
        self.lost = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"listen-{name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._stop.wait(self.poll_s):
                return
            try:
                samples, ts = self._inlet.pull_chunk(timeout=0.0, max_samples=8192, min_samples=1, as_numpy=True)
            except LostError:
                self.lost = True
                return
            if samples is not None and len(ts):
                rows = np.empty((len(ts), 1 + self.channels))
                rows[:, 0] = ts
                rows[:, 1:] = samples
                self.ring.extend(rows)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
