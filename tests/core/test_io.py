"""Trial IO: exact round trips and one clear error per kind of bad input."""

from __future__ import annotations

import json
import struct

import ezc3d
import numpy as np
import pytest

from handtrack.io import MarkerData, TrialFormatError, read_trial, write_trial
from handtrack.io.c3d import read_c3d
from handtrack.model.layout import MARKER_LABELS


def _data(rng, n=80, labels=MARKER_LABELS) -> MarkerData:
    pts = rng.normal(0.0, 80.0, (n, len(labels), 3)) + 300.0
    pts = pts.astype(np.float32).astype(np.float64)  # C3D stores 4-byte floats
    pts[5:9, 3] = np.nan
    pts[20, 10] = np.nan
    return MarkerData(tuple(labels), 120.0, pts, "test")


@pytest.mark.parametrize("ext", ["c3d", "csv", "trc"])
def test_round_trip_exact(tmp_path, rng, ext):
    data = _data(rng)
    path = tmp_path / f"t.{ext}"
    write_trial(data, path)
    back = read_trial(path)
    assert back.labels == data.labels
    assert back.rate_hz == pytest.approx(120.0, abs=1e-9)
    assert np.array_equal(np.isnan(back.points), np.isnan(data.points))
    assert np.nanmax(np.abs(back.points - data.points)) <= 1e-6
    # and a second pass changes nothing at all
    write_trial(back, tmp_path / f"u.{ext}")
    again = read_trial(tmp_path / f"u.{ext}")
    assert np.nanmax(np.abs(again.points - back.points)) <= 1e-6


