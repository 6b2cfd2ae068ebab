"""The multi-header CSV exports of two capture systems, read by content and in their own units.

**OptiTrack Motive** (format versions 1.1 to 1.2x): a first line of key,value pairs
(``Format Version,1.23,Take Name,...,Capture Frame Rate,120,...,Export Frame Rate,120,...``, newer
versions add ``Length Units,Millimeters``; without it coordinates are metres, Motive's default),
an optional blank line, then rows that describe each column (``Type``: Marker, Rigid Body, Rigid
Body Marker, ...; ``Name``: ``Asset:Marker``; ``ID``; Rotation/Position), then
``Frame,Time,X,Y,Z,...`` and one row per frame. Only the positions of ``Marker`` columns are read.

**Vicon Nexus** ``Trajectories`` block (other blocks, such as ``Devices``, may come first): the word
``Trajectories``, the rate in Hz, a row of ``Subject:Marker`` names (each over its X column), an
``X,Y,Z`` row after ``Frame,Sub Frame``, a units row (``mm``), then one row per frame until a
blank line.

Labels drop a ``Subject:``/``Asset:`` prefix, as label maps and the LSL reader do. A missing
sample is an empty cell.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from handtrack.io.csv_io import parse_number_rows
from handtrack.io.markerdata import MarkerData, TrialFormatError

MOTIVE_MAGIC = "Format Version"
NEXUS_BLOCKS = ("Trajectories", "Devices", "Model Outputs", "Joints", "Segments")
_UNIT_MM = {"mm": 1.0, "millimeters": 1.0, "millimetres": 1.0, "cm": 10.0, "centimeters": 10.0,
            "centimetres": 10.0, "m": 1000.0, "meters": 1000.0, "metres": 1000.0}  # fmt: skip


def is_nexus(lines: list[str]) -> bool:
    """A Nexus CSV starts with a block name alone on its line, followed by the block's rate."""
    first = lines[0].split(",")[0].strip().lstrip("\ufeff") if lines else ""
    return first in NEXUS_BLOCKS and len(lines) > 1 and _number(lines[1].split(",")[0]) is not None


def _number(text: str) -> float | None:
    try:
        return float(text.strip())
    except ValueError:
        return None


def _marker_label(name: str) -> str:
    return name.strip().rsplit(":", 1)[-1].strip()


def _scale(unit: str, source: str) -> float:
    try:
        return _UNIT_MM[unit.strip().lower()]
    except KeyError:
        raise TrialFormatError(f"{source}: unknown length unit {unit!r} (expected mm, cm or m)") from None


def _points(body: list[list[str]], header: list[str], columns: dict[str, list[int]], first_line: int, source: str):
    """(frames, markers, 3) from the rows' cells at ``columns[label]`` (x, y, z column indices)."""
    width = len(header)
    rows = [r[:width] if len(r) > width and not any(c.strip() for c in r[width:]) else r for r in body]
    values = parse_number_rows(rows, first_line, source, header)
    idx = np.array(list(columns.values()))
    return values, values[:, idx]


def _check_labels(columns: dict[str, list[int]], source: str) -> None:
    if not columns:
        raise TrialFormatError(f"{source}: no marker position columns (X, Y, Z under a marker name)")


