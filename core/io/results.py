"""Tracking outputs: the joint-angle CSV and positions CSV of interfaces.md."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.csv_io import parse_number_rows
from handtrack.io.markerdata import TrialFormatError
from handtrack.model.layout import ANGLE_COLUMNS, POSITION_COLUMNS

_N_TRANSLATION = 3  # root_tx..tz are mm; every other state is an angle
QUALITY_COLUMNS = ("fit_rms_mm", "flags")  # after n_missing (interfaces.md)
SD_COLUMNS = ANGLE_COLUMNS[:-1]  # the SD CSV: frame, time_s and the angle columns (interfaces.md --sd)


def states_to_angle_table(
    states_rad: np.ndarray, rate_hz: float, n_missing: np.ndarray, first_frame: int = 0
) -> np.ndarray:
    """(T, 29) internal states (mm, rad) -> (T, 32) rows of the joint-angle CSV (mm, deg)."""
    n = states_rad.shape[0]
    vals = states_rad.copy()
    vals[:, _N_TRANSLATION:] = np.degrees(vals[:, _N_TRANSLATION:])
    frames = np.arange(n) + first_frame
    return np.column_stack([frames, frames / rate_hz, vals, n_missing])


def quality_cells(fit_rms_mm: float, flags: str) -> str:
    """The ``fit_rms_mm,flags`` cells of one row (empty fit where no marker was seen)."""
    return (f"{fit_rms_mm:.3f}" if fit_rms_mm == fit_rms_mm else "") + "," + flags


def _rows(table: np.ndarray, fmt: str, tails: list[str] | None = None) -> str:
    """Lines of ``table`` formatted by ``fmt`` (NaN cells empty), each followed by its tail."""
    lines = [(fmt % row).replace("nan", "") for row in map(tuple, table.tolist())]
    if tails is not None:
        lines = [line + tail for line, tail in zip(lines, tails)]
    return "\n".join(lines) + "\n" if lines else ""


def angle_rows(
    first_frame: int,
    rate_hz: float,
    states_rad: np.ndarray,
    n_missing: np.ndarray,
    fit_rms_mm: np.ndarray | None = None,
    flags: list[str] | tuple[str, ...] | None = None,
) -> str:
    """Rows of the joint-angle CSV for consecutive frames from ``first_frame`` (NaN states: empty cells);
    with ``fit_rms_mm`` their ``fit_rms_mm,flags`` cells follow ``n_missing``."""
    table = states_to_angle_table(states_rad, rate_hz, n_missing, first_frame)
    fmt = ",".join(["%d", "%.6f"] + ["%.4f"] * states_rad.shape[1] + ["%d"])
    if fit_rms_mm is None:
        return _rows(table, fmt)
    # one format for the numbers and the fit; only rows with a NaN (not tracked, or no marker seen) need
    # their "nan" cells emptied, the same text as quality_cells gives
    table = np.column_stack([table, fit_rms_mm])
    row_fmt = fmt + ",%.3f,"
    lines = [row_fmt % row for row in map(tuple, table.tolist())]
    for i in np.flatnonzero(~np.isfinite(table).all(axis=1)):
        lines[i] = lines[i].replace("nan", "")
    if flags is not None and any(flags):
        lines = [line + fl for line, fl in zip(lines, flags)]
    return "\n".join(lines) + "\n" if lines else ""


def position_rows(first_frame: int, rate_hz: float, positions_mm: np.ndarray, precision: int = 4) -> str:
    """Rows of the positions CSV; ``positions_mm`` (k, 21, 3) in the order of ``POSITION_POINTS``."""
    n = positions_mm.shape[0]
    frames = np.arange(n) + first_frame
    table = np.column_stack([frames, frames / rate_hz, positions_mm.reshape(n, -1)])
    return _rows(table, ",".join(["%d", "%.6f"] + [f"%.{precision}f"] * (table.shape[1] - 2)))


def sd_rows(first_frame: int, rate_hz: float, sd: np.ndarray) -> str:
    """Rows of the SD CSV: the SD of every angle (k, 29; mm, rad in -> mm, deg out)."""
    n = sd.shape[0]
    vals = sd.copy()
    vals[:, _N_TRANSLATION:] = np.degrees(vals[:, _N_TRANSLATION:])
    frames = np.arange(n) + first_frame
    table = np.column_stack([frames, frames / rate_hz, vals])
    return _rows(table, ",".join(["%d", "%.6f"] + ["%.4f"] * sd.shape[1]))


def _write(path: str | Path, columns: tuple[str, ...], rows: str) -> None:
    """Header and rows, atomically; gzip-compressed for a ``.gz`` path (reproducible: no name or time)."""
    text = (",".join(columns) + "\n" + rows).encode()
    with atomic_path(path) as tmp, tmp.open("wb") as raw:
        if str(path).endswith(".gz"):
            with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0) as zipped:
                zipped.write(text)
        else:
            raw.write(text)


def write_angles_csv(
    path: str | Path,
    states_rad: np.ndarray,
    rate_hz: float,
    n_missing: np.ndarray,
    first_frame: int = 0,
    fit_rms_mm: np.ndarray | None = None,
    flags: list[str] | tuple[str, ...] | None = None,
) -> None:
    """The joint-angle CSV; with ``fit_rms_mm`` and ``flags`` (per frame) their columns follow ``n_missing``."""
    columns = ANGLE_COLUMNS + (QUALITY_COLUMNS if fit_rms_mm is not None else ())
    _write(path, columns, angle_rows(first_frame, rate_hz, states_rad, n_missing, fit_rms_mm, flags))


def write_sd_csv(path: str | Path, sd: np.ndarray, rate_hz: float, first_frame: int = 0) -> None:
    """The SD of every angle (T, 29; mm, rad in -> mm, deg out) with the joint-angle CSV's frames and columns."""
    _write(path, SD_COLUMNS, sd_rows(first_frame, rate_hz, sd))


