"""``handtrack live`` without the GUI: resolve a stream, track it, write CSVs, optionally record."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtrack.geometry.handedness import CalibrationError
from handtrack.io.markerdata import TrialFormatError
from handtrack.io.unfinished import PARTIAL, DiskFullError, OutputExistsError, is_disk_full, refuse_existing
from handtrack.model.params import HandModel
from handtrack.streaming.live import LiveTracker, warm_up
from handtrack.streaming.lsl import StreamSummary, find_marker_streams
from handtrack.streaming.recorder import Recorder, RecordingInfo, partial_dir, recover_recording, recover_rows
from handtrack.streaming.source import MarkerSource
from handtrack.tracking.options import TrackerOptions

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


@dataclass(frozen=True)
class LiveJob:
    """What ``handtrack live`` is asked to do: where to write, which stream, for how long, how to track."""

    angles_csv: str | Path
    positions_csv: str | Path | None = None
    stream: str | None = None  # a name or source id; None: the only marker stream there is
    duration_s: float | None = None  # None: until the stream ends
    options: TrackerOptions | None = None
    label_map: dict[str, str] | None = None
    record: str | Path | None = None  # a C3D of the raw stream
    publish: str | None = None  # an LSL outlet of the joint angles
    wait_s: float = 10.0  # for the stream to appear
    status_every_s: float = 1.0
    overwrite: bool = False
    sd_csv: str | Path | None = None

    @property
    def outputs(self) -> list[Path]:
        return [Path(p) for p in (self.angles_csv, self.positions_csv, self.sd_csv, self.record) if p is not None]


def run_live(model: HandModel, job: LiveJob, status: Callable[[dict], None] | None = None) -> LiveSummary:
    """Track a live stream until ``job.duration_s`` has passed or it has ended; Ctrl-C also stops cleanly.

    The process runs under the normal scheduling policy even if it was started from a GUI thread
    running as SCHED_BATCH (Linux; the threads it creates inherit the policy).

    ``status(dict)``, when given, is called once when tracking starts (``event: ready``) and then
    every ``job.status_every_s`` with counts and the latency over the last 5 s (``event: status``).

    Nothing already on disk is lost: a killed run's rows (``*.partial``) and recording
    (``*.recording/``) at these paths are first recovered to ``*.recovered-<time>.*`` names, and an
    existing output is refused unless ``job.overwrite``. If a write fails (a full disk) the run stops
    and says in one line where every sample written so far is kept.
    """
    if hasattr(os, "SCHED_BATCH") and os.sched_getscheduler(0) == os.SCHED_BATCH:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    for line in recover_before_run(job.outputs, job.record):
        say(line)
    refuse_existing(job.outputs, job.overwrite)
    summary = choose_stream(job.stream, job.wait_s)
    warm_up(model, summary.rate_hz if summary.rate_hz > 0 else 100.0, job.options)
    source = MarkerSource(summary, ended_after_s=2.0, give_up_s=END_AFTER_S)
    live, recorder = _start(model, job, summary, source)
    if status is not None:
        used = (job.options or TrackerOptions()).to_dict()  # what this tracker runs with, for the caller to check
        status(
            {"event": "ready", "stream": summary.name, "rate_hz": summary.rate_hz, "publish": job.publish}
            | {"options": used}
        )
    ok = False
    try:
        _follow(live, source, job, status)
        if source.state == "failed":
            raise _failure(source, live, recorder)
        if live.failure is not None:
            raise CalibrationError(f"{live.failure}; stopped after {live.samples} samples")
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
        rec_info = _close_outputs(live, recorder, ok, failed=source.state == "failed")
    counts = (live.samples, live.tracked, live.tracker.rejected_total, source.gaps, source.gap_samples)
    return LiveSummary(summary.name, *counts, live.latency_summary(), rec_info)


def _start(model: HandModel, job: LiveJob, summary: StreamSummary, source: MarkerSource):
    """Open the stream, the tracker with its CSVs and the recorder; start the source's thread."""
    layout = source.open()
    live = LiveTracker(
        model,
        layout.labels,
        summary.rate_hz,
        job.options,
        job.label_map,
        job.angles_csv,
        job.positions_csv,
        job.publish,
        source=f"LSL stream {summary.name!r}",
        sd_csv=job.sd_csv,
    )
    recorder = None
    if job.record is not None:
        meta = {"name": summary.name, "source_id": summary.source_id}
        recorder = Recorder(job.record, layout.labels, summary.rate_hz, meta)
        source.consumers.append(recorder.append)
    source.consumers.append(live)
    source.start()
    return live, recorder


