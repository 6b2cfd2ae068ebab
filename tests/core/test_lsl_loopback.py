"""Real LSL over loopback: replay trials, record, lose the source or the recorder, track live.

Sources run either in a thread (when the test needs their start time) or as a separate
``handtrack stream`` process (when the test kills them). Every stream name is unique to its test.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pylsl
import pytest

from handtrack.io import read_trial
from handtrack.io.c3d import write_c3d
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.results import read_angles_csv
from handtrack.model.layout import ANGLE_COLUMNS, MARKER_LABELS
from handtrack.model.params import HandModel
from handtrack.streaming.live import LiveTracker
from handtrack.streaming.lsl import find_marker_streams
from handtrack.streaming.recorder import Recorder, partial_dir, read_partial, recover
from handtrack.streaming.replay import replay
from handtrack.streaming.source import MarkerSource
from handtrack.tracking.api import track

SAMPLE = Path("sample_data")
RATE_SCALE = 4.0  # 120 Hz trials go out at 480 Hz: the tests take a quarter of real time


def _name(tag: str) -> str:
    return f"ht-test-{tag}-{uuid.uuid4().hex[:8]}"


@pytest.fixture(scope="module")
def pinch():
    data = read_trial(SAMPLE / "pinch.c3d")
    return MarkerData(data.labels, data.rate_hz, data.points[:1200], "pinch-head")


@pytest.fixture(scope="module")
def model():
    return HandModel.load(SAMPLE / "truth" / "model.json")


def _thread_replay(data, name, **kw):
    started: dict[str, float] = {}
    th = threading.Thread(
        target=replay,
        args=(data, name, RATE_SCALE),
        kwargs={"on_start": lambda t0: started.setdefault("t0", t0), "wait_for_consumer_s": 20.0, **kw},
        daemon=True,
    )
    th.start()
    return th, started


def _source(name, **kw) -> MarkerSource:
    found = find_marker_streams(5.0, name=name)
    assert found, f"stream {name} not found"
    return MarkerSource(found[0], **kw)


def _spawn_stream(path: Path, name: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "handtrack", "stream", str(path), "--name", name, "--rate-scale", str(RATE_SCALE)]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def test_recording_equals_source_sample_for_sample(pinch, tmp_path):
    name = _name("rec")
    th, started = _thread_replay(pinch, name)
    src = _source(name, give_up_s=1.0)
    layout = src.open()
    assert layout.labels == pinch.labels
    rec = Recorder(tmp_path / "rec.c3d", layout.labels, src.summary.rate_hz, {"name": name})
    src.consumers.append(rec.append)
    src.start()
    th.join(30)
    src.wait(10)
    info = rec.finish()
    events = [e.kind for e in src.drain_events()]
    assert info.samples == pinch.n_frames and info.gaps == 0 and src.gap_samples == 0
    assert "connected" in events and "ended" in events
    back = read_trial(info.c3d)
    np.testing.assert_array_equal(np.isnan(back.points), np.isnan(pinch.points))  # the file's dropouts, kept
    np.testing.assert_allclose(back.points, pinch.points, atol=1e-3, equal_nan=True)  # float32 on the wire
    stamps = np.genfromtxt(info.timestamps, delimiter=",", skip_header=1)[:, 1]
    expected = started["t0"] + np.arange(pinch.n_frames) / (pinch.rate_hz * RATE_SCALE)
    assert np.abs(stamps - expected).max() < 1e-3


def test_source_killed_mid_stream_keeps_data_and_resumes(pinch, tmp_path):
    trial = tmp_path / "head.c3d"
    write_c3d(pinch, trial)
    name = _name("kill")
    proc = _spawn_stream(trial, name)
    try:
        src = _source(name, ended_after_s=1.0)
        layout = src.open()
        rec = Recorder(tmp_path / "rec.c3d", layout.labels, src.summary.rate_hz, {"name": name})
        src.consumers.append(rec.append)
        src.start()
        deadline = time.monotonic() + 10
        while src.received < 300 and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 10
        while src.state != "lost" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert src.state == "lost"
        kept = src.received
        assert 300 <= kept < pinch.n_frames
        lost = [e for e in src.drain_events() if e.kind == "lost"]
        assert lost and "everything received is kept" in lost[0].message
        # what arrived is on disk already, before anything is finished
        _, _, on_disk = read_partial(partial_dir(tmp_path / "rec.c3d"))
        np.testing.assert_allclose(on_disk, pinch.points[:kept], atol=1e-3, equal_nan=True)

        proc = _spawn_stream(trial, name)  # a source with the same name returns
        deadline = time.monotonic() + 20
        while src.received < kept + pinch.n_frames and time.monotonic() < deadline:
            time.sleep(0.05)
        assert src.state == "running"
        assert any(e.kind == "back" for e in src.drain_events())
        src.stop()
        info = rec.finish()
    finally:
        proc.kill()
        proc.wait()
    assert info.samples == kept + pinch.n_frames
    back = read_trial(info.c3d)
    assert info.gaps == 1 and back.n_frames > info.samples  # the outage is NaN frames, so time stays true
    np.testing.assert_allclose(back.points[:kept], pinch.points[:kept], atol=1e-3, equal_nan=True)
    np.testing.assert_allclose(back.points[-pinch.n_frames :], pinch.points, atol=1e-3, equal_nan=True)


RECORDER_SCRIPT = """
import sys, time
from handtrack.streaming.lsl import find_marker_streams
from handtrack.streaming.recorder import Recorder
from handtrack.streaming.source import MarkerSource
src = MarkerSource(find_marker_streams(5.0, name=sys.argv[1])[0])
lay = src.open()
rec = Recorder(sys.argv[2], lay.labels, src.summary.rate_hz, {"name": sys.argv[1]})
src.consumers.append(rec.append)
src.start()
print("recording", flush=True)
time.sleep(60)
"""


def test_recorder_killed_mid_recording_is_recovered(pinch, tmp_path):
    trial = tmp_path / "head.c3d"
    write_c3d(pinch, trial)
    name = _name("crash")
    out = tmp_path / "calibration_live.c3d"
    stream = _spawn_stream(trial, name)
    recorder = subprocess.Popen(
        [sys.executable, "-c", RECORDER_SCRIPT, name, str(out)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL
    )
    try:
        assert recorder.stdout.readline().strip() == b"recording"
        time.sleep(1.0)  # about 480 samples in
        os.kill(recorder.pid, signal.SIGKILL)
        recorder.wait()
    finally:
        stream.kill()
        stream.wait()
        recorder.kill()
        recorder.wait()
        recorder.stdout.close()
    bin_path = partial_dir(out) / "samples.bin"
    written = bin_path.stat().st_size // (8 * (1 + 3 * len(pinch.labels)))
    assert written > 100
    info = recover(partial_dir(out), out)  # what the next start does
    assert info.samples == written
    back = read_trial(out)
    np.testing.assert_allclose(back.points, pinch.points[:written], atol=1e-3, equal_nan=True)


def test_live_tracking_matches_offline_and_publishes(pinch, model, tmp_path):
    name = _name("live")
    th, _ = _thread_replay(pinch, name)
    src = _source(name, give_up_s=1.0)
    layout = src.open()
    live = LiveTracker(
        model, layout.labels, src.summary.rate_hz / RATE_SCALE, angles_csv=tmp_path / "a.csv", publish=name + "-angles"
    )
    # another program listening to our joint angles
    out_info = pylsl.resolve_byprop("name", name + "-angles", 1, 5.0)[0]
    listener = pylsl.StreamInlet(out_info, processing_flags=pylsl.proc_clocksync)
    full = listener.info(5.0)
    ch = full.desc().child("channels").child("channel")
    labels = []
    while not ch.empty():
        labels.append(ch.child_value("label"))
        ch = ch.next_sibling("channel")
    assert full.type() == "JointAngles" and tuple(labels) == ANGLE_COLUMNS[2:]
    listener.open_stream(5.0)
    src.consumers.append(live)
    src.start()
    got = []
    t_end = time.monotonic() + 20
    while sum(len(g) for g in got) < pinch.n_frames and time.monotonic() < t_end:
        s, _ = listener.pull_chunk(timeout=0.2, max_samples=4096, as_numpy=True)
        if s is not None and len(s):
            got.append(s)
    th.join(10)
    src.wait(10)
    live.close()
    offline = track(model, pinch.select())
    online = read_angles_csv(tmp_path / "a.csv")
    assert online.shape[0] == pinch.n_frames and live.tracked == pinch.n_frames
    ok = np.isfinite(offline.states).all(axis=1)
    deg = np.degrees(offline.states[ok, 3:29])  # a rigid palm: the arch's state is in no output
    # the same filter on the same samples; only float32 transport of the markers differs
    assert np.abs(online[ok, 5:31] - deg).max() < 0.05
    published = np.concatenate(got)
    assert published.shape == (pinch.n_frames, 30)
    assert np.abs(published[ok, 3:29] - deg[:, :26]).max() < 0.05
    lat = live.latency_summary()
    assert 0 < lat["latency_p50_ms"] < 1000  # sanity only; the benchmark measures latency


def _raw_outlet(name, n_channels, labels=None):
    info = pylsl.StreamInfo(name, "MoCap", n_channels, 100.0, pylsl.cf_float32, name)
    if labels is not None:
        chans = info.desc().append_child("channels")
        for lab in labels:
            chans.append_child("channel").append_child_value("label", lab)
    return pylsl.StreamOutlet(info)


@pytest.mark.parametrize(
    "n, labels, message",
    [
        (70, [f"c{i}" for i in range(70)], "70 channels is not three per marker"),
        (72, None, "describes no channels"),
        (72, [f"{m}_{a}" for m in MARKER_LABELS for a in "XYZ"][:-3] + ["", "", ""], "channel 70 has no label"),
    ],
    ids=["channel-count", "no-labels", "unlabelled-channels"],
)
def test_bad_streams_are_refused_with_a_reason(n, labels, message):
    name = _name("bad")
    outlet = _raw_outlet(name, n, labels)
    src = _source(name)
    with pytest.raises(TrialFormatError, match=message):
        src.open()
    assert src.state == "failed"
    del outlet


def test_label_missing_from_protocol_and_nan_only_markers(model):
    name = _name("nan")
    labels = [f"{m}_{a}" for m in MARKER_LABELS[:-1] + ("extra",) for a in "XYZ"]
    outlet = _raw_outlet(name, 72, labels)
    src = _source(name)
    layout = src.open()
    with pytest.raises(TrialFormatError, match="lacks protocol marker.* L_TIP"):
        LiveTracker(model, layout.labels, 100.0, source=f"LSL stream {name!r}")
    # NaN-only channels: recorded as they are, and the operator is told which markers they are
    src.nan_check_s = 0.2
    src.start()
    row = np.zeros(72, dtype=np.float32)
    row[6:9] = np.nan  # WR3
    row[-3:] = np.nan
    for _ in range(40):
        outlet.push_sample(row)
        time.sleep(0.005)
    t_end = time.monotonic() + 5
    events = []
    while not any(e.kind == "nan" for e in events) and time.monotonic() < t_end:
        time.sleep(0.05)
        events += src.drain_events()
    src.stop()
    nan = [e for e in events if e.kind == "nan"]
    assert nan and "WR3, extra sent only NaN" in nan[0].message


def test_cli_live_without_a_stream_is_one_line(tmp_path, capsys):
    from handtrack.cli import main

    code = main(
        [
            "live",
            str(SAMPLE / "truth" / "model.json"),
            "-o",
            str(tmp_path / "a.csv"),
            "--stream",
            _name("none"),
            "--wait",
            "1",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("handtrack: error: no LSL marker stream named")
    assert not list(tmp_path.iterdir())


def test_discovery_takes_mocap_first_then_other_xyz_streams_but_not_our_angles():
    tag = _name("disc")
    outlets = []
    for suffix, kind, n in (
        ("-other", "Position", 72),
        ("-mocap", "Mocap", 72),
        ("-angles", "JointAngles", 30),
        ("-eeg", "EEG", 8),
    ):
        outlets.append(
            pylsl.StreamOutlet(pylsl.StreamInfo(tag + suffix, kind, n, 100.0, pylsl.cf_float32, tag + suffix))
        )
    time.sleep(0.5)
    found = [s.name for s in find_marker_streams(2.0) if s.name.startswith(tag)]
    assert found == [tag + "-mocap", tag + "-other"]
    del outlets
