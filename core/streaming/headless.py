"""``handtrack live`` without the GUI: resolve a stream, track it, write CSVs, optionally record."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.io.markerdata import TrialFormatError
from core.model.params import HandModel
from core.streaming.live import LiveTracker, warm_up
from core.streaming.lsl import StreamSummary, find_marker_streams
from core.streaming.recorder import Recorder, RecordingInfo, partial_dir, recover
from core.streaming.source import MarkerSource
from core.tracking.options import TrackerOptions

END_AFTER_S = 5.0  # interfaces.md: the stream has ended when no sample came for 5 s


@dataclass(frozen=True)
class LiveSummary:
    stream: str
    samples: int
    tracked: int
    rejected: int
    gaps: int
    gap_samples: int
    latency: dict
    recording: RecordingInfo | None

    def text(self) -> str:
        lat = self.latency
        parts = [f"stream {self.stream!r}", f"samples {self.samples}", f"tracked {self.tracked}"]
        parts.append(f"rejected samples {self.rejected}")
        if self.gaps:
            parts.append(f"{self.gaps} gap(s), {self.gap_samples} sample(s) never arrived")
        if "latency_p50_ms" in lat:
            parts.append(f"latency median {lat['latency_p50_ms']:.2f} ms, p99 {lat['latency_p99_ms']:.2f} ms")
            parts.append(f"median {lat['step_median_us']:.1f} us per frame")
        if self.recording:
            parts.append(f"recorded {self.recording.samples} samples to {self.recording.c3d}")
        return ", ".join(parts)


def choose_stream(name: str | None, wait_s: float) -> StreamSummary:
    """The stream called ``name``, or the first MoCap stream; waits up to ``wait_s``."""
    deadline = time.monotonic() + wait_s
    while True:
        found = find_marker_streams(min(1.0, wait_s), name=name)
        if found:
            return found[0]
        if time.monotonic() > deadline:
            what = f"named {name!r}" if name else "of type MoCap"
            raise TrialFormatError(f"no LSL marker stream {what} found within {wait_s:g} s")


def _status(live: LiveTracker, source: MarkerSource) -> dict:
    lat, _ = live.latency_ms.latest(int(5 * live.rate_hz))
    out = {
        "event": "status",
        "state": source.state,
        "samples": live.samples,
        "tracked": live.tracked,
        "rejected": live.tracker.rejected_total,
        "gap_samples": source.gap_samples,
    }
    if len(lat):
        out |= {"latency_p50_ms": float(np.median(lat)), "latency_p99_ms": float(np.percentile(lat, 99))}
    return out


def say(message: str) -> None:
    print(f"handtrack: {message}", file=sys.stderr, flush=True)


def run_live(
    model: HandModel,
    angles_csv: str | Path,
    positions_csv: str | Path | None = None,
    stream: str | None = None,
    duration_s: float | None = None,
    options: TrackerOptions | None = None,
    label_map: dict[str, str] | None = None,
    record: str | Path | None = None,
    publish: str | None = None,
    wait_s: float = 10.0,
    status: Callable[[dict], None] | None = None,
    status_every_s: float = 1.0,
) -> LiveSummary:
    """Track a live stream until ``duration_s`` has passed or it has ended; Ctrl-C also stops cleanly.

    The process runs under the normal scheduling policy even if it was started from a GUI thread
    running as SCHED_BATCH (Linux; the threads it creates inherit the policy).

    ``status(dict)``, when given, is called once when tracking starts (``event: ready``) and then
    every ``status_every_s`` with counts and the latency over the last 5 s (``event: status``).
    """
    if hasattr(os, "SCHED_BATCH") and os.sched_getscheduler(0) == os.SCHED_BATCH:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    if record is not None and partial_dir(record).exists():
        info = recover(partial_dir(record), record)
        say(f"recovered an unfinished recording: {info.samples} samples -> {info.c3d}")
    summary = choose_stream(stream, wait_s)
    warm_up(model, summary.rate_hz if summary.rate_hz > 0 else 100.0, options)
    source = MarkerSource(summary, ended_after_s=2.0, give_up_s=END_AFTER_S)
    layout = source.open()
    live = LiveTracker(
        model,
        layout.labels,
        summary.rate_hz,
        options,
        label_map,
        angles_csv,
        positions_csv,
        publish,
        source=f"LSL stream {summary.name!r}",
    )
    recorder = None
    if record is not None:
        recorder = Recorder(
            record, layout.labels, summary.rate_hz, {"name": summary.name, "source_id": summary.source_id}
        )
        source.consumers.append(recorder.append)
    source.consumers.append(live)
    source.start()
    if status is not None:
        status({"event": "ready", "stream": summary.name, "rate_hz": summary.rate_hz, "publish": publish})
    next_status = time.monotonic() + status_every_s
    ok = False
    try:
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while source.alive and (t_end is None or time.monotonic() < t_end):
            source.wait(0.1)
            for ev in source.drain_events():
                say(ev.message)
            if status is not None and time.monotonic() >= next_status:
                next_status += status_every_s
                status(_status(live, source))
        source.stop()
        for ev in source.drain_events():
            say(ev.message)
        if source.state == "failed":
            raise TrialFormatError(source.error or "the stream failed")
        ok = live.tracker.init_frame >= 0
        if not ok:
            raise TrialFormatError(
                f"LSL stream {summary.name!r}: no sample had the markers needed to start tracking "
                f"({live.samples} samples received)"
            )
    except KeyboardInterrupt:
        source.stop()
        ok = live.tracker.init_frame >= 0
        say("stopped by the operator")
    finally:
        source.stop()
        live.close(complete=ok)
        if not ok:
            for w in (live.angles, live.positions):
                if w is not None and w.partial.exists():
                    w.partial.unlink()
        rec_info = recorder.finish() if recorder is not None else None
    return LiveSummary(
        summary.name,
        live.samples,
        live.tracked,
        live.tracker.rejected_total,
        source.gaps,
        source.gap_samples,
        live.latency_summary(),
        rec_info,
    )
