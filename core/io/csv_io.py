"""The interfaces.md marker CSV: ``frame, time_s`` (optional), then ``<label>_x,_y,_z`` in mm."""

from __future__ import annotations

import csv
import gzip
import io
import math
from pathlib import Path

import numpy as np

from core.io.atomic import atomic_path
from core.io.markerdata import MarkerData, TrialFormatError, check_units_mm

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


def read_csv(path: str | Path, rate_hz: float | None = None) -> MarkerData:
    path = Path(path)
    text = path.read_text()
    if not text.strip():
        raise TrialFormatError(f"{path}: empty file")
    rows = list(csv.reader(text.splitlines()))
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if not body:
        raise TrialFormatError(f"{path}: header but no frames")
    lead = [h for h in header[:2] if h in ("frame", "time_s")]
    coords = header[len(lead) :]
    if len(coords) == 0 or len(coords) % 3:
        raise TrialFormatError(f"{path}: expected <label>_x,<label>_y,<label>_z column triplets after {lead}")
    labels = []
    for i in range(0, len(coords), 3):
        trip = coords[i : i + 3]
        stems = {h[:-2] for h in trip}
        if len(stems) != 1 or [h[-2:].lower() for h in trip] != ["_x", "_y", "_z"]:
            raise TrialFormatError(f"{path}: columns {trip} are not a <label>_x,_y,_z triplet")
        labels.append(stems.pop())
    values = parse_number_rows(body, 2, str(path), header)
    if "time_s" in lead:
        rate = rate_from_times(values[:, lead.index("time_s")], str(path))
    elif rate_hz:
        rate = float(rate_hz)
    else:
        raise TrialFormatError(f"{path}: no time_s column; give the sampling rate (--rate)")
    pts = values[:, len(lead) :].reshape(len(body), len(labels), 3)
    check_units_mm(pts, str(path))
    first = int(values[0, 0]) if "frame" in lead and np.isfinite(values[0, 0]) else 0
    return MarkerData(tuple(labels), rate, pts, str(path), first, {"format": "csv"})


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
