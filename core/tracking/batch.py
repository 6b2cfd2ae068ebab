"""Track many trials at once on a process pool, with per-trial progress, a summary per trial and cancel.

Each trial is read, label-mapped and tracked in a worker process (one per core by default), so
a batch uses every core and leaves the caller's process (a GUI) free. Workers report progress
through a queue; ``should_stop()`` cancels the trials not finished yet. The results are the
same as tracking one trial at a time (the same code runs in the worker).
"""

from __future__ import annotations

import os
import queue
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtrack.io.markerdata import MarkerData
from handtrack.io.trial import TRIAL_SUFFIXES
from handtrack.model.params import HandModel
from handtrack.tracking.api import TrackingResult, track
from handtrack.tracking.files import pool_context
from handtrack.tracking.options import TrackerOptions


@dataclass(frozen=True)
class TrialSummary:
    """One row of the batch summary table."""

    path: str
    frames: int
    tracked: int
    missing_pct: float  # share of marker samples missing, %
    rejected: int  # samples the gate rejected
    median_fit_mm: float  # median over frames of fit_rms_mm
    flagged_frames: int  # frames with a reinit or misfit flag
    seconds: float
    wide_sd_pct: float = float("nan")  # share of tracked frames where any hinge's SD exceeds WIDE_SD_DEG, %

    @classmethod
    def of(cls, path: str, data: MarkerData, result: TrackingResult, seconds: float) -> TrialSummary:
        fit = result.fit_rms_mm if result.fit_rms_mm is not None else np.full(len(result.states), np.nan)
        flagged = sum(1 for f in result.flags if "reinit:" in f or "misfit:" in f)
        return cls(
            path,
            len(result.states),
            int(np.isfinite(result.states).all(axis=1).sum()),
            100.0 * float((~data.visible()).mean()),
            int(result.rejected.sum()),
            float(np.nanmedian(fit)) if np.isfinite(fit).any() else float("nan"),
            flagged,
            seconds,
            wide_share_pct(result),
        )


WIDE_SD_DEG = 5.0
HINGES = tuple(f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")) + ("T_MCP_flex", "T_IP_flex")


def wide_share_pct(result: TrackingResult) -> float:
    """% of tracked frames in which some hinge (PIP, DIP, thumb MCP and IP) has an SD over ``WIDE_SD_DEG``."""
    if result.sd is None:
        return float("nan")
    from handtrack.model.layout import STATE_INDEX

    tracked = np.isfinite(result.states).all(axis=1)
    if not tracked.any():
        return float("nan")
    sd = np.degrees(result.sd[tracked][:, [STATE_INDEX[h] for h in HINGES]])
    return 100.0 * float((sd > WIDE_SD_DEG).any(axis=1).mean())


_progress: queue.Queue | None = None
_stop = None


def _init_worker(progress, stop) -> None:
    global _progress, _stop
    _progress, _stop = progress, stop


def _track_one(k: int, path: str, model: dict, options: TrackerOptions, label_map: dict, smooth: bool):
    from handtrack.io import read_trial

    t0 = time.perf_counter()
    hand = HandModel.from_dict(model)
    data = read_trial(path).select(hand.marker_set.labels, label_map=label_map)
    every = max(1, data.n_frames // 20)

    def tick(t, _x):
        if t % every == 0 and _progress is not None:
            _progress.put((k, t / data.n_frames))

    result = track(
        hand, data, options, smooth=smooth, on_frame=tick, should_stop=lambda: _stop is not None and _stop.is_set()
    )
    summary = TrialSummary.of(path, data, result, time.perf_counter() - t0)
    return k, data, result, summary, result.positions(hand)  # positions here: the caller's thread stays free


def track_batch(
    model: HandModel,
    paths: list[str],
    options: TrackerOptions | None = None,
    label_map: dict[str, str] | None = None,
    smooth: bool = False,
    workers: int | None = None,
    on_progress: Callable[[int, float], None] | None = None,
    on_done: Callable[[int, MarkerData, TrackingResult, TrialSummary, np.ndarray], None] | None = None,
    on_failed: Callable[[int, str], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, TrackingResult]:
    """Track ``paths`` on ``workers`` processes (default: one per core); {path: result} of those that worked.

    ``on_progress(k, fraction)`` as trial ``k`` advances, ``on_done(k, data, result, summary, positions)`` and
    ``on_failed(k, message)`` when it ends; all are called in the calling thread. A trial that
    fails (a bad file) does not stop the others. ``should_stop()`` cancels what is left and
    raises InterruptedError.
    """
    options = options or TrackerOptions()
    n_workers = max(1, min(workers or os.cpu_count() or 1, len(paths)))
    ctx = pool_context()  # forked from a clean server process: no GUI threads or locks inherited
    progress, stop = ctx.Queue(), ctx.Event()
    results: dict[str, TrackingResult] = {}
    with ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_init_worker, initargs=(progress, stop)) as pool:
        todo = {
            pool.submit(_track_one, k, p, model.to_dict(), options, dict(label_map or {}), smooth): k
            for k, p in enumerate(paths)
        }
        while todo:
            done, _ = wait(todo, timeout=0.05, return_when=FIRST_COMPLETED)
            _drain(progress, on_progress)
            if should_stop is not None and should_stop():
                stop.set()
                for f in todo:
                    f.cancel()
                raise InterruptedError(f"batch cancelled with {len(results)} of {len(paths)} trials tracked")
            for f in done:
                k = todo.pop(f)
                try:
                    _, data, result, summary, positions = f.result()
                except (ValueError, OSError) as exc:  # a bad trial: say so, go on with the others
                    if on_failed is not None:
                        on_failed(k, " ".join(str(exc).split()))
                    continue
                except BrokenProcessPool:  # a worker died (killed, out of memory, crashed): its trials fail, said so
                    if on_failed is not None:
                        on_failed(k, f"{Path(paths[k]).name}: the process tracking it died before it finished")
                    continue
                results[paths[k]] = result
                if on_done is not None:
                    on_done(k, data, result, summary, positions)
        _drain(progress, on_progress)
    return results


def _drain(progress, on_progress) -> None:
    while True:
        try:
            k, frac = progress.get_nowait()
        except queue.Empty:
            return
        if on_progress is not None:
            on_progress(k, frac)


def trial_files(folder: str | Path) -> list[Path]:
    """The marker trials in ``folder`` (not HandTrack's own outputs: angle, positions and motion files)."""

    out = []
    for p in sorted(Path(folder).iterdir()):
        if not p.is_file() or p.suffix.lower() not in TRIAL_SUFFIXES:
            continue
        if p.suffix.lower() in (".csv", ".tsv"):
            with p.open(errors="replace") as fh:
                head = fh.readline()
            if head.startswith(("frame,time_s,root_tx_mm", "frame,time_s,wrist_x_mm")):
                continue
        out.append(p)
    return out