def test_c3d_reads_with_plain_ezc3d(tmp_path, rng):
    data = _data(rng)
    write_trial(data, tmp_path / "t.c3d")
    c = ezc3d.c3d(str(tmp_path / "t.c3d"))
    assert tuple(c["parameters"]["POINT"]["LABELS"]["value"]) == MARKER_LABELS
    assert c["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"
    assert np.allclose(c["data"]["points"][:3, 0, :].T, data.points[:, 0], atol=1e-6)
    # missing samples carry a negative residual, as the C3D convention says
    assert (c["data"]["meta_points"]["residuals"][0, 3, 5:9] < 0).all()


def test_c3d_in_metres_is_converted(tmp_path, rng):
    data = _data(rng)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [200.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(data.labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    arr = np.ones((4, len(data.labels), data.n_frames))
    arr[:3] = np.transpose(data.points / 1000.0, (2, 1, 0))
    c["data"]["points"] = arr
    c.write(str(tmp_path / "m.c3d"))
    back = read_c3d(tmp_path / "m.c3d")
    assert back.rate_hz == 200.0
    assert np.nanmax(np.abs(back.points - data.points)) < 1e-3  # float32 metres: ~30 nm resolution


def test_label_map_and_selection(rng):
    theirs = tuple(f"X{lab}" for lab in MARKER_LABELS) + ("ELBOW",)
    data = _data(rng, labels=theirs)
    mapping = {f"X{lab}": lab for lab in MARKER_LABELS}
    sel = data.select(label_map=mapping)
    assert sel.labels == MARKER_LABELS
    assert np.array_equal(sel.points, data.points[:, :24], equal_nan=True)


def _err(fn, *args, **kw) -> str:
    with pytest.raises(TrialFormatError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_bad_c3d_files(tmp_path, rng):
    write_trial(_data(rng), tmp_path / "good.c3d")
    raw = (tmp_path / "good.c3d").read_bytes()
    (tmp_path / "trunc.c3d").write_bytes(raw[: len(raw) - 3000])
    assert "truncated" in _err(read_trial, tmp_path / "trunc.c3d")
    (tmp_path / "junk.c3d").write_bytes(b"this is not motion capture" * 40)
    assert "not a C3D file" in _err(read_trial, tmp_path / "junk.c3d")
    (tmp_path / "empty.c3d").write_bytes(b"")
    assert "empty file" in _err(read_trial, tmp_path / "empty.c3d")


def _patch_c3d_rate(raw: bytes, rate: float) -> bytes:
    """Overwrite the header rate and the POINT:RATE parameter (ezc3d refuses to write a zero rate)."""
    buf = bytearray(raw)
    struct.pack_into("<f", buf, 20, rate)
    at = buf.index(b"RATE", 512) + 4  # parameter record: name, offset(2), type(1), ndims(1), dims, data
    assert buf[at + 2] == 4  # float
    struct.pack_into("<f", buf, at + 4 + buf[at + 3], rate)
    return bytes(buf)


def test_c3d_zero_rate(tmp_path, rng):
    write_trial(_data(rng), tmp_path / "good.c3d")
    (tmp_path / "r.c3d").write_bytes(_patch_c3d_rate((tmp_path / "good.c3d").read_bytes(), 0.0))
    assert "POINT:RATE" in _err(read_trial, tmp_path / "r.c3d")


def _write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")


def test_bad_csv_files(tmp_path, rng):
    header = ["frame", "time_s", "A_x", "A_y", "A_z", "B_x", "B_y", "B_z"]
    good = [[i, i / 100, 100 + i, 200, 300, 150, 250, 350] for i in range(10)]
    _write_csv(tmp_path / "ok.csv", header, good)
    assert read_trial(tmp_path / "ok.csv").rate_hz == 100.0
    bad = [r[:] for r in good]
    bad[4][5] = "abc"
    _write_csv(tmp_path / "cell.csv", header, bad)
    msg = _err(read_trial, tmp_path / "cell.csv")
    assert "line 6" in msg and "'B_x'" in msg and "'abc'" in msg
    _write_csv(tmp_path / "dup.csv", header[:5] + ["A_x", "A_y", "A_z"], good)
    assert "duplicate marker label(s) A" in _err(read_trial, tmp_path / "dup.csv")
    metres = [[i, i / 100, 0.1, 0.2, 0.3, 0.15, 0.25, 0.35] for i in range(10)]
    _write_csv(tmp_path / "metres.csv", header, metres)
    assert "look like metres" in _err(read_trial, tmp_path / "metres.csv")
    (tmp_path / "empty.csv").write_text("")
    assert "empty file" in _err(read_trial, tmp_path / "empty.csv")
    _write_csv(tmp_path / "norate.csv", header[2:], [r[2:] for r in good])
    assert "--rate" in _err(read_trial, tmp_path / "norate.csv")
    assert read_trial(tmp_path / "norate.csv", rate_hz=50).rate_hz == 50.0
    zero = [r[:] for r in good]
    for r in zero:
        r[1] = 0.0
    _write_csv(tmp_path / "zerorate.csv", header, zero)
    assert "sampling rate" in _err(read_trial, tmp_path / "zerorate.csv")
    text = (tmp_path / "ok.csv").read_text()
    (tmp_path / "cut.csv").write_text(text[: text.rindex(",")])  # last row cut mid-way
    assert "truncated" in _err(read_trial, tmp_path / "cut.csv")


def test_bad_trc(tmp_path, rng):
    write_trial(_data(rng, n=30), tmp_path / "t.trc")
    lines = (tmp_path / "t.trc").read_text().splitlines()
    (tmp_path / "cut.trc").write_text("\n".join(lines[:-5]) + "\n")
    assert "truncated" in _err(read_trial, tmp_path / "cut.trc")
    lines[2] = "0\t0\t30\t24\tmm\t0\t1\t30"
    (tmp_path / "zero.trc").write_text("\n".join(lines) + "\n")
    assert "DataRate" in _err(read_trial, tmp_path / "zero.trc")


def test_missing_and_dead_labels(rng):
    data = _data(rng, labels=MARKER_LABELS[:-1])
    assert "missing required marker label(s): L_TIP" in _err(data.select)
    data = _data(rng)
    data.points[:, MARKER_LABELS.index("R_PIP")] = np.nan
    assert "missing in every frame: R_PIP" in _err(data.select)
    mapped = _data(rng, labels=("A",) + MARKER_LABELS[1:])
    assert "both map to 'WR2'" in _err(mapped.select, label_map={"A": "WR2"})


def test_unknown_type_and_missing_file(tmp_path):
    (tmp_path / "x.json").write_text(json.dumps({}))
    assert "unknown trial type" in _err(read_trial, tmp_path / "x.json")
    assert "file not found" in _err(read_trial, tmp_path / "nope.c3d")


def test_failed_write_leaves_nothing(tmp_path):
    from handtrack.disk.atomic import atomic_path

    target = tmp_path / "out.csv"
    target.write_text("previous result")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half a fi")
        raise RuntimeError("disk full")
    assert target.read_text() == "previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_c3d_with_more_frames_than_the_header_counts(tmp_path, rng):
    """ezc3d stops at 65,535 frames (a 16-bit header field); the reader must not lose the rest."""
    n = 70_000
    pts = np.repeat(rng.normal(300.0, 80.0, (1, 24, 3)).astype(np.float32).astype(float), n, axis=0)
    pts[:, 0, 0] += np.arange(n)  # every frame distinct
    write_trial(MarkerData(MARKER_LABELS, 120.0, pts, "long"), tmp_path / "long.c3d")
    back = read_trial(tmp_path / "long.c3d")
    assert back.n_frames == n  # and no padding frames
    assert np.nanmax(np.abs(back.points - pts.astype(np.float32))) == 0.0


@pytest.mark.parametrize("name", ["calibration.c3d", "pinch.c3d", "grasp.c3d"])
def test_own_c3d_reader_equals_ezc3d(name):
    """read_c3d uses its own reader for float files; it must give exactly what ezc3d gives."""
    from tests.conftest import SAMPLE

    ours = read_trial(SAMPLE / name)
    c = ezc3d.c3d(str(SAMPLE / name))
    theirs = np.transpose(c["data"]["points"][:3], (2, 1, 0))
    theirs[np.transpose(c["data"]["meta_points"]["residuals"][0], (1, 0)) < 0] = np.nan
    assert ours.labels == tuple(c["parameters"]["POINT"]["LABELS"]["value"])
    assert ours.rate_hz == c["parameters"]["POINT"]["RATE"]["value"][0]
    np.testing.assert_array_equal(ours.points, theirs)


def test_mot_follows_opensims_layout(tmp_path):
    """OpenSim's Storage layout: name, version=1, nRows, nColumns (time included), inDegrees=yes, endheader,
    a tab-separated header row starting with 'time', then the rows; a frame not yet tracked is NaN."""
    from handtrack.cli import main
    from handtrack.io.mot import MOT_COLUMNS, read_mot
    from handtrack.io.results import read_angles_csv

    a, m = tmp_path / "a.csv", tmp_path / "pinch.mot"
    args = ["track", "sample_data/truth/model.json", "sample_data/pinch.c3d", "-o", str(a), "--mot", str(m)]
    assert main(args) == 0
    lines = m.read_text().split("\n")
    assert lines[:6] == ["pinch", "version=1", f"nRows={len(read_angles_csv(a))}", "nColumns=30", "inDegrees=yes",
                         "endheader"]  # fmt: skip
    assert lines[6].split("\t") == list(MOT_COLUMNS) and MOT_COLUMNS[1] == "root_tx_mm"
    meta, columns, rows = read_mot(m)
    angles = read_angles_csv(a)
    assert all(len(r) == 30 for r in rows)
    np.testing.assert_allclose(np.array(rows), angles[:, 1:-1], atol=1e-9, equal_nan=True)
    # the smoothed path writes it too
    assert main(args[:-2] + ["--mot", str(m), "--smooth"]) == 0
    assert int(read_mot(m)[0]["nRows"]) == len(angles)


def test_the_marker_noise_is_read_from_the_trial_itself():
    """``MarkerData.noise_sd_mm``: white noise of a known SD on a smooth 1.5 Hz, 40 mm motion at 120 Hz, with a
    60-frame gap and a 30 mm glitch, reads within 5 % of that SD (the motion adds 0.02 mm to a third difference
    whose noise is 0.45 mm at the smallest SD); too short a trial reads NaN. ``MarkerData.decimated``: every
    2nd frame at half the rate, whose noise reads the same."""
    rng = np.random.default_rng(3)
    t = np.arange(1200) / 120.0
    motion = 40.0 * np.sin(2 * np.pi * 1.5 * t)[:, None, None] * np.array([1.0, 0.5, 0.2])
    motion = motion + rng.uniform(-100.0, 100.0, (1, 6, 3))
    labels = tuple(f"m{i}" for i in range(6))
    for sd in (0.1, 0.4, 0.8):
        pts = motion + rng.normal(0.0, sd, motion.shape)
        pts[100:160, 2] = np.nan
        pts[500, 4] += 30.0
        assert MarkerData(labels, 120.0, pts).noise_sd_mm() == pytest.approx(sd, rel=0.05)
    assert np.isnan(MarkerData(labels, 120.0, pts[:4]).noise_sd_mm())
    slow = MarkerData(labels, 120.0, pts).decimated(2)  # a 60 Hz camera on the same motion reads the same noise
    assert slow.rate_hz == 60.0 and slow.n_frames == 600 and slow.noise_sd_mm() == pytest.approx(0.8, rel=0.05)
    np.testing.assert_array_equal(slow.points, pts[::2])
    with pytest.raises(ValueError, match="decimation step"):
        MarkerData(labels, 120.0, pts).decimated(0)
