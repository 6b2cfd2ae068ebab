"""Long trials: streamed tracking holds only a chunk of frames, and writes what in-memory tracking computes."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.subject import Subject
from handtrack.io import read_trial, write_trial
from handtrack.io.markerdata import MarkerData
from handtrack.io.results import read_angles_csv
from handtrack.tracking.api import track
from handtrack.tracking.stream import track_file
from tests.conftest import SAMPLE


def palindrome_tile(data: MarkerData, repeats: int) -> MarkerData:
    """The trial forwards, backwards, forwards...: long, and continuous at every join."""
    parts = [data.points if k % 2 == 0 else data.points[::-1] for k in range(repeats)]
    return MarkerData(data.labels, data.rate_hz, np.concatenate(parts), "tiled")


@pytest.fixture(scope="module")
def model():
    subject = Subject.load(SAMPLE / "subject.json")
    return calibrate(subject, [read_trial(SAMPLE / "calibration.c3d").select()]).model


def _peak_bytes(model, path, tmp_path) -> tuple[int, int]:
    tracemalloc.start()
    summary = track_file(model, path, tmp_path / "a.csv", tmp_path / "p.csv", chunk=2048)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, summary.tracked


def test_streamed_tracking_memory_does_not_grow_with_length(model, tmp_path):
    pinch = read_trial(SAMPLE / "pinch.c3d").select()
    for reps in (1, 4):
        write_trial(palindrome_tile(pinch, reps), tmp_path / f"long{reps}.c3d")
    track_file(model, tmp_path / "long1.c3d", tmp_path / "warm.csv", chunk=2048)  # JIT and imports first
    short_peak, short_frames = _peak_bytes(model, tmp_path / "long1.c3d", tmp_path)
    long_peak, long_frames = _peak_bytes(model, tmp_path / "long4.c3d", tmp_path)
    assert (short_frames, long_frames) == (4956, 4 * 4956)
    # 4x the frames, about the same peak (a per-frame float32 timing array is the only growth)
    assert long_peak < 1.2 * short_peak + 4 * long_frames, (short_peak, long_peak)
    hour = 432_000 * pinch.points[0].nbytes  # a 1-hour trial at 120 Hz, as float64 points
    assert long_peak < hour / 20, long_peak  # a constant far below holding such a trial


def test_streamed_output_equals_in_memory_tracking(model, tmp_path):
    data = read_trial(SAMPLE / "grasp.c3d").select()
    track_file(model, SAMPLE / "grasp.c3d", tmp_path / "a.csv", chunk=500)  # chunk edges inside the trial
    streamed = read_angles_csv(tmp_path / "a.csv")
    in_memory = track(model, data)
    np.testing.assert_allclose(streamed[:, 8:-1], np.degrees(in_memory.states[:, 6:29]), atol=5e-5)
    np.testing.assert_allclose(streamed[:, 2:5], in_memory.states[:, :3], atol=5e-5)
    assert (streamed[:, -1] == in_memory.n_missing).all()
