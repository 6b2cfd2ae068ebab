"""OpenSim motion files (``.mot``): the joint angles for OpenSim's tools.

The layout OpenSim's Storage reads: a name line, ``version=1``, ``nRows=N``, ``nColumns=M``
(the time column included), ``inDegrees=yes``, ``endheader``, then a tab-separated header row
``time <columns>`` and one row per frame. The columns are the joint-angle CSV's angle columns,
named as there (interfaces.md): angles in degrees, the root translation in mm (its column name
says so; OpenSim models in metres need it scaled). A frame before tracking started is ``NaN``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from handtrack.disk.atomic import atomic_path
from handtrack.model.layout import ANGLE_COLUMNS, ARCH_COLUMNS

MOT_COLUMNS = ("time",) + ANGLE_COLUMNS[2:-1]  # frame and n_missing are not coordinates


def mot_columns(arch: bool) -> tuple[str, ...]:
    """The .mot's columns: time, the angle columns, the palm arch's two where the joint-angle CSV has them."""
    return MOT_COLUMNS + (ARCH_COLUMNS if arch else ())


def write_mot_rows(
    path: str | Path, rows: Iterable[list[str]], n_rows: int, name: str = "HandTrack", arch: bool = False
) -> None:
    """Write ``n_rows`` rows of text cells (time, then the angle columns; "" = missing) as a .mot, atomically."""
    columns = mot_columns(arch)
    with atomic_path(path) as tmp, tmp.open("w", newline="\n") as fh:
        fh.write(f"{name}\nversion=1\nnRows={n_rows}\nnColumns={len(columns)}\ninDegrees=yes\nendheader\n")
        fh.write("\t".join(columns) + "\n")
        written = 0
        for cells in rows:
            fh.write("\t".join(c if c else "NaN" for c in cells) + "\n")
            written += 1
        if written != n_rows:
            raise ValueError(f"{path}: {written} rows written, the header says {n_rows}")


def angles_csv_to_mot(angles_csv: str | Path, mot_path: str | Path, name: str | None = None) -> int:
    """Turn a joint-angle CSV of interfaces.md into a .mot, line by line (bounded memory); returns the rows."""
    angles_csv = Path(angles_csv)
    with angles_csv.open() as fh:
        header = fh.readline().rstrip("\n").split(",")
        n_rows = sum(1 for line in fh if line.strip())
    if tuple(header[: len(ANGLE_COLUMNS)]) != ANGLE_COLUMNS:
        raise ValueError(f"{angles_csv}: not a joint-angle CSV (columns are not those of interfaces.md)")
    arch = set(ARCH_COLUMNS) <= set(header)
    keep = [header.index(c if c != "time" else "time_s") for c in mot_columns(arch)]

    def rows():
        with angles_csv.open() as fh:
            fh.readline()
            for line in fh:
                if line.strip():
                    cells = line.rstrip("\n").split(",")
                    yield [cells[i] for i in keep]

    write_mot_rows(mot_path, rows(), n_rows, name or angles_csv.stem, arch)
    return n_rows


def read_mot(path: str | Path) -> tuple[dict[str, str], list[str], list[list[float]]]:
    """(header key=value pairs, column names, rows as floats) of a .mot: for tests and round trips."""
    lines = Path(path).read_text().splitlines()
    end = lines.index("endheader")
    meta = dict(line.split("=", 1) for line in lines[1:end] if "=" in line)
    columns = lines[end + 1].split("\t")
    return meta, columns, [[float(c) for c in line.split("\t")] for line in lines[end + 2 :] if line]
