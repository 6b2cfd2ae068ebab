"""Stream pieces that need no network: channel layouts, the ring buffer, recording and recovery."""

from __future__ import annotations

import numpy as np
import pytest

from handtrack.io import read_trial
from handtrack.io.markerdata import TrialFormatError
from handtrack.model.layout import MARKER_LABELS
from handtrack.streaming.channels import ChannelDesc, parse_layout, protocol_index
from handtrack.streaming.recorder import Recorder, frames_from_timestamps, partial_dir, read_partial, recover
from handtrack.streaming.ring import RingBuffer


def _xdf(markers, unit="millimeters"):
    return [ChannelDesc(f"{m}_{a}", m, f"Position{a}", unit) for m in markers for a in "XYZ"]


@pytest.mark.parametrize(
    "style",
    [
        lambda m, a: ChannelDesc(label=f"{m}_{a}"),
        lambda m, a: ChannelDesc(label=f"{m}.{a.lower()}"),
        lambda m, a: ChannelDesc(label=f"{m} {a}"),
        lambda m, a: ChannelDesc(label=f"{m}:{a}"),
        lambda m, a: ChannelDesc(label=f"{m}{a.lower()}"),
        lambda m, a: ChannelDesc(marker=m, type=f"Position{a}"),
    ],
    ids=["underscore", "dot-lower", "space", "colon", "suffix", "xdf-marker-type"],
)
def test_label_conventions(style):
    markers = ["WR1", "I_TIP", "T_TM"]
    # channels deliberately not in x, y, z order for the last marker
    chans = [style(m, a) for m in markers[:2] for a in "XYZ"] + [style("T_TM", a) for a in "ZXY"]
    lay = parse_layout(chans, 9, "s")
    assert lay.labels == tuple(markers)
    np.testing.assert_array_equal(lay.index, [[0, 1, 2], [3, 4, 5], [7, 8, 6]])
    sample = np.arange(9.0)[None]
    np.testing.assert_array_equal(lay.to_points(sample)[0, 2], [7, 8, 6])


def test_units_in_metres_are_scaled():
    lay = parse_layout(_xdf(["A"], "meters"), 3, "s")
    np.testing.assert_allclose(lay.to_points(np.array([[0.1, 0.2, 0.3]])), [[[100, 200, 300]]])


@pytest.mark.parametrize(
    "chans, n, message",
    [
        (_xdf(["A", "B"]), 7, "7 channels is not three per marker"),
        ([], 6, "describes no channels"),
        (_xdf(["A"]) + [ChannelDesc(), ChannelDesc(), ChannelDesc()], 6, "channel 4 has no label"),
        (_xdf(["A"])[:2] + _xdf(["B"]) + [ChannelDesc("A_Y")], 6, "marker 'A' has two Y channels"),
        (
            _xdf(["A"])[:2] + [ChannelDesc("B_X"), ChannelDesc("B_Y"), ChannelDesc("B_Z"), ChannelDesc("C_X")],
            6,
            "without all of X, Y and Z: A, C",
        ),
        (_xdf(["A"], "furlongs"), 3, "unknown unit 'furlongs'"),
        (_xdf(["A"]) + _xdf(["B"], "meters"), 6, "different units"),
    ],
    ids=["count", "no-desc", "unlabelled", "duplicate-axis", "incomplete", "unit", "mixed-units"],
)
def test_bad_layouts_are_named(chans, n, message):
    with pytest.raises(TrialFormatError, match=message):
        parse_layout(chans, n, "LSL stream 'x'")


def test_protocol_mapping_and_missing_labels():
    labels = tuple(f"Sub1:{lab}" for lab in MARKER_LABELS[::-1])  # Vicon prefix, reversed order
    idx = protocol_index(labels, MARKER_LABELS, {}, "s")
    assert [labels[i] for i in idx] == [f"Sub1:{lab}" for lab in MARKER_LABELS]
    renamed = ("bracelet1",) + MARKER_LABELS[1:]
    idx = protocol_index(renamed, MARKER_LABELS, {"bracelet1": "WR1"}, "s")
    assert idx[0] == 0
    with pytest.raises(TrialFormatError, match="lacks protocol marker.* L_TIP"):
        protocol_index(MARKER_LABELS[:-1], MARKER_LABELS, {}, "s")
    with pytest.raises(TrialFormatError, match="both map to 'WR1'"):
        protocol_index(("WR1",) + MARKER_LABELS[1:] + ("x",), MARKER_LABELS, {"x": "WR1"}, "s")


