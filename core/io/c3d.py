"""C3D via ezc3d. The ezc3d layout (4 x markers x frames, residuals) stays in this module."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.c3d_header import UNIT_SCALE, check_header
from handtrack.io.markerdata import MarkerData, TrialFormatError, check_units_mm


def read_c3d(path: str | Path) -> MarkerData:
    """Read labelled points of a C3D file, converted to mm; negative residual or NaN = missing."""
    import ezc3d

    path = Path(path)
    check_header(path)
    # Intel float files (what capture systems and ezc3d write) are read by our own reader: ~20x
    # faster than ezc3d, it lets other threads (the GUI) run while it reads, and it does not stop
    # at 65,535 frames as ezc3d does. Every other variant goes to ezc3d.
    from handtrack.io.c3d_stream import iter_chunks, layout

    lay = layout(path)
    if lay is not None:
        if lay.n_frames <= 0:
            raise TrialFormatError(f"{path}: no frames")
        pts = np.concatenate(list(iter_chunks(path, lay)))
        check_units_mm(pts, str(path))
        return MarkerData(lay.labels, lay.rate_hz, pts, str(path), lay.first_frame, {"format": "c3d"})
    try:
        c = ezc3d.c3d(str(path))
    except (OSError, ValueError, RuntimeError) as exc:
        raise TrialFormatError(f"{path}: unreadable C3D file ({exc})") from None
    par = c["parameters"]["POINT"]
    labels = tuple(str(s).strip() for s in par["LABELS"]["value"])
    if "LABELS2" in par:
        labels += tuple(str(s).strip() for s in par["LABELS2"]["value"])
    rate = float(np.atleast_1d(par["RATE"]["value"])[0]) if "RATE" in par else float("nan")
    if not np.isfinite(rate) or rate <= 0:
        raise TrialFormatError(f"{path}: POINT:RATE is missing or zero")
    units = str(par["UNITS"]["value"][0]).strip().lower() if "UNITS" in par and par["UNITS"]["value"] else "mm"
    if units not in UNIT_SCALE:
        raise TrialFormatError(f"{path}: unknown POINT:UNITS {units!r} (expected mm or m)")
    raw = np.asarray(c["data"]["points"], dtype=np.float64)
    if raw.shape[2] == 0:
        raise TrialFormatError(f"{path}: no frames")
    labels = labels[: raw.shape[1]]
    if len(labels) != raw.shape[1]:
        raise TrialFormatError(f"{path}: {raw.shape[1]} points but {len(labels)} labels")
    pts = np.transpose(raw[:3], (2, 1, 0)) * UNIT_SCALE[units]
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)
    if res.size:
        pts[np.transpose(res[0], (1, 0)) < 0] = np.nan
    first = int(c["header"]["points"]["first_frame"])
    check_units_mm(pts, str(path))
    return MarkerData(labels, rate, pts, str(path), first, {"format": "c3d", "units": units})


def write_c3d(data: MarkerData, path: str | Path) -> None:
    """Write ``data`` as a float C3D in mm (missing samples: NaN with residual -1)."""
    import ezc3d

    path = Path(path)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(data.rate_hz)]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(data.labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    n_t, n_m, _ = data.points.shape
    arr = np.ones((4, n_m, n_t))
    arr[:3] = np.transpose(data.points, (2, 1, 0))
    c["data"]["points"] = arr
    miss = ~np.isfinite(data.points).all(axis=2)
    res = np.zeros((1, n_m, n_t))
    res[0][miss.T] = -1.0
    c["data"]["meta_points"] = {"residuals": res, "camera_masks": np.zeros((7, n_m, n_t), dtype=bool)}
    with atomic_path(path) as tmp:
        c.write(str(tmp))
