"""Read or write a trial by file type."""

from __future__ import annotations

from pathlib import Path

from core.io.c3d import read_c3d, write_c3d
from core.io.csv_io import read_csv, write_csv
from core.io.markerdata import MarkerData, TrialFormatError
from core.io.trc import read_trc, write_trc


def read_trial(path: str | Path, rate_hz: float | None = None) -> MarkerData:
    """Read a C3D, CSV or TRC trial (by ending). ``rate_hz`` is used only where the file has none."""
    path = Path(path)
    if not path.exists():
        raise TrialFormatError(f"{path}: file not found")
    if path.is_dir():
        raise TrialFormatError(f"{path}: is a folder, not a trial file")
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        return read_c3d(path)
    if suffix == ".trc":
        return read_trc(path)
    if suffix in (".csv", ".txt"):
        return read_csv(path, rate_hz)
    raise TrialFormatError(f"{path}: unknown trial type {suffix!r} (expected .c3d, .csv or .trc)")


_WRITERS = {".c3d": write_c3d, ".csv": write_csv, ".trc": write_trc}


def write_trial(data: MarkerData, path: str | Path) -> None:
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise TrialFormatError(f"{path}: cannot write {path.suffix!r} (use .c3d, .csv or .trc)")
    writer(data, path)
