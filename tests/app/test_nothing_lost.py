"""The app's writers killed at seeded random moments (autosave, the live-recording dialog), and a full disk.

Children are forked from a server that imported the app once (``tests/forkserver.py``); each
builds its own QApplication and window, and dies by SIGKILL. See ``tests/core/test_nothing_lost.py``
for the command-line writers.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import threading
import uuid

import numpy as np
import pytest

from handtrack.calibration.subject import Subject
from handtrack.io import read_trial
from handtrack.io.unfinished import is_recovered
from handtrack.model.params import HandModel
from handtrack.session import SessionFolder, SessionState
from handtrack.streaming.lsl import find_marker_streams
from handtrack.streaming.recorder import recover_unfinished, unfinished_recordings
from handtrack.streaming.replay import replay
from handtrack_app.pages.live_page import LivePage
from handtrack_app.pages.live_record_dialog import LiveRecordDialog
from tests.conftest import SAMPLE
from tests.core.test_nothing_lost import MOMENTS, assert_run_of_source, last_count, moments, spawn_stream, stop
from tests.forkserver import ForkServer


@pytest.fixture(scope="module")
def server():
    srv = ForkServer(["tests.kill_targets:warm_app"])
    yield srv
    srv.close()


def test_autosave_killed_at_random_moments(server, tmp_path):
    folder = tmp_path / "S01"
    folder.mkdir()
    shutil.copy(SAMPLE / "subject.json", folder)
    settings = str(tmp_path / "settings")
    ready = server.time_to("tests.kill_targets:autosave", [str(folder), settings], tmp_path / "r.log", "saved notes")
    saves, reached = 0, set()  # reached: how far the save loop got in each run killed while saving
    # half the moments over start-up and saving; half within the second after this run's first save, so that a
    # run starting slower than the one timed (a loaded machine) still leaves saves to interrupt
    over_all, while_saving = moments(1804, ready + 1.0, MOMENTS // 2), moments(1805, 1.0, MOMENTS - MOMENTS // 2)
    for k, t in enumerate([*over_all, *while_saving]):
        log = tmp_path / f"{k}.log"
        call, args = "tests.kill_targets:autosave", [str(folder), settings]
        word = None if k < len(over_all) else "saved notes"
        _, sig, _ = server.run_and_kill(call, args, log, float(t), word=word)
        assert sig == signal.SIGKILL
        notes = last_count(log, "saved notes")
        if k >= len(over_all):
            reached.add(notes)
        text = (folder / "session.json").read_text()
        state = json.loads(text)  # never half a file
        assert set(state) >= {"operator", "notes", "step"}
        subject = Subject.load(folder / "subject.json")
        if "saved notes" in log.read_text():
            saves += 1
            assert state["notes"].startswith("edit ") and int(state["notes"][5:]) >= notes, f"moment {t:.3f} s"
        if "saved subject" in log.read_text():  # this run's save, or a later one of this run
            assert int(subject.subject[1:]) >= last_count(log, "saved subject")
    assert saves >= len(while_saving)  # every run of the second half got to its saving before the kill
    assert len(reached) >= 3, reached  # the kills fell at different points of the saving, not all at its start
    Subject.load(folder / "subject.json").save(folder / "subject.json")  # the next saves clear what kills left
    SessionState.load(folder).save(folder)
    assert [p.name for p in folder.iterdir() if ".part-" in p.name] == []


def test_live_recording_dialog_killed_at_random_moments(server, looping_head, tmp_path):
    data, trial = looping_head
    name = f"ht-dlg-{uuid.uuid4().hex[:8]}"
    stream = spawn_stream(trial, name)
    settings = str(tmp_path / "settings")
    recorded, reached = 0, set()  # reached: samples on disk in each run killed while recording
    try:
        ready = server.time_to(
            "tests.kill_targets:record_dialog",
            [str(tmp_path / "r"), name, settings],
            tmp_path / "r.log",
            "samples",
        )
        # half the moments over start-up and recording, half within 1.5 s of this run's first samples on disk
        over_all, while_recording = moments(1805, ready + 1.5, MOMENTS // 2), moments(1806, 1.5, MOMENTS - MOMENTS // 2)
        for k, t in enumerate([*over_all, *while_recording]):
            d = tmp_path / f"run{k}"
            d.mkdir()
            log = tmp_path / f"{k}.log"
            call, args = "tests.kill_targets:record_dialog", [str(d), name, settings]
            word = None if k < len(over_all) else "samples"
            _, sig, _ = server.run_and_kill(call, args, log, float(t), word=word)
            assert sig == signal.SIGKILL
            on_disk = last_count(log)
            if k >= len(over_all):
                reached.add(on_disk)
            finals = [p for p in d.glob("*.c3d") if not is_recovered(p)]
            assert finals == [], f"moment {t:.3f} s: {finals} under a final name"
            recover_unfinished(d)  # what opening the session does
            assert unfinished_recordings(d) == []
            rec = [p for p in d.glob("*.c3d") if is_recovered(p)]
            if on_disk:
                assert len(rec) == 1, f"moment {t:.3f} s: {on_disk} samples written, nothing recovered"
                got = read_trial(rec[0])
                assert got.n_frames >= on_disk
                assert_run_of_source(got.points, data.points)
                recorded += 1
    finally:
        stop(stream)
    assert recorded >= len(while_recording)  # every run of the second half had recorded before the kill
    assert len(reached) >= 3, reached  # the kills fell at different points of the recording


# -- a full disk, in the app ----------------------------------------------------------------------------
def _replaying(data, rate_scale=4.0):
    name = f"ht-gui-full-{uuid.uuid4().hex[:8]}"
    stop_ev = threading.Event()
    th = threading.Thread(target=replay, args=(data, name, rate_scale, True, stop_ev), daemon=True)
    th.start()
    found = find_marker_streams(5.0, name=name)
    assert found
    return found[0], stop_ev


def test_record_dialog_on_a_full_disk_says_where_the_samples_are(qtbot, looping_head, small_disk):
    data, _ = looping_head
    summary, stop_ev = _replaying(data)
    dialog = LiveRecordDialog(small_disk)
    qtbot.addWidget(dialog)
    dialog.countdown.setValue(0)
    dialog.duration.setValue(60)
    dialog.connect_stream(summary)
    qtbot.waitUntil(lambda: dialog.state == "preview", timeout=10000)
    dialog.start_recording()
    qtbot.waitUntil(lambda: dialog.failure_notice is not None, timeout=20000)
    stop_ev.set()
    text = dialog.failure_notice.text()
    assert text.startswith("The disk is full: the recording stopped.")
    folder = unfinished_recordings(small_disk)[0]
    assert str(folder) in text and "when the session is next opened" in text
    assert dialog.state == "failed" and dialog.failure_notice.isVisible()
    kept = int(text.split("The ")[2].split(" samples")[0])
    assert kept > 100
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    lines = recover_unfinished(small_disk)
    assert lines[0].startswith(f"recovered {kept} samples")
    rec = [p for p in small_disk.glob("*.c3d") if is_recovered(p)]
    got = read_trial(rec[0])
    assert got.n_frames == kept
    assert_run_of_source(got.points, data.points)
    assert rec[0] in SessionFolder.open(small_disk).recovered  # the session page lists it


def test_live_page_on_a_full_disk_shows_the_engine_reason(qtbot, looping_head, small_disk):
    data, _ = looping_head
    model = HandModel.load(SAMPLE / "truth" / "model.json")
    summary, stop_ev = _replaying(data)
    page = LivePage()
    qtbot.addWidget(page)
    page.set_model(model)
    page.set_folder(small_disk)
    page.start(summary)
    qtbot.waitUntil(lambda: page.failure_notice is not None, timeout=40000)
    stop_ev.set()
    text = page.failure_notice.text()
    assert text.startswith(f"disk full in {small_disk}") and "recorded samples in" in text
    assert page.state == "failed"
    assert np.isfinite(page.summary.get("samples", 0))
