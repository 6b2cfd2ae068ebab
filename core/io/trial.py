"""Read or write a trial by file type."""

from __future__ import annotations

from pathlib import Path

from handtrack.io.c3d import read_c3d, write_c3d
from handtrack.io.csv_io import read_csv, write_csv
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.qtm_tsv import MAGIC as QTM_MAGIC
from handtrack.io.qtm_tsv import read_qtm_tsv
from handtrack.io.trc import read_trc, write_trc
from handtrack.io.vendor_csv import MOTIVE_MAGIC, is_nexus, read_motive_csv, read_nexus_csv

TABLE_SUFFIXES = ("", ".csv", ".tsv", ".txt", ".tab")
TRIAL_SUFFIXES = (".c3d", ".csv", ".trc", ".tsv")  # what a folder of trials is scanned for


def detect_format(path: Path) -> str:
    """'c3d', 'trc', 'qtm-tsv', 'motive', 'nexus' or 'table', from the file's first bytes (not its ending)."""
    with path.open("rb") as fh:
        head = fh.read(4096)
    if len(head) >= 2 and head[1] == 0x50:  # C3D: byte 2 of the header block is the parameter-block key 0x50
        return "c3d"
    text = head.decode("latin-1").lstrip("\ufeff")
    if text.startswith("PathFileType"):
        return "trc"
    if text.startswith(QTM_MAGIC):
        return "qtm-tsv"
    if text.startswith(MOTIVE_MAGIC):
        return "motive"
    if is_nexus(text.splitlines()[:2]):
        return "nexus"
    return "table"


def read_trial(path: str | Path, rate_hz: float | None = None) -> MarkerData:
    """Read a trial whatever its ending says: C3D, TRC, QTM TSV, OptiTrack Motive or Vicon Nexus CSV, or a
    delimited single-header table.

    ``rate_hz`` is used only where the file has none.
    """
    path = Path(path)
    if not path.exists():
        raise TrialFormatError(f"{path}: file not found")
    if path.is_dir():
        raise TrialFormatError(f"{path}: is a folder, not a trial file")
    if path.stat().st_size == 0:
        raise TrialFormatError(f"{path}: empty file")
    kind = detect_format(path)
    suffix = path.suffix.lower()
    if kind == "c3d" or suffix == ".c3d":  # a .c3d that is not one gets the C3D reader's own message
        return read_c3d(path)
    if kind == "trc":
        return read_trc(path)
    if kind == "qtm-tsv":
        return read_qtm_tsv(path)
    if kind == "motive":
        return read_motive_csv(path)
    if kind == "nexus":
        return read_nexus_csv(path)
    if suffix in TABLE_SUFFIXES:
        return read_csv(path, rate_hz)
    try:
        return read_csv(path, rate_hz)
    except TrialFormatError as exc:
        raise TrialFormatError(
            f"{path}: unknown trial type {suffix!r}: not C3D, TRC, QTM TSV or a table of <label> X/Y/Z columns ({exc})"
        ) from None


_WRITERS = {".c3d": write_c3d, ".csv": write_csv, ".trc": write_trc}


def write_trial(data: MarkerData, path: str | Path) -> None:
    path = Path(path)
    writer = _WRITERS.get(path.suffix.lower())
    if writer is None:
        raise TrialFormatError(f"{path}: cannot write {path.suffix!r} (use .c3d, .csv or .trc)")
    writer(data, path)
