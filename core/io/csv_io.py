"""Marker tables: interfaces.md's CSV (``frame, time_s``, ``<label>_x,_y,_z`` in mm) and the single-header
exports of capture systems; also the shared numeric-table writer."""

from __future__ import annotations

import csv
import gzip
import io
import math
from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.columns import FRAME_NAMES, TIME_NAMES, split_axis
from handtrack.io.markerdata import MarkerData, TrialFormatError, check_units_mm

_AXES = ("x", "y", "z")


def parse_number_rows(rows: list[list[str]], first_line: int, source: str, header: list[str]) -> np.ndarray:
    """Convert text rows to floats; empty or NaN = missing; a non-numeric cell is an error naming it."""
    width = len(header)
    out = np.empty((len(rows), width))
    for r, row in enumerate(rows):
        if len(row) != width:
            raise TrialFormatError(
                f"{source}: line {first_line + r} has {len(row)} fields, the header has {width} (truncated file?)"
            )
        for c, cell in enumerate(row):
            cell = cell.strip()
            if not cell:
                out[r, c] = math.nan
                continue
            try:
                out[r, c] = float(cell)
            except ValueError:
                raise TrialFormatError(
                    f"{source}: line {first_line + r}, column {header[c]!r}: {cell!r} is not a number"
                ) from None
    return out


def rate_from_times(times: np.ndarray, source: str) -> float:
    dt = np.diff(times)
    if len(dt) == 0 or not np.all(np.isfinite(dt)) or np.median(dt) <= 0:
        raise TrialFormatError(f"{source}: the time column does not increase; cannot derive a sampling rate")
    # mean over the whole span is far more precise than one printed interval
    return float(round((len(times) - 1) / float(times[-1] - times[0]), 3))


def sniff_delimiter(header_line: str) -> str:
    """Tab, comma or semicolon: whichever splits the header line into the most fields."""
    return max(("\t", ",", ";"), key=lambda d: header_line.count(d))


def _header_layout(header: list[str], source: str) -> tuple[int | None, int | None, list[str], list[int]]:
    """(frame column, time column, marker labels, first column of each marker's x,y,z)."""
    frame_col = time_col = None
    labels: list[str] = []
    starts: list[int] = []
    i = 0
    while i < len(header):
        name = header[i].strip()
        low = name.lower()
        if frame_col is None and low in FRAME_NAMES and not labels:
            frame_col = i
            i += 1
            continue
        if time_col is None and low in TIME_NAMES and not labels:
            time_col = i
            i += 1
            continue
        trip = [split_axis(h) for h in header[i : i + 3]]
        if (
            len(trip) < 3
            or any(t is None for t in trip)
            or len({t[0] for t in trip}) != 1
            or [t[1] for t in trip] != [0, 1, 2]
        ):
            raise TrialFormatError(
                f"{source}: columns {header[i : i + 3]} are not a <label>_x,_y,_z triplet "
                "(X/Y/Z suffixes, with or without a separator)"
            )
        labels.append(trip[0][0])
        starts.append(i)
        i += 3
    if not labels:
        raise TrialFormatError(f"{source}: expected <label>_x,<label>_y,<label>_z column triplets after frame/time")
    return frame_col, time_col, labels, starts


def read_csv(path: str | Path, rate_hz: float | None = None) -> MarkerData:
    """A single-header table of marker coordinates (mm): interfaces.md's CSV and the exports of
    Qualisys, OptiTrack Motive, Vicon Nexus and PhaseSpace that have one header row.

    The delimiter (tab, comma, semicolon) is sniffed; coordinate columns are ``<label>`` plus an X/Y/Z
    suffix with or without a separator; a frame and a time column are optional (without time,
    ``rate_hz`` is needed). Empty and NaN cells are missing samples.
    """
    path = Path(path)
    text = path.read_text(errors="replace")
    if not text.strip():
        raise TrialFormatError(f"{path}: empty file")
    lines = text.splitlines()
    delim = sniff_delimiter(lines[0])
    rows = list(csv.reader(lines, delimiter=delim))
    header = [h.strip() for h in rows[0]]
    while header and not header[-1]:  # a trailing delimiter on the header line
        header.pop()
    body = [
        r[: len(header)] if len(r) > len(header) and not any(c.strip() for c in r[len(header) :]) else r
        for r in rows[1:]
    ]
    body = [r for r in body if any(c.strip() for c in r)]
    if not body:
        raise TrialFormatError(f"{path}: header but no frames")
    frame_col, time_col, labels, starts = _header_layout(header, str(path))
    values = parse_number_rows(body, 2, str(path), header)
    if time_col is not None:
        rate = rate_from_times(values[:, time_col], str(path))
    elif rate_hz:
        rate = float(rate_hz)
    else:
        raise TrialFormatError(f"{path}: no time column; give the sampling rate (--rate)")
    idx = np.array([[s, s + 1, s + 2] for s in starts])
    pts = values[:, idx]
    check_units_mm(pts, str(path))
    first = int(values[0, frame_col]) if frame_col is not None and np.isfinite(values[0, frame_col]) else 0
    kind = {"\t": "tab", ",": "comma", ";": "semicolon"}[delim]
    return MarkerData(tuple(labels), rate, pts, str(path), first, {"format": f"table ({kind}-separated)"})


def write_csv(data: MarkerData, path: str | Path, precision: int = 6) -> None:
    path = Path(path)
    header = ["frame", "time_s"] + [f"{lab}_{a}" for lab in data.labels for a in _AXES]
    n = data.n_frames
    table = np.column_stack([np.arange(n) + data.first_frame, data.times_s, data.points.reshape(n, -1)])
    write_table(path, header, table, ["%d", "%.9g"] + [f"%.{precision}f"] * (table.shape[1] - 2))


def write_table(path: str | Path, header: list[str], table: np.ndarray, fmt: list[str]) -> None:
    """Write a numeric table as CSV atomically; NaN cells are written empty."""
    line = ",".join(fmt)
    with atomic_path(path) as tmp, tmp.open("wb") as raw:
        if str(path).endswith(".gz"):  # reproducible: no name or time stamp in the gzip header
            zipped = gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0)
            fh = io.TextIOWrapper(zipped, newline="")
        else:
            fh = io.TextIOWrapper(raw, newline="")
        with fh:
            fh.write(",".join(header) + "\n")
            for row in table:
                fh.write((line % tuple(row)).replace("nan", "") + "\n")
