"""OpenSim TRC marker files (tab-separated, 5 header lines)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.csv_io import parse_number_rows
from handtrack.io.markerdata import MarkerData, TrialFormatError, check_units_mm

_UNIT_SCALE = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def read_trc(path: str | Path) -> MarkerData:
    path = Path(path)
    lines = path.read_text().splitlines()
    if not lines:
        raise TrialFormatError(f"{path}: empty file")
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise TrialFormatError(f"{path}: not a TRC file (no PathFileType header)")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    meta = dict(zip((k.strip() for k in keys), (v.strip() for v in vals)))
    try:
        rate = float(meta.get("DataRate", "nan"))
    except ValueError:
        rate = float("nan")
    if not np.isfinite(rate) or rate <= 0:
        raise TrialFormatError(f"{path}: DataRate is missing or zero")
    units = meta.get("Units", "mm").lower()
    if units not in _UNIT_SCALE:
        raise TrialFormatError(f"{path}: unknown Units {units!r}")
    names = [n.strip() for n in lines[3].split("\t")[2:] if n.strip()]
    body = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    if not body:
        raise TrialFormatError(f"{path}: no frames")
    width = 2 + 3 * len(names)
    body = [r[:width] + [""] * (width - len(r)) if len(r) >= width - 3 * len(names) else r for r in body]
    header = ["Frame#", "Time"] + [f"{n}_{a}" for n in names for a in "XYZ"]
    values = parse_number_rows(body, 6, str(path), header)
    n_frames_declared = meta.get("NumFrames")
    if n_frames_declared and n_frames_declared.isdigit() and int(n_frames_declared) != len(body):
        raise TrialFormatError(
            f"{path}: header announces {n_frames_declared} frames but {len(body)} are present (truncated?)"
        )
    pts = values[:, 2:].reshape(len(body), len(names), 3) * _UNIT_SCALE[units]
    check_units_mm(pts, str(path))
    return MarkerData(
        tuple(names),
        rate,
        pts,
        str(path),
        int(values[0, 0]) - 1 if np.isfinite(values[0, 0]) else 0,  # TRC counts from 1
        {"format": "trc", "units": units},
    )


def write_trc(data: MarkerData, path: str | Path) -> None:
    path = Path(path)
    n, m = data.n_frames, len(data.labels)
    out = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{data.rate_hz:g}\t{data.rate_hz:g}\t{n}\t{m}\tmm\t{data.rate_hz:g}\t{data.first_frame + 1}\t{n}",
        "Frame#\tTime\t" + "\t".join(f"{lab}\t\t" for lab in data.labels),
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(m)),
        "",
    ]
    flat = data.points.reshape(n, -1)
    for t in range(n):
        cells = [str(t + 1 + data.first_frame), f"{t / data.rate_hz:.9g}"]
        cells += ["" if not np.isfinite(v) else f"{v:.6f}" for v in flat[t]]
        out.append("\t".join(cells))
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(out) + "\n")
