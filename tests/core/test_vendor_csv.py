"""OptiTrack Motive and Vicon Nexus CSV exports, written here from the vendors' documented layouts.

Each file is read by ``read_trial`` without being told its format, and must give the right labels,
rate and millimetres (the truth is the trial the file was written from).
"""

from __future__ import annotations

import numpy as np
import pytest

from handtrack.io import read_trial
from handtrack.io.markerdata import MarkerData, TrialFormatError
from tests.conftest import SAMPLE


@pytest.fixture(scope="module")
def trial() -> MarkerData:
    data = read_trial(SAMPLE / "pinch.c3d")
    return MarkerData(data.labels, data.rate_hz, data.points[:60], "pinch-head")


def _cells(p: np.ndarray, scale: float) -> list[str]:
    return ["" if not np.isfinite(v) else f"{v * scale:.6f}" for v in p]


def motive_text(data: MarkerData, version: str, units: str | None, scale: float) -> str:
    """Motive's layout: metadata line, blank line, Type/Name/ID/kind rows, 'Frame,Time,X,Y,Z', frames.

    A rigid body (rotation quaternion, position, mean marker error) comes first, as Motive writes
    assets before their markers; an unlabelled marker comes last.
    """
    meta = [
        "Format Version", version, "Take Name", "Take 2026-12-15 01.02.03 PM", "Capture Frame Rate",
        f"{data.rate_hz:.6f}", "Export Frame Rate", f"{data.rate_hz:.6f}", "Capture Start Time",
        "2026-12-15 01.02.03.456 PM", "Total Frames in Take", str(data.n_frames), "Total Exported Frames",
        str(data.n_frames), "Rotation Type", "Quaternion",
    ]  # fmt: skip
    if units:
        meta += ["Length Units", units, "Coordinate Space", "Global"]
    types, names, ids, kinds, axes = ["", "Type"], ["", "Name"], ["", "ID"], ["", ""], ["Frame", "Time (Seconds)"]
    for k, a in enumerate("XYZWXYZ"):
        types.append("Rigid Body")
        names.append("Hand")
        ids.append("1")
        kinds.append("Rotation" if k < 4 else "Position")
        axes.append(a)
    types.append("Rigid Body")
    names.append("Hand")
    ids.append("1")
    kinds.append("Mean Marker Error")
    axes.append("")
    for lab in (*data.labels, "Unlabeled 1000"):
        for a in "XYZ":
            types.append("Marker")
            names.append(f"Hand:{lab}" if lab != "Unlabeled 1000" else lab)
            ids.append("1")
            kinds.append("Position")
            axes.append(a)
    lines = [",".join(meta), "", ",".join(types), ",".join(names), ",".join(ids), ",".join(kinds), ",".join(axes)]
    for t in range(data.n_frames):
        row = [str(t), f"{t / data.rate_hz:.6f}", "0", "0", "0", "1", "0.1", "0.2", "0.3", "0.0004"]
        for m in range(len(data.labels)):
            row += _cells(data.points[t, m], scale)
        row += ["", "", ""]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def nexus_text(data: MarkerData) -> str:
    """Nexus: a Devices block, a blank line, then Trajectories / rate / Subject:Marker / X,Y,Z / units / frames."""
    lines = ["Devices", "1000", ",,Force Plate 1 - Force,,", "Frame,Sub Frame,Fx,Fy,Fz", ",,N,N,N", "1,0,1,2,3", ""]
    names = ["", ""]
    for lab in data.labels:
        names += [f"Subject01:{lab}", "", ""]
    lines += ["Trajectories", f"{data.rate_hz:g}", ",".join(names)]
    lines.append(",".join(["Frame", "Sub Frame"] + ["X", "Y", "Z"] * len(data.labels)))
    lines.append(",".join(["", ""] + ["mm"] * 3 * len(data.labels)))
    for t in range(data.n_frames):
        row = [str(t + 1), "0"]
        for m in range(len(data.labels)):
            row += _cells(data.points[t, m], 1.0)
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(
    "version, units, scale",
    [("1.1", None, 1e-3), ("1.23", "Millimeters", 1.0), ("1.23", "Meters", 1e-3)],
    ids=["motive-1.1-metres", "motive-current-mm", "motive-current-metres"],
)
def test_motive_csv_is_read_by_content_in_mm(trial, tmp_path, version, units, scale):
    path = tmp_path / "take.csv"
    path.write_text(motive_text(trial, version, units, scale))
    got = read_trial(path)
    assert got.labels == trial.labels + ("Unlabeled 1000",)
    assert got.rate_hz == pytest.approx(trial.rate_hz)
    assert got.meta["format"] == f"OptiTrack Motive CSV {version}"
    np.testing.assert_allclose(got.points[:, :-1], trial.points, atol=2e-3, equal_nan=True)
    assert np.isnan(got.points[:, -1]).all()
    assert got.select(trial.labels).n_frames == trial.n_frames  # the protocol markers, for tracking


def test_nexus_trajectories_csv_is_read_by_content(trial, tmp_path):
    path = tmp_path / "nexus.csv"
    path.write_text(nexus_text(trial))
    got = read_trial(path)
    assert got.labels == trial.labels and got.rate_hz == pytest.approx(trial.rate_hz)
    assert got.first_frame == 1 and got.meta["format"] == "Vicon Nexus CSV (Trajectories)"
    np.testing.assert_allclose(got.points, trial.points, atol=2e-6, equal_nan=True)


def test_nexus_in_metres_is_converted(trial, tmp_path):
    text = nexus_text(trial).replace(",mm", ",m")
    rows = text.splitlines()
    start = rows.index("Trajectories") + 5
    for i in range(start, len(rows)):
        cells = rows[i].split(",")
        rows[i] = ",".join(cells[:2] + [c if not c else f"{float(c) / 1000:.9f}" for c in cells[2:]])
    path = tmp_path / "nexus_m.csv"
    path.write_text("\n".join(rows) + "\n")
    np.testing.assert_allclose(read_trial(path).points, trial.points, atol=1e-5, equal_nan=True)


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda t: t.replace("Export Frame Rate,120", "Export Frame Rate,x").replace("Capture Frame Rate,120", "C,x"),
         "without a frame rate"),
        (lambda t: "\n".join(t.splitlines()[:-1] + [t.splitlines()[-1][:40]]) + "\n", "fields, the header has"),
        (lambda t: t.replace("Length Units,Millimeters", "Length Units,Furlongs"), "unknown length unit 'Furlongs'"),
        (lambda t: t.replace("Frame,Time (Seconds)", "Frumble,Time"), "without its 'Frame,Time,X,Y,Z' header row"),
    ],
    ids=["no-rate", "truncated", "bad-units", "no-header"],
)  # fmt: skip
def test_broken_motive_files_say_what_is_wrong(trial, tmp_path, mangle, message):
    path = tmp_path / "take.csv"
    path.write_text(mangle(motive_text(trial, "1.23", "Millimeters", 1.0)))
    with pytest.raises(TrialFormatError, match=message):
        read_trial(path)
