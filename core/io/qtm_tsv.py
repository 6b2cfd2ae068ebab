"""Qualisys Track Manager's TSV export: a metadata header (NO_OF_FRAMES, FREQUENCY, MARKER_NAMES, ...),
an optional ``Frame Time <marker> X ...`` column header, then one tab-separated row per frame.

QTM writes coordinates in mm. A missing sample is ``nan`` or an empty field; older exports write
``0.000`` for all three coordinates, which is read as missing too (no marker sits exactly at the origin).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handtrack.io.csv_io import parse_number_rows
from handtrack.io.markerdata import MarkerData, TrialFormatError, check_units_mm

MAGIC = "NO_OF_FRAMES"


def read_qtm_tsv(path: str | Path) -> MarkerData:
    path = Path(path)
    lines = path.read_text(errors="replace").splitlines()
    meta: dict[str, list[str]] = {}
    i = 0
    while i < len(lines):
        fields = lines[i].rstrip("\r\n").split("\t")
        key = fields[0].strip()
        if not key or key[0].isdigit() or key == "Frame" or key.startswith("-"):
            break
        meta[key] = fields[1:]
        i += 1
    if "MARKER_NAMES" not in meta or "FREQUENCY" not in meta:
        raise TrialFormatError(f"{path}: QTM TSV header lacks MARKER_NAMES or FREQUENCY")
    labels = tuple(n.strip() for n in meta["MARKER_NAMES"] if n.strip())
    try:
        rate = float(meta["FREQUENCY"][0])
        stated = int(meta[MAGIC][0])
    except (ValueError, IndexError, KeyError):
        raise TrialFormatError(f"{path}: QTM TSV header has an unreadable FREQUENCY or NO_OF_FRAMES") from None
    header = lines[i].split("\t") if i < len(lines) and lines[i].startswith("Frame") else None
    if header is not None:
        i += 1
    body = [ln.split("\t") for ln in lines[i:] if ln.strip()]
    if not body:
        raise TrialFormatError(f"{path}: QTM TSV with a header but no frames")
    lead = 0
    if header is not None:
        lead = sum(1 for h in header[:2] if h.strip() in ("Frame", "Time"))
    width = lead + 3 * len(labels)
    body = [r[:width] if len(r) > width and not any(c.strip() for c in r[width:]) else r for r in body]
    names = (header[:width] if header is not None else []) or [f"col{c + 1}" for c in range(width)]
    values = parse_number_rows(body, i + 1, str(path), names)
    if len(body) != stated:
        raise TrialFormatError(f"{path}: header says {stated} frames but the file has {len(body)} (cut-short export?)")
    pts = values[:, lead:].reshape(len(body), len(labels), 3)
    pts[(pts == 0.0).all(axis=2)] = np.nan
    check_units_mm(pts, str(path))
    first = int(values[0, 0]) if lead and header[0].strip() == "Frame" else 1
    info = {"format": "qtm-tsv", "units": "mm"} | {
        k.lower(): " ".join(v) for k, v in meta.items() if k != "MARKER_NAMES"
    }
    return MarkerData(labels, rate, pts, str(path), first, info)
