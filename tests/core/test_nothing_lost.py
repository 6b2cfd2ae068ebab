"""Nothing lost, ever: real processes killed by SIGKILL at seeded random moments, and a disk that fills up.

Each writer is killed at >= 20 moments drawn from a seeded uniform distribution over its run
(the run's length is measured here first, so the moments cover start-up, work and the final
write on any machine). After each kill: every sample the process had handed to the OS is on
disk and recoverable, and no file under a final name is incomplete. The children are forked
from a server that has imported HandTrack once (``tests/forkserver.py``); the scenario of the
issue runs the real ``handtrack`` command in fresh processes.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from handtrack.io import read_trial
from handtrack.io.results import read_angles_csv, read_positions_csv, read_sd_csv
from handtrack.model.params import HandModel
from handtrack.streaming.headless import recover_before_run
from handtrack.streaming.recorder import partial_dir
from tests.conftest import ROOT, SAMPLE
from tests.forkserver import ForkServer

MOMENTS = 20
MODEL = SAMPLE / "truth" / "model.json"
RATE_SCALE = 4.0  # the 120 Hz sample goes out at 480 Hz


@pytest.fixture(scope="module")
def server():
    srv = ForkServer(["tests.kill_targets:warm_core"])
    yield srv
    srv.close()


def moments(seed: int, span_s: float, n: int = MOMENTS) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, span_s, n)


def spawn_stream(path: Path, name: str, loop: bool = True) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "handtrack", "stream", str(path), "--name", name, "--rate-scale", str(RATE_SCALE)]
    cmd += ["--wait-consumer", "60"] + (["--loop"] if loop else [])
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(10)


def last_count(log: Path, word: str = "samples") -> int:
    counts = re.findall(rf"^{word} (\d+)$", log.read_text(errors="replace"), flags=re.M)
    return int(counts[-1]) if counts else 0


def assert_run_of_source(points: np.ndarray, source: np.ndarray) -> None:
    """``points`` are consecutive samples of the looping ``source`` (float32 on the wire)."""
    n = len(source)
    first = [i for i in range(n) if np.allclose(source[i], points[0], atol=1e-3, equal_nan=True)]
    assert first, "the first recorded sample is not a sample of the source"
    idx = (first[0] + np.arange(len(points))) % n
    np.testing.assert_allclose(points, source[idx], atol=1e-3, equal_nan=True)


def no_temporary_left(folder: Path) -> list[Path]:
    return [p for p in folder.rglob(".*") if ".part-" in p.name]


# -- the scenario, with the real command -----------------------------------------------------
def test_second_run_never_overwrites_a_recovered_recording(looping_head, tmp_path):
    data, trial = looping_head
    name = f"ht-lost-{uuid.uuid4().hex[:8]}"
    stream = spawn_stream(trial, name)
    a, raw = tmp_path / "a.csv", tmp_path / "raw.c3d"
    live = [sys.executable, "-m", "handtrack", "live", str(MODEL), "-o", str(a), "--stream", name, "--record", str(raw)]
    live += ["--no-publish", "--status-json", "--sd", str(tmp_path / "sd.csv")]
    try:
        first = subprocess.Popen(live, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        while '"event": "status"' not in first.stdout.readline():  # recording and tracking
            pass
        time.sleep(1.0)
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        first.stdout.close()
        width = 8 * (1 + 3 * len(data.labels))
        killed_samples = (partial_dir(raw) / "samples.bin").stat().st_size // width
        killed_rows = (tmp_path / "a.csv.partial").read_text().count("\n") - 1
        assert killed_samples > 400 and killed_rows > 0 and not raw.exists() and not a.exists()
        second = subprocess.run(live + ["--duration", "2"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        stop(stream)
    assert second.returncode == 0, second.stderr
    recovered = list(tmp_path.glob("raw.recovered-*.c3d"))
    assert len(recovered) == 1
    assert f"recovered {killed_samples} samples of an unfinished recording into {recovered[0].name}" in second.stderr
    old = read_trial(recovered[0])
    assert old.n_frames == killed_samples
    assert_run_of_source(old.points, data.points)
    new = read_trial(raw)
    assert 2 * 480 * 0.8 < new.n_frames < 2 * 480 * 1.5
    assert_run_of_source(new.points, data.points)
    rows = list(tmp_path.glob("a.recovered-*.csv"))
    assert len(rows) == 1 and f"recovered {killed_rows} rows of an unfinished run into {rows[0].name}" in second.stderr
    assert read_angles_csv(rows[0]).shape[0] == killed_rows
    assert read_angles_csv(a).shape[0] >= new.n_frames - 1
    sd = read_sd_csv(tmp_path / "sd.csv")  # the live SDs: the angle CSV's rows, frame for frame
    np.testing.assert_array_equal(sd[:, :2], read_angles_csv(a)[:, :2])
    assert len(list(tmp_path.glob("sd.recovered-*.csv"))) == 1
    # a third run to the same paths refuses rather than replace what the second one wrote
    third = subprocess.run(live + ["--duration", "1", "--wait", "1"], cwd=ROOT, capture_output=True, text=True)
    assert third.returncode == 2
    assert f"{a} already exists and holds an earlier run's data" in third.stderr
    assert "--overwrite" in third.stderr and len(third.stderr.strip().splitlines()) == 1
    assert read_trial(raw).n_frames == new.n_frames


# -- the kill-test suite ------------------------------------------------------------------------------
def _complete_run(server, tmp_path, argv) -> float:
    code, sig, took = server.run_and_kill("handtrack.cli:main", [argv], tmp_path / "full.log", after_s=120)
    assert code == 0 and sig is None, (tmp_path / "full.log").read_text()
    return took


def test_track_killed_at_random_moments(server, tmp_path):
    a, p = tmp_path / "a.csv", tmp_path / "p.csv"
    argv = ["track", str(MODEL), str(SAMPLE / "pinch.c3d"), "-o", str(a), "--positions", str(p)]
    took = _complete_run(server, tmp_path, argv)
    whole = {a: a.read_bytes(), p: p.read_bytes()}
    assert read_angles_csv(a).shape[0] == read_trial(SAMPLE / "pinch.c3d").n_frames
    killed = 0
    for k, t in enumerate(moments(1801, 1.2 * took)):
        for f in whole:
            f.unlink(missing_ok=True)
        _, sig, _ = server.run_and_kill("handtrack.cli:main", [argv], tmp_path / f"{k}.log", after_s=float(t))
        killed += sig == signal.SIGKILL
        for f, content in whole.items():  # a final name holds the whole file or nothing
            assert not f.exists() or f.read_bytes() == content, f"moment {t:.3f} s: {f.name} incomplete"
    assert killed >= MOMENTS // 2  # most moments fall inside the run
    _complete_run(server, tmp_path, argv)  # the next run removes what killed runs left in temporary names
    assert no_temporary_left(tmp_path) == []


def test_calibrate_killed_at_random_moments(server, tmp_path):
    out = tmp_path / "MODEL.json"
    # 120 frames: what is tested is the write (the model whole or absent), not the fit, and the 20-odd runs of a
    # full-size fit would be most of this suite's time
    argv = [
        "calibrate",
        str(SAMPLE / "subject.json"),
        str(SAMPLE / "calibration.c3d"),
        "-o",
        str(out),
        "--frames",
        "120",
    ]
    took = _complete_run(server, tmp_path, argv)
    whole = out.read_bytes()
    HandModel.load(out)
    killed = 0
    for k, t in enumerate(moments(1802, 1.15 * took)):
        out.unlink(missing_ok=True)
        _, sig, _ = server.run_and_kill("handtrack.cli:main", [argv], tmp_path / f"{k}.log", after_s=float(t))
        killed += sig == signal.SIGKILL
        assert not out.exists() or out.read_bytes() == whole, f"moment {t:.3f} s: MODEL.json incomplete"
    assert killed >= MOMENTS // 2
    _complete_run(server, tmp_path, argv)
    assert no_temporary_left(tmp_path) == []


def test_live_record_killed_at_random_moments(server, looping_head, tmp_path):
    data, trial = looping_head
    name = f"ht-kill-{uuid.uuid4().hex[:8]}"
    stream = spawn_stream(trial, name)
    recorded, reached = 0, set()  # reached: samples tracked in each run killed while recording
    (tmp_path / "r").mkdir()
    try:  # moments over start-up and 1.5 s of recording, however long start-up takes on this machine
        ready = server.time_to(
            "tests.kill_targets:live_record", [str(tmp_path / "r"), name], tmp_path / "r.log", "samples"
        )
        # half the moments over start-up and recording, half within 1.5 s of this run's first tracked samples (so a
        # run starting slower than the one timed, on a loaded machine, still leaves a recording to interrupt)
        over_all, while_recording = moments(1803, ready + 1.5, MOMENTS // 2), moments(1807, 1.5, MOMENTS - MOMENTS // 2)
        for k, t in enumerate([*over_all, *while_recording]):
            d = tmp_path / f"run{k}"
            d.mkdir()
            log = tmp_path / f"{k}.log"
            call, args = "tests.kill_targets:live_record", [str(d), name]
            word = None if k < len(over_all) else "samples"
            code, sig, _ = server.run_and_kill(call, args, log, float(t), word=word)
            assert sig == signal.SIGKILL, log.read_text()  # a 60 s run: always killed
            tracked = last_count(log)
            if k >= len(over_all):
                reached.add(tracked)
            outputs = [d / "a.csv", d / "p.csv", d / "raw.c3d"]
            assert not any(f.exists() for f in outputs), f"moment {t:.3f} s: a final name exists"
            recover_before_run(outputs, d / "raw.c3d")  # what the next run does
            assert not partial_dir(d / "raw.c3d").exists() and not list(d.glob("*.partial"))
            rec = list(d.glob("raw.recovered-*.c3d"))
            if tracked:  # every sample the tracker had seen was recorded before it
                assert len(rec) == 1, f"moment {t:.3f} s: {tracked} samples tracked, no recording recovered"
            if rec:
                got = read_trial(rec[0])
                assert got.n_frames >= tracked
                assert_run_of_source(got.points, data.points)
                recorded += 1
            for pattern, reader in (("a.recovered-*.csv", read_angles_csv), ("p.recovered-*.csv", read_positions_csv)):
                for f in d.glob(pattern):  # whole rows, frames 0, 1, 2, ...
                    rows = reader(f)
                    if reader is read_angles_csv:
                        np.testing.assert_array_equal(rows[:, 0], np.arange(len(rows)))
    finally:
        stop(stream)
    assert recorded >= len(while_recording)  # every run of the second half had recorded before the kill
    assert len(reached) >= 3, reached  # the kills fell at different points of the recording


# -- a disk that fills up ----------------------------------------------------------------------------
def test_live_record_onto_a_full_disk_stops_cleanly_and_keeps_every_sample(looping_head, small_disk, tmp_path):
    data, trial = looping_head
    name = f"ht-full-{uuid.uuid4().hex[:8]}"
    stream = spawn_stream(trial, name)
    a, raw = small_disk / "a.csv", small_disk / "raw.c3d"
    cmd = [sys.executable, "-m", "handtrack", "live", str(MODEL), "-o", str(a), "--stream", name, "--record", str(raw)]
    try:
        run = subprocess.run(
            cmd + ["--no-publish", "--duration", "30"], cwd=ROOT, capture_output=True, text=True, timeout=60
        )
    finally:
        stop(stream)
    errors = [ln for ln in run.stderr.splitlines() if ln.startswith("handtrack: error:")]
    assert run.returncode == 2 and len(errors) == 1, run.stderr
    assert "Traceback" not in run.stderr
    line = errors[0]
    assert f"disk full in {small_disk}" in line and str(partial_dir(raw)) in line and f"{a}.partial" in line
    written = int(re.search(r"kept: (\d+) recorded samples", line).group(1))
    width = 8 * (1 + 3 * len(data.labels))
    assert (partial_dir(raw) / "samples.bin").stat().st_size // width == written > 100
    # room again (the operator frees space): the next run recovers every sample, then records anew
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    lines = recover_before_run([a, raw], raw)
    rec = list(small_disk.glob("raw.recovered-*.c3d"))
    assert len(rec) == 1 and f"recovered {written} samples" in lines[0]
    got = read_trial(rec[0])
    assert got.n_frames == written
    assert_run_of_source(got.points, data.points)
    rows = read_angles_csv(next(small_disk.glob("a.recovered-*.csv")))
    np.testing.assert_array_equal(rows[:, 0], np.arange(len(rows)))


def test_a_block_cut_short_by_a_full_disk_counts_the_rows_that_reached_it(small_disk):
    """One append larger than the disk: the rows written before it filled are what recovery keeps, and the
    recorder's count (the one the error message reports) says so, not the count before the block."""
    from handtrack.streaming.recorder import Recorder, read_partial

    labels = tuple(f"M{i}" for i in range(24))
    rec = Recorder(small_disk / "r.c3d", labels, 120.0)
    k = 2000  # 2000 rows of 73 float64: 1.17 MB, twice the 600 kB disk
    with pytest.raises(OSError):
        rec.append(np.arange(k) / 120.0, np.ones((k, 24, 3)))
    rec.close_for_recovery()
    _, stamps, _ = read_partial(rec.dir)
    assert rec.samples == len(stamps) > 0
