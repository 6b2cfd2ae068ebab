"""``handtrack track``: one trial or many, from trial files to the CSVs of interfaces.md.

One trial runs in this process. Several run on a process pool, one worker per core (``jobs``):
each worker runs exactly what a single ``handtrack track`` runs, so the files are the same as
tracking the trials one at a time. Workers are forked, so that a worker starts in milliseconds
instead of re-importing numba: from this process when it runs no other thread (the command line),
else from a fork server that has imported HandTrack and loaded its kernels once (the app: no GUI
threads or locks inherited).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from handtrack.io import read_trial
from handtrack.io.results import write_angles_csv, write_positions_csv, write_sd_csv
from handtrack.model.params import HandModel
from handtrack.tracking.api import track
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.stream import track_file

PRELOAD = ["handtrack.tracking.warm"]  # imported once by the fork server: HandTrack, its kernels loaded


@dataclass(frozen=True)
class TrackJob:
    """One trial and where its outputs go."""

    trial: str
    angles: str
    positions: str | None = None
    sd: str | None = None
    mot: str | None = None
    smooth: bool = False
    rate_hz: float | None = None


def jobs_for(trials: list[str], output: str, positions=None, sd=None, mot=None, smooth=False, rate_hz=None):
    """The jobs of a ``track`` command. One trial: the paths as given. Several: ``output`` (and
    ``positions``, ``sd``, ``mot`` when given) are folders, created if needed, and each trial writes
    ``<stem>_angles.csv``, ``<stem>_positions.csv``, ``<stem>_sd.csv``, ``<stem>.mot`` there."""
    if len(trials) == 1:
        return [TrackJob(trials[0], output, positions, sd, mot, smooth, rate_hz)]
    stems = [Path(t).stem for t in trials]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise ValueError(f"several trials are named {', '.join(twice)}: their outputs would overwrite each other")
    for folder in (output, positions, sd, mot):
        if folder is not None:
            if Path(folder).exists() and not Path(folder).is_dir():
                raise ValueError(f"{folder}: with several trials, -o/--positions/--sd/--mot name folders")
            Path(folder).mkdir(parents=True, exist_ok=True)

    def at(folder, stem, name):
        return None if folder is None else str(Path(folder) / f"{stem}{name}")

    return [
        TrackJob(t, at(output, s, "_angles.csv"), at(positions, s, "_positions.csv"), at(sd, s, "_sd.csv"),
                 at(mot, s, ".mot"), smooth, rate_hz)
        for t, s in zip(trials, stems)
    ]  # fmt: skip


def track_to_files(model: HandModel, job: TrackJob, options: TrackerOptions, label_map: dict) -> list[str]:
    """Track one trial into its files; the lines to print (notices, then the summary)."""
    if not job.smooth:  # forward only: stream frames and rows (bounded memory for any length)
        summary = track_file(
            model, job.trial, job.angles, job.positions, options, label_map, job.rate_hz, sd_csv=job.sd
        )
        _write_mot(job)
        return [f"notice: {n}" for n in summary.notices] + [summary.text()]
    data = read_trial(job.trial, rate_hz=job.rate_hz).select(model.marker_set.labels, label_map=label_map)
    result = track(model, data, options, smooth=True)
    write_angles_csv(
        job.angles, result.states, result.rate_hz, result.n_missing, result.first_frame, result.fit_rms_mm,
        result.flags, model.arch_ratio,
    )  # fmt: skip
    if job.positions:
        write_positions_csv(job.positions, result.positions(model), result.rate_hz, result.first_frame)
    if job.sd:  # the smoother's SDs
        write_sd_csv(job.sd, result.sd, result.rate_hz, result.first_frame, model.arch_ratio)
    _write_mot(job)
    return [f"notice: {n}" for n in data.notices] + [result.summary()]


def _write_mot(job: TrackJob) -> None:
    if job.mot:
        from handtrack.io.mot import angles_csv_to_mot

        angles_csv_to_mot(job.angles, job.mot, Path(job.trial).stem)


def _worker(model: dict, job: TrackJob, options: TrackerOptions, label_map: dict) -> tuple[bool, list[str]]:
    try:
        return True, track_to_files(HandModel.from_dict(model), job, options, label_map)
    except (ValueError, OSError) as exc:  # a bad trial: its one line; the others go on
        msg = " ".join(str(exc).split())
        return False, [msg if Path(job.trial).name in msg else f"{job.trial}: {msg}"]


def _threads() -> int:
    """This process's threads, native ones included where the system lists them (Linux): Qt's and LSL's threads
    are not Python's, and ``threading`` does not see them."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


def pool_context():
    """Fork from here if this process runs one thread, else from a fork server (``PRELOAD``). Counting only
    Python's threads, the app (a QThread) forked its batch pool with Qt's and an LSL inlet's threads alive, and a
    child crashed collecting the inlet it inherited (a segmentation fault; the batch then never finished)."""
    if _threads() == 1:
        return mp.get_context("fork")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def track_many(
    model: HandModel, jobs: list[TrackJob], options: TrackerOptions, label_map: dict, workers: int | None = None
) -> Iterator[tuple[TrackJob, bool, list[str]]]:
    """Run the jobs on ``workers`` processes (default: one per core); (job, ok, lines) in the jobs' order."""
    n = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    ctx = pool_context()
    if ctx.get_start_method() == "fork":  # the workers inherit the kernels loaded here, once
        from handtrack.tracking import warm  # noqa: F401
    with ProcessPoolExecutor(n, mp_context=ctx) as pool:
        futures = [pool.submit(_worker, model.to_dict(), job, options, label_map) for job in jobs]
        for job, future in zip(jobs, futures):
            ok, lines = future.result()
            yield job, ok, lines