def read_sd_csv(path: str | Path) -> np.ndarray:
    """The SD CSV as a (T, 31) array (frame, time_s, 29 SDs in mm / deg)."""
    return _read(Path(path), SD_COLUMNS)


def write_positions_csv(
    path: str | Path, positions_mm: np.ndarray, rate_hz: float, first_frame: int = 0, precision: int = 4
) -> None:
    """``positions_mm``: (T, 21, 3) in the order of ``POSITION_POINTS``."""
    _write(path, POSITION_COLUMNS, position_rows(first_frame, rate_hz, positions_mm, precision))


def _lines(path: Path) -> list[str]:
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt") as fh:
        lines = fh.read().splitlines()
    if not lines:
        raise TrialFormatError(f"{path}: empty file")
    return lines


def _read(path: Path, columns: tuple[str, ...]) -> np.ndarray:
    """The numeric ``columns`` (a prefix of the header; later columns, found by name, are skipped)."""
    lines = _lines(path)
    header = lines[0].split(",")
    if tuple(header[: len(columns)]) != columns:
        raise TrialFormatError(f"{path}: columns are not those of interfaces.md")
    rows = [ln.split(",")[: len(columns)] for ln in lines[1:] if ln]
    return parse_number_rows(rows, 2, str(path), list(columns))


def read_angles_csv(path: str | Path) -> np.ndarray:
    """The joint-angle CSV as a (T, 32) array, in its own units (mm, deg)."""
    return _read(Path(path), ANGLE_COLUMNS)


def read_angle_quality(path: str | Path) -> tuple[np.ndarray, list[str]]:
    """``fit_rms_mm`` (T,) and ``flags`` (T,) of a joint-angle CSV that has them."""
    lines = _lines(Path(path))
    header = lines[0].split(",")
    if not set(QUALITY_COLUMNS) <= set(header):
        raise TrialFormatError(f"{path}: no fit_rms_mm and flags columns")
    i, j = header.index("fit_rms_mm"), header.index("flags")
    cells = [ln.split(",") for ln in lines[1:] if ln]
    fit = np.array([float(c[i]) if c[i] else np.nan for c in cells])
    return fit, [c[j] for c in cells]


def read_positions_csv(path: str | Path) -> np.ndarray:
    """The positions CSV as (T, 21, 3) mm (frame and time columns dropped)."""
    table = _read(Path(path), POSITION_COLUMNS)
    return table[:, 2:].reshape(len(table), -1, 3)
