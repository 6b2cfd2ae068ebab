"""Tracking outputs: the joint-angle CSV and positions CSV of interfaces.md."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from core.io.csv_io import parse_number_rows, write_table
from core.io.markerdata import TrialFormatError
from core.model.layout import ANGLE_COLUMNS, POSITION_COLUMNS

_N_TRANSLATION = 3  # root_tx..tz are mm; every other state is an angle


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
    path: str | Path, states_rad: np.ndarray, rate_hz: float, n_missing: np.ndarray, first_frame: int = 0
) -> None:
    table = states_to_angle_table(states_rad, rate_hz, n_missing, first_frame)
    fmt = ["%d", "%.6f"] + ["%.4f"] * states_rad.shape[1] + ["%d"]
    write_table(path, list(ANGLE_COLUMNS), table, fmt)


def write_positions_csv(
    path: str | Path, positions_mm: np.ndarray, rate_hz: float, first_frame: int = 0, precision: int = 4
) -> None:
    """``positions_mm``: (T, 21, 3) in the order of ``POSITION_POINTS``."""
    n = positions_mm.shape[0]
    frames = np.arange(n) + first_frame
    table = np.column_stack([frames, frames / rate_hz, positions_mm.reshape(n, -1)])
    write_table(path, list(POSITION_COLUMNS), table, ["%d", "%.6f"] + [f"%.{precision}f"] * (table.shape[1] - 2))


def _read(path: Path, columns: tuple[str, ...]) -> np.ndarray:
    opener = gzip.open if str(path).endswith(".gz") else open
    with opener(path, "rt") as fh:
        lines = fh.read().splitlines()
    if not lines:
        raise TrialFormatError(f"{path}: empty file")
    header = lines[0].split(",")
    if tuple(header) != columns:
        raise TrialFormatError(f"{path}: columns are not those of interfaces.md")
    return parse_number_rows([ln.split(",") for ln in lines[1:] if ln], 2, str(path), header)


def read_angles_csv(path: str | Path) -> np.ndarray:
    """The joint-angle CSV as a (T, 32) array, in its own units (mm, deg)."""
    return _read(Path(path), ANGLE_COLUMNS)


def read_positions_csv(path: str | Path) -> np.ndarray:
    """The positions CSV as (T, 21, 3) mm (frame and time columns dropped)."""
    table = _read(Path(path), POSITION_COLUMNS)
    return table[:, 2:].reshape(len(table), -1, 3)
