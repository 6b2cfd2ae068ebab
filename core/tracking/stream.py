"""Track a trial file without holding it: frames are read chunk by chunk and rows written as they come.

Memory stays bounded by the chunk size whatever the trial length (a 1-hour trial at 120 Hz
is 432,000 frames). Float C3D files are memory-mapped (``core.io.c3d_stream``); other
formats are read whole first (they are text files, rarely that long).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io import read_trial
from handtrack.io.c3d_stream import iter_chunks, layout
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.results import QUALITY_COLUMNS, sd_columns
from handtrack.model.layout import ROLES, angle_columns, position_columns
from handtrack.model.params import HandModel
from handtrack.tracking.api import check_model_fits_trial, summary_line
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.sink import RowSink
from handtrack.tracking.tracker import Tracker


@dataclass(frozen=True)
class StreamSummary:
    frames: int
    tracked: int
    rejected: int
    init_frame: int
    reinitialisations: int
    median_us: float
    notices: tuple[str, ...] = ()

    def text(self) -> str:
        return summary_line(
            self.frames, self.tracked, self.rejected, self.median_us, self.init_frame, self.reinitialisations
        )


def _source(path: Path, rate_hz: float | None, label_map: dict[str, str], chunk: int, labels: tuple[str, ...]):
    """(rate, first_frame, n_frames, chunk iterator factory of (k, M, 3) arrays in the order of ``labels``,
    notices for the operator)."""
    lay = layout(path) if path.suffix.lower() == ".c3d" else None
    if lay is None:
        data = read_trial(path, rate_hz=rate_hz).select(labels, label_map=label_map)
        return (
            data.rate_hz,
            data.first_frame,
            data.n_frames,
            lambda: (data.points[s : s + chunk] for s in range(0, data.n_frames, chunk)),
            data.notices,
        )
    # map labels once on an empty trial, then check every required marker appears somewhere
    probe = MarkerData(lay.labels, lay.rate_hz, np.full((1, len(lay.labels), 3), np.nan), str(path))
    mapping = {k: (k if v in ROLES else v) for k, v in label_map.items()}
    ours = {mapping.get(lab, lab): i for i, lab in enumerate(lay.labels)}
    try:
        probe.select(labels, label_map=label_map)
    except TrialFormatError as exc:
        if "missing in every frame" not in str(exc):  # the probe has no samples: only label errors count
            raise
    absent = [k for k, lab in enumerate(labels) if lab not in ours]  # a forearm/palm marker the file lacks
    notices = [f"{path}: marker {labels[k]} is not in the file; tracked without it (its role has enough markers)"
               for k in absent]  # fmt: skip
    idx = np.array([ours.get(lab, 0) for lab in labels])

    def chunks() -> Iterator[np.ndarray]:
        for block in iter_chunks(path, lay, chunk):
            out = block[:, idx]
            out[:, absent] = np.nan
            yield out

    seen = np.zeros(len(labels), dtype=bool)
    for block in chunks():
        seen |= np.isfinite(block).all(axis=2).any(axis=0)
    dead = [lab for k, (lab, s) in enumerate(zip(labels, seen)) if not s and k not in absent]
    if dead:  # the same rule as MarkerData.select, now that the samples are known
        once = np.where(np.repeat(seen[None, :, None], 3, axis=2), 0.0, np.nan)
        notices += MarkerData(labels, lay.rate_hz, once, str(path)).select(labels).notices
    return lay.rate_hz, lay.first_frame, lay.n_frames, chunks, notices


def _open_atomic(stack: ExitStack, path, columns: tuple[str, ...]):
    fh = stack.enter_context(stack.enter_context(atomic_path(path)).open("w"))
    fh.write(",".join(columns) + "\n")
    return fh


def track_file(
    model: HandModel,
    path: str | Path,
    angles_csv: str | Path,
    positions_csv: str | Path | None = None,
    options: TrackerOptions | None = None,
    label_map: dict[str, str] | None = None,
    rate_hz: float | None = None,
    chunk: int = 4096,
    sd_csv: str | Path | None = None,
) -> StreamSummary:
    """Track ``path`` chunk by chunk and write the CSVs of interfaces.md as rows arrive (atomically: on any
    error no output file is left under its name). ``sd_csv``: the SD of every angle, same rows."""
    path = Path(path)
    labels = model.marker_set.labels
    rate, first, n_frames, chunks, notices = _source(path, rate_hz, label_map or {}, chunk, labels)
    head = next(iter(chunks()))[: int(20 * rate)]
    check_model_fits_trial(model, MarkerData(labels, rate, head, str(path)))
    tracker = Tracker(model, rate, options)
    per_frame_us = []
    t = tracked = 0
    with ExitStack() as stack:
        arch = model.arch is not None
        angles = _open_atomic(stack, angles_csv, angle_columns(arch) + QUALITY_COLUMNS)
        positions = _open_atomic(stack, positions_csv, position_columns(arch)) if positions_csv else None
        sd = _open_atomic(stack, sd_csv, sd_columns(arch)) if sd_csv else None
        sink = RowSink(model, rate, angles, positions, sd)
        for block in chunks():
            log = tracker.log(len(block))
            tracker.frame_events = {}
            t0 = time.perf_counter()
            tracker.run(block, log)
            if tracker.init_frame >= 0 and t + len(block) > tracker.init_frame + 1:
                per_frame_us.append((time.perf_counter() - t0) * 1e6 / len(block))
            sink.write(first + t, log, block, tracker.frame_events)
            tracked += int(np.isfinite(log.states).all(axis=1).sum())
            t += len(block)
        if tracker.init_frame < 0:
            raise TrialFormatError(
                f"{path}: no frame has the markers needed to start tracking (3 root markers and 3 of every digit's 4)"
            )
    return StreamSummary(
        t,
        tracked,
        tracker.rejected_total,
        tracker.init_frame,
        tracker.reinit_count,
        float(np.median(per_frame_us)) if per_frame_us else float("nan"),
        tuple(notices),
    )