def _follow(live: LiveTracker, source: MarkerSource, job: LiveJob, status) -> None:
    """Until the stream ends, fails or the duration is up: relay the source's events and the status."""
    next_status = time.monotonic() + job.status_every_s
    t_end = None if job.duration_s is None else time.monotonic() + job.duration_s
    while source.alive and live.failure is None and (t_end is None or time.monotonic() < t_end):
        source.wait(0.1)
        for ev in source.drain_events():
            say(ev.message)
        if status is not None and time.monotonic() >= next_status:
            next_status += job.status_every_s
            status(_status(live, source))
    source.stop()
    for ev in source.drain_events():
        say(ev.message)


def recover_before_run(outputs: list[Path], record: str | Path | None) -> list[str]:
    """Recover what a killed run left at these output paths (never overwritten); a line for each."""
    lines = []
    if record is not None and partial_dir(record).exists():
        lines.append(recover_recording(partial_dir(record)))
    for out in outputs:
        partial = out.with_name(out.name + PARTIAL)
        if partial.exists():
            lines.append(recover_rows(partial))
    if record is not None and partial_dir(record).exists():  # recovery failed: the folder stays as it is
        raise OutputExistsError(f"{partial_dir(record)} holds an unfinished recording that could not be recovered")
    return lines


def _kept(live: LiveTracker, recorder: Recorder | None) -> str:
    """Where a failed run's data is, for the operator."""
    where = []
    if recorder is not None and recorder.samples:
        where.append(f"{recorder.samples} recorded samples in {recorder.dir}")
    rows = [w for w in (live.angles, live.positions, live.sd) if w is not None and w.rows]
    where += [f"{w.rows} rows in {w.partial}" for w in rows]
    if not where:
        return "nothing had been written yet"
    return "kept: " + ", ".join(where) + " (turned into files by the next run to these paths or by opening the session)"


def _failure(source: MarkerSource, live: LiveTracker, recorder: Recorder | None) -> Exception:
    if is_disk_full(source.exception):
        folder = (recorder.dir.parent if recorder is not None else live.angles.partial.parent).resolve()
        return DiskFullError(f"disk full in {folder}: stopped after {live.samples} samples; {_kept(live, recorder)}")
    return TrialFormatError(f"{source.error or 'the stream failed'}; {_kept(live, recorder)}")


def _close_outputs(live: LiveTracker, recorder: Recorder | None, ok: bool, failed: bool) -> RecordingInfo | None:
    """Finish the files of a run that ended (``ok``), or keep them for recovery (``failed``)."""
    if failed:
        live.close(complete=False)
        if recorder is not None:
            recorder.close_for_recovery()
        return None
    live.close(complete=ok)
    if not ok:  # tracking never started: the rows hold nothing but empty fields
        for w in (live.angles, live.positions, live.sd):
            if w is not None and w.partial.exists():
                w.partial.unlink()
    if recorder is None:
        return None
    try:
        return recorder.finish()
    except OSError as exc:  # e.g. no room for the C3D: the samples stay in the folder
        say(f"could not write {recorder.c3d_path} ({exc}); its {recorder.samples} samples are kept in {recorder.dir}")
        return None
