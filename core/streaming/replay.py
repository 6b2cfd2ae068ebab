"""Replay a marker trial as a live LSL MoCap stream at its real rate (rehearsal without hardware)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from handtrack.io.markerdata import MarkerData
from handtrack.streaming.lsl import local_clock, marker_outlet


def replay(
    data: MarkerData,
    name: str,
    rate_scale: float = 1.0,
    loop: bool = False,
    stop: threading.Event | None = None,
    on_start: Callable[[float], None] | None = None,
    wait_for_consumer_s: float = 0.0,
    lateness_ms: list[float] | None = None,
) -> int:
    """Push every frame of ``data`` (NaN where missing) at ``rate_hz * rate_scale``; return frames sent.

    Sample ``i`` carries the timestamp ``t0 + i / (rate_hz * rate_scale)`` (LSL local clock), so a
    recording can be compared with the file sample for sample. ``on_start(t0)`` is called just
    before the first sample; with ``wait_for_consumer_s`` the replay first waits that long for an
    inlet to connect. ``lateness_ms``, if given, receives how late each sample left (ms after its
    timestamp): a loaded machine delays the sender too, and that counts in a receiver's latency. The outlet keeps the trial's labels, so a label map applies on the receiving side.
    """
    if rate_scale <= 0:
        raise ValueError(f"rate scale must be positive, got {rate_scale}")
    rate = data.rate_hz * rate_scale
    outlet = marker_outlet(name, data.labels, rate)
    if wait_for_consumer_s > 0 and not outlet.wait_for_consumers(wait_for_consumer_s):
        raise TimeoutError(f"no one connected to LSL stream {name!r} within {wait_for_consumer_s:g} s")
    stop = stop or threading.Event()
    flat = np.ascontiguousarray(data.points.reshape(data.n_frames, -1), dtype=np.float32)
    sent = 0
    t0 = local_clock() + 0.05
    if on_start is not None:
        on_start(t0)
    while not stop.is_set():
        for i in range(data.n_frames):
            ts = t0 + sent / rate
            ahead = ts - local_clock()
            if ahead > 0 and stop.wait(ahead):
                return sent
            outlet.push_sample(flat[i], ts)
            if lateness_ms is not None:
                lateness_ms.append((local_clock() - ts) * 1e3)
            sent += 1
        if not loop:
            break
    time.sleep(0.2)  # let the last samples leave before the outlet is destroyed
    return sent