def test_ring_buffer_wraps_in_order():
    ring = RingBuffer(5, 2)
    for start in range(0, 12, 3):
        ring.extend(np.arange(start, start + 3)[:, None] * [1, 10])
    rows, total = ring.latest()
    assert total == 12
    np.testing.assert_array_equal(rows[:, 0], [7, 8, 9, 10, 11])
    rows, _ = ring.latest(2)
    np.testing.assert_array_equal(rows[:, 1], [100, 110])
    ring.extend(np.zeros((9, 2)))  # more than the capacity at once
    assert ring.latest()[0].shape == (5, 2) and ring.total == 21


def test_gaps_become_nan_frames():
    ts = np.array([0, 1, 2, 5, 6, 6.9, 8]) / 100.0  # 2 samples lost after the third; jitter kept
    frames, gaps = frames_from_timestamps(ts, 100.0)
    np.testing.assert_array_equal(frames, [0, 1, 2, 5, 6, 7, 8])
    assert gaps == 1


def test_recording_survives_a_torn_write_and_recovers(tmp_path):
    data = read_trial("sample_data/pinch.c3d")
    pts = data.points[:300]
    ts = 1000.0 + np.arange(300) / data.rate_hz
    out = tmp_path / "calib_live.c3d"
    rec = Recorder(out, data.labels, data.rate_hz, {"name": "test"})
    for s in range(0, 300, 64):
        rec.append(ts[s : s + 64], pts[s : s + 64])
    rec.abandon()  # the process "dies" here ...
    with open(partial_dir(out) / "samples.bin", "ab") as fh:
        fh.write(b"\x00" * 100)  # ... in the middle of writing a row
    header, got_ts, got = read_partial(partial_dir(out))
    assert header["labels"] == list(data.labels) and len(got_ts) == 300
    with pytest.raises(FileExistsError, match="unfinished recording"):
        Recorder(out, data.labels, data.rate_hz)
    info = recover(partial_dir(out), out)
    assert (info.samples, info.frames, info.gaps) == (300, 300, 0)
    assert not partial_dir(out).exists()
    back = read_trial(out)
    assert back.labels == data.labels and back.rate_hz == data.rate_hz
    np.testing.assert_array_equal(np.isnan(back.points), np.isnan(pts))
    np.testing.assert_allclose(back.points, pts, atol=1e-3, equal_nan=True)  # C3D float32
    stamps = np.genfromtxt(info.timestamps, delimiter=",", skip_header=1)
    np.testing.assert_allclose(stamps[:, 1], ts, atol=1e-6)


def test_empty_recording_leaves_nothing(tmp_path):
    rec = Recorder(tmp_path / "x.c3d", ("A",), 100.0)
    assert rec.finish() is None
    assert list(tmp_path.iterdir()) == []


def test_a_recording_in_progress_is_not_recovered_from_under_its_writer(tmp_path):
    """Opening the session in a second window while it records must not move the live files away."""
    from handtrack.streaming.live import RowWriter
    from handtrack.streaming.recorder import recover_unfinished

    rec = Recorder(tmp_path / "live_1.c3d", ("A",), 100.0, {"name": "s"})
    rec.append(np.arange(5) / 100.0, np.zeros((5, 1, 3)))
    (tmp_path / "live").mkdir()
    rows = RowWriter(tmp_path / "live" / "a.csv", ("frame",))
    rows.write("0\n")
    rows.flush(0.0)
    assert recover_unfinished(tmp_path) == []  # both still being written
    assert partial_dir(tmp_path / "live_1.c3d").exists() and rows.partial.exists()
    rec.abandon()  # the writer dies (its lock goes with it) ...
    rows._fh.close()
    lines = recover_unfinished(tmp_path)  # ... and then they are recovered
    assert lines[0].startswith("recovered 5 samples") and lines[1].startswith("recovered 1 rows")


@pytest.mark.parametrize("hand", ["right", "left"])
def test_live_makes_the_hand_check_that_track_makes(hand, tmp_path):
    """A stream of the other hand than the model's stops after the first 2 s with the reason, writing nothing
    more; the model's own hand tracks on."""
    from handtrack.io import read_trial
    from handtrack.model.params import HandModel
    from handtrack.streaming.live import HAND_CHECK_S, LiveTracker

    data = read_trial("sample_data/pinch.c3d")  # a right hand
    model = HandModel.load("sample_data/truth/model.json")
    model = HandModel.from_dict({**model.to_dict(), "hand": hand})
    live = LiveTracker(model, data.labels, data.rate_hz, angles_csv=tmp_path / "a.csv", source="LSL stream 'x'")
    block = 60
    for start in range(0, 6 * block, block):
        live(np.arange(start, start + block) / data.rate_hz, data.points[start : start + block])
    live.close(complete=False)
    if hand == "right":
        assert live.failure is None and live.samples == 6 * block
    else:
        assert live.failure is not None and "another hand" in live.failure and "LSL stream 'x'" in live.failure
        assert live.samples <= HAND_CHECK_S * data.rate_hz  # stopped at the check: nothing tracked after it