def read_motive_csv(path: str | Path) -> MarkerData:
    """An OptiTrack Motive CSV export (see the module docstring); coordinates converted to mm."""
    path = Path(path)
    source = str(path)
    rows = list(csv.reader(path.read_text(errors="replace").lstrip("\ufeff").splitlines()))
    meta_row = [c.strip() for c in rows[0]]
    meta = {meta_row[i]: meta_row[i + 1] for i in range(0, len(meta_row) - 1, 2) if meta_row[i]}
    head = next((i for i, r in enumerate(rows[:20]) if r and r[0].strip().lower() == "frame"), None)
    if head is None:
        raise TrialFormatError(f"{source}: Motive CSV without its 'Frame,Time,X,Y,Z' header row")
    above = [r for r in rows[1:head] if any(c.strip() for c in r)]
    described = {r[1].strip().lower(): r for r in above if len(r) > 1 and r[1].strip()}
    kinds = next((r for r in above if any(c.strip() in ("Position", "Rotation") for c in r)), None)
    if "type" not in described and len(above) >= 3:  # rows not labelled in their 2nd cell: Type, Name, ... in order
        described = {"type": above[0], "name": above[1]}
    if "type" not in described or "name" not in described or kinds is None:
        raise TrialFormatError(f"{source}: Motive CSV without its Type, Name and Position rows")
    header = [c.strip() for c in rows[head]]
    types, names = described["type"], described["name"]
    columns: dict[str, list[int]] = {}
    for j in range(2, len(header)):
        if (
            j >= min(len(types), len(kinds), len(names))
            or types[j].strip() != "Marker"
            or kinds[j].strip() != "Position"
        ):
            continue
        axis = header[j].upper()
        if axis not in ("X", "Y", "Z"):
            continue
        columns.setdefault(_marker_label(names[j]), [-1, -1, -1])["XYZ".index(axis)] = j
    broken = [lab for lab, c in columns.items() if -1 in c]
    if broken:
        raise TrialFormatError(f"{source}: marker(s) without all of X, Y and Z: {', '.join(broken)}")
    _check_labels(columns, source)
    body = [r for r in rows[head + 1 :] if any(c.strip() for c in r)]
    if not body:
        raise TrialFormatError(f"{source}: header but no frames")
    values, pts = _points(body, header, columns, head + 2, source)
    rate = _number(meta.get("Export Frame Rate", "")) or _number(meta.get("Capture Frame Rate", ""))
    if not rate or rate <= 0:
        raise TrialFormatError(f"{source}: Motive CSV without a frame rate ('Export Frame Rate')")
    pts = pts * _scale(meta.get("Length Units", "Meters"), source)
    first = int(values[0, 0]) if np.isfinite(values[0, 0]) else 0
    version = meta.get("Format Version", "?")
    return MarkerData(tuple(columns), float(rate), pts, source, first, {"format": f"OptiTrack Motive CSV {version}"})


def read_nexus_csv(path: str | Path) -> MarkerData:
    """The ``Trajectories`` block of a Vicon Nexus CSV export; coordinates converted to mm by its units row."""
    path = Path(path)
    source = str(path)
    rows = list(csv.reader(path.read_text(errors="replace").lstrip("\ufeff").splitlines()))
    start = next((i for i, r in enumerate(rows) if r and r[0].strip() == "Trajectories"), None)
    if start is None or start + 4 >= len(rows):
        raise TrialFormatError(f"{source}: Vicon Nexus CSV without a Trajectories block")
    rate = _number(rows[start + 1][0]) if rows[start + 1] else None
    if not rate or rate <= 0:
        raise TrialFormatError(f"{source}: line {start + 2}: the Trajectories rate {rows[start + 1]!r} is not a number")
    names, header, units = rows[start + 2], [c.strip() for c in rows[start + 3]], rows[start + 4]
    columns: dict[str, list[int]] = {}
    for j, name in enumerate(names):
        if name.strip() and j + 2 < len(header) and [h.upper() for h in header[j : j + 3]] == ["X", "Y", "Z"]:
            label = _marker_label(name)
            if label in columns:
                raise TrialFormatError(f"{source}: marker {label!r} appears twice")
            columns[label] = [j, j + 1, j + 2]
        elif name.strip():
            raise TrialFormatError(f"{source}: marker {name.strip()!r} is not over an X, Y, Z column triplet")
    _check_labels(columns, source)
    scales = {_scale(units[j], source) for c in columns.values() for j in c if j < len(units) and units[j].strip()}
    if len(scales) > 1:
        raise TrialFormatError(f"{source}: the Trajectories block mixes length units")
    body = []
    for r in rows[start + 5 :]:
        if not any(c.strip() for c in r):
            break  # the next block follows a blank line
        body.append(r)
    if not body:
        raise TrialFormatError(f"{source}: Trajectories block without frames")
    values, pts = _points(body, header, columns, start + 6, source)
    pts = pts * (scales.pop() if scales else 1.0)
    first = int(values[0, 0]) if np.isfinite(values[0, 0]) else 0
    return MarkerData(tuple(columns), float(rate), pts, source, first, {"format": "Vicon Nexus CSV (Trajectories)"})
