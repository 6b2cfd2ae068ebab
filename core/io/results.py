"""Tracking outputs: the joint-angle CSV and positions CSV of interfaces.md."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.csv_io import parse_number_rows
from handtrack.io.markerdata import TrialFormatError
from handtrack.model.layout import (
    ANGLE_COLUMNS,
    ARCH,
    ARCH_COLUMNS,
    N_PAPER_STATES,
    POSITION_COLUMNS,
    angle_columns,
    position_columns,
)

_N_TRANSLATION = 3  # root_tx..tz are mm; every other state is an angle
QUALITY_COLUMNS = ("fit_rms_mm", "flags")  # after n_missing (interfaces.md)
SD_COLUMNS = ANGLE_COLUMNS[:-1]  # the SD CSV: frame, time_s and the angle columns (interfaces.md --sd)


def sd_columns(arch: bool) -> tuple[str, ...]:
    """The SD CSV's columns: every angle column of the joint-angle CSV (the arch's too), not ``n_missing``."""
    return SD_COLUMNS + (ARCH_COLUMNS if arch else ())


def arch_degrees(states_rad: np.ndarray, arch_ratio: float) -> np.ndarray:
    """(T, 2) the CSV's ``R_CMC_flex_deg, L_CMC_flex_deg`` from states (T, 30): CMC4 is the ratio times CMC5."""
    cmc5 = np.degrees(states_rad[:, ARCH])
    return np.column_stack([arch_ratio * cmc5, cmc5])


def _angle_values(states_rad: np.ndarray) -> np.ndarray:
    vals = states_rad[:, :N_PAPER_STATES].copy()
    vals[:, _N_TRANSLATION:] = np.degrees(vals[:, _N_TRANSLATION:])
    return vals


def states_to_angle_table(
    states_rad: np.ndarray,
    rate_hz: float,
    n_missing: np.ndarray,
    first_frame: int = 0,
    arch_ratio: float | None = None,
) -> np.ndarray:
    """(T, 30) internal states (mm, rad) -> (T, 32) rows of the joint-angle CSV (mm, deg); with ``arch_ratio``
    (the model has the palm arch) the arch's two angles follow ``n_missing``: (T, 34)."""
    n = states_rad.shape[0]
    frames = np.arange(n) + first_frame
    parts = [frames, frames / rate_hz, _angle_values(states_rad), n_missing]
    if arch_ratio is not None:
        parts.append(arch_degrees(states_rad, arch_ratio))
    return np.column_stack(parts)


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
    arch_ratio: float | None = None,
) -> str:
    """Rows of the joint-angle CSV for consecutive frames from ``first_frame`` (NaN states: empty cells);
    with ``arch_ratio`` the palm arch's two angles follow ``n_missing``, then with ``fit_rms_mm`` the
    ``fit_rms_mm,flags`` cells."""
    table = states_to_angle_table(states_rad, rate_hz, n_missing, first_frame, arch_ratio)
    fmt = ",".join(["%d", "%.6f"] + ["%.4f"] * N_PAPER_STATES + ["%d"] + ["%.4f"] * (table.shape[1] - 32))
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


def sd_rows(first_frame: int, rate_hz: float, sd: np.ndarray, arch_ratio: float | None = None) -> str:
    """Rows of the SD CSV: the SD of every angle (k, 30; mm, rad in -> mm, deg out), the arch's with ``arch_ratio``."""
    n = sd.shape[0]
    frames = np.arange(n) + first_frame
    parts = [frames, frames / rate_hz, _angle_values(sd)]
    if arch_ratio is not None:
        parts.append(arch_degrees(sd, arch_ratio))
    table = np.column_stack(parts)
    return _rows(table, ",".join(["%d", "%.6f"] + ["%.4f"] * (table.shape[1] - 2)))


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
    arch_ratio: float | None = None,
) -> None:
    """The joint-angle CSV; with ``arch_ratio`` (a model with the palm arch) its two angles follow ``n_missing``,
    then with ``fit_rms_mm`` and ``flags`` (per frame) their columns."""
    columns = angle_columns(arch_ratio is not None) + (QUALITY_COLUMNS if fit_rms_mm is not None else ())
    _write(path, columns, angle_rows(first_frame, rate_hz, states_rad, n_missing, fit_rms_mm, flags, arch_ratio))


def write_sd_csv(
    path: str | Path, sd: np.ndarray, rate_hz: float, first_frame: int = 0, arch_ratio: float | None = None
) -> None:
    """The SD of every angle (T, 30; mm, rad in -> mm, deg out) with the joint-angle CSV's frames and columns."""
    _write(path, sd_columns(arch_ratio is not None), sd_rows(first_frame, rate_hz, sd, arch_ratio))


def read_sd_csv(path: str | Path) -> np.ndarray:
    """The SD CSV as a (T, 31) array (frame, time_s, 29 SDs in mm / deg)."""
    return _read(Path(path), SD_COLUMNS)


def write_positions_csv(
    path: str | Path, positions_mm: np.ndarray, rate_hz: float, first_frame: int = 0, precision: int = 4
) -> None:
    """``positions_mm``: (T, 21, 3) in the order of ``POSITION_POINTS``, or (T, 23, 3) with ``ARCH_POINTS`` after."""
    columns = position_columns(positions_mm.shape[1] > len(POSITION_COLUMNS) // 3)
    _write(path, columns, position_rows(first_frame, rate_hz, positions_mm, precision))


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


def read_arch_angles(path: str | Path) -> np.ndarray | None:
    """``R_CMC_flex_deg, L_CMC_flex_deg`` (T, 2) of a joint-angle CSV, or None where it has no palm arch."""
    lines = _lines(Path(path))
    header = lines[0].split(",")
    if not set(ARCH_COLUMNS) <= set(header):
        return None
    cols = [header.index(c) for c in ARCH_COLUMNS]
    cells = [ln.split(",") for ln in lines[1:] if ln]
    return np.array([[float(c[i]) if c[i] else np.nan for i in cols] for c in cells])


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
