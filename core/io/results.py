"""Tracking outputs: the joint-angle CSV and positions CSV of interfaces.md."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from core.io.atomic import atomic_path
from core.io.csv_io import parse_number_rows, write_table
from core.io.markerdata import TrialFormatError
from core.model.layout import ANGLE_COLUMNS, POSITION_COLUMNS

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
    table = states_to_angle_table(states_rad, rate_hz, n_missing, first_frame)
    if fit_rms_mm is None:
        fmt = ["%d", "%.6f"] + ["%.4f"] * states_rad.shape[1] + ["%d"]
        write_table(path, list(ANGLE_COLUMNS), table, fmt)
        return
    line = ",".join(["%d", "%.6f"] + ["%.4f"] * states_rad.shape[1] + ["%d"])
    with atomic_path(path) as tmp, tmp.open("w", newline="") as fh:
        fh.write(",".join(ANGLE_COLUMNS + QUALITY_COLUMNS) + "\n")
        for row, fit, fl in zip(table, fit_rms_mm, flags if flags is not None else [""] * len(table)):
            fh.write((line % tuple(row)).replace("nan", "") + "," + quality_cells(fit, fl) + "\n")


def quality_cells(fit_rms_mm: float, flags: str) -> str:
    """The ``fit_rms_mm,flags`` cells of one row (empty fit where no marker was seen)."""
    return (f"{fit_rms_mm:.3f}" if fit_rms_mm == fit_rms_mm else "") + "," + flags


def write_sd_csv(path: str | Path, sd: np.ndarray, rate_hz: float, first_frame: int = 0) -> None:
    """The SD of every angle (T, 29; mm, rad in -> mm, deg out) with the joint-angle CSV's frames and columns."""
    n = sd.shape[0]
    vals = sd.copy()
    vals[:, _N_TRANSLATION:] = np.degrees(vals[:, _N_TRANSLATION:])
    frames = np.arange(n) + first_frame
    table = np.column_stack([frames, frames / rate_hz, vals])
    write_table(path, list(SD_COLUMNS), table, ["%d", "%.6f"] + ["%.4f"] * sd.shape[1])


def read_sd_csv(path: str | Path) -> np.ndarray:
    """The SD CSV as a (T, 31) array (frame, time_s, 29 SDs in mm / deg)."""
    return _read(Path(path), SD_COLUMNS)


def write_positions_csv(
    path: str | Path, positions_mm: np.ndarray, rate_hz: float, first_frame: int = 0, precision: int = 4
) -> None:
    """``positions_mm``: (T, 21, 3) in the order of ``POSITION_POINTS``."""
    n = positions_mm.shape[0]
    frames = np.arange(n) + first_frame
    table = np.column_stack([frames, frames / rate_hz, positions_mm.reshape(n, -1)])
    write_table(path, list(POSITION_COLUMNS), table, ["%d", "%.6f"] + [f"%.{precision}f"] * (table.shape[1] - 2))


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
