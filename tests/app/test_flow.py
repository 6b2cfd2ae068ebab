"""The operator's whole flow on the sample session, driven through the widgets (pytest-qt)."""

from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QElapsedTimer, Qt, QTimer

from handtrack.calibration.subject import Subject
from handtrack.cli import main
from handtrack.io.mot import read_mot
from handtrack.io.results import read_angles_csv
from handtrack.model.layout import ANGLE_COLUMNS
from handtrack.model.params import HandModel
from handtrack_app.main_window import MainWindow
from tests.conftest import SAMPLE


def _type_subject(qtbot, page, subject: Subject) -> None:
    qtbot.keyClicks(page.subject_edit, subject.subject)
    for key, value in [
        ("bracelet_length", subject.bracelet_length_mm),
        ("bracelet_width", subject.bracelet_width_mm),
        ("marker_height", subject.marker_height_mm),
    ] + list(subject.thickness_mm.items()):
        page.fields[key].clear()
        qtbot.keyClicks(page.fields[key], f"{value:g}")


def test_whole_flow_matches_the_command_line(qtbot, session, tmp_path, no_dialogs):
    window = MainWindow(session)
    qtbot.addWidget(window)
    window.show()
    assert window.stack.currentWidget() is window.subject_page  # a new session starts at the thicknesses
    truth = Subject.load(SAMPLE / "subject.json")
    _type_subject(qtbot, window.subject_page, truth)
    assert window.subject_page.save_button.isEnabled()
    qtbot.mouseClick(window.subject_page.save_button, Qt.MouseButton.LeftButton)
    assert Subject.load(session / "subject.json") == truth
    assert window.stack.currentWidget() is window.calibration_page
    cal = window.calibration_page
    assert cal.trial is not None  # calibration.c3d is picked up from the session folder ...
    assert cal.load_trial(session / "calibration.c3d")  # ... and the operator can load it explicitly
    assert cal.run_button.isEnabled() and "3600 frames" in cal.trial_label.text()
    with qtbot.waitSignal(cal.calibrationFinished, timeout=120_000) as sig:
        qtbot.mouseClick(cal.run_button, Qt.MouseButton.LeftButton)
    assert sig.args[0].report.verdict in ("pass", "warn")
    assert cal.table.rowCount() == len(sig.args[0].report.checks)
    qtbot.mouseClick(cal.accept_button, Qt.MouseButton.LeftButton)
    assert (session / "MODEL.json").exists() and window.stack.currentWidget() is window.tracking_page
    trk = window.tracking_page
    assert trk.files.count() == 1
    with qtbot.waitSignal(trk.batchFinished, timeout=120_000):
        qtbot.mouseClick(trk.track_button, Qt.MouseButton.LeftButton)
    out = tmp_path / "exported"
    out.mkdir()
    trk.export(out)
    # the command line, same model and trial
    assert (
        main(["track", str(session / "MODEL.json"), str(session / "pinch.c3d"), "-o", str(tmp_path / "cli.csv")]) == 0
    )
    gui, cli = read_angles_csv(out / "pinch_angles.csv"), read_angles_csv(tmp_path / "cli.csv")
    assert gui.shape == cli.shape
    np.testing.assert_allclose(gui, cli, atol=2e-4)  # both printed to 4 decimals
    assert (out / "pinch_positions.csv").exists()
    meta, columns, rows = read_mot(out / "pinch_angles.mot")  # for OpenSim: the same angles, in degrees
    assert meta["inDegrees"] == "yes" and int(meta["nRows"]) == len(gui) and columns[1:] == list(ANGLE_COLUMNS[2:-1])
    np.testing.assert_allclose(np.array(rows), gui[:, 1:-1], atol=1e-9)
    # the same file added again under another spelling of its path is listed once
    trk.add_trials([str(Path(os.path.relpath(session / "pinch.c3d")))])
    assert trk.files.count() == 1
    # a new trial (e.g. one just recorded live) drops the old review instead of showing it on the wrong frames
    assert cal.load_trial(session / "pinch.c3d")
    assert cal.result is None and not cal.accept_button.isEnabled() and cal.table.rowCount() == 0
    cal.scrubber.setValue(cal.scrubber.maximum())
    assert not no_dialogs


def test_bad_thickness_is_a_red_field_and_a_sentence(qtbot, session):
    window = MainWindow(session)
    qtbot.addWidget(window)
    page = window.subject_page
    _type_subject(qtbot, page, Subject.load(SAMPLE / "subject.json"))
    page.fields["I_PIP"].clear()
    qtbot.keyClicks(page.fields["I_PIP"], "80")
    assert "I PIP" in page.message.text() and "implausible" in page.message.text()
    assert "c62828" in page.fields["I_PIP"].styleSheet()
    assert not page.save_button.isEnabled()
    assert not (session / "subject.json").exists()
    page.fields["I_PIP"].clear()
    qtbot.keyClicks(page.fields["I_PIP"], "17.5")
    assert page.message.text() == "" and page.save_button.isEnabled()
    assert page.fields["I_PIP"].text() == "17.5"  # the operator's other entries were kept throughout
    assert page.fields["M_PIP"].text() != ""


def test_corrupt_trial_is_a_message_and_keeps_the_loaded_one(qtbot, session, no_dialogs):
    window = MainWindow(session)
    qtbot.addWidget(window)
    before = window.calibration_page.trial
    (session / "broken.c3d").write_bytes(b"not a c3d file" * 50)
    assert window.calibration_page.load_trial(session / "broken.c3d") is False
    assert no_dialogs and "not a C3D file" in no_dialogs[0]
    assert window.calibration_page.trial is before


def _calibrated_window(qtbot, session):
    shutil.copy(SAMPLE / "subject.json", session / "subject.json")
    window = MainWindow(session)
    qtbot.addWidget(window)
    with qtbot.waitSignal(window.calibration_page.calibrationFinished, timeout=120_000):
        window.calibration_page.run()
    window.calibration_page.accept()
    return window


def test_gui_stays_responsive_during_a_batch(qtbot, session, no_dialogs):
    """While eleven trials track, the GUI thread does none of the work and its event loop keeps ticking.

    A sampler thread looks at the GUI thread's Python stack every 2 ms during the batch: no sample may be inside
    HandTrack's reading, tracking, calibration or model code (the work is the pool's). That is what "the GUI stays
    responsive" rests on, and no machine's load changes it. The 10 ms timer's gaps are printed; the only bound on
    them is a hang (1 s): the wall-clock gaps of a shared 2-core machine are no measure (a fresh-clone run saw one 298 ms
    gap, less the thread's run-queue wait, that this test alone never shows: 20-34 ms). "During the batch": until
    the last trial is reported; drawing the results afterwards is GUI-thread work done once.
    """
    window = _calibrated_window(qtbot, session)
    trk = window.tracking_page
    copies = 10
    for k in range(copies):
        shutil.copy(session / "pinch.c3d", session / f"copy{k}.c3d")
    trk.add_trials([str(session / f"copy{k}.c3d") for k in range(copies)])
    gaps = []  # (start of the gap, length less the run-queue wait) in ms
    clock = QElapsedTimer()
    clock.start()
    waited = _run_queue_wait_ms()
    last = [clock.elapsed(), waited()]
    done = threading.Event()
    finished = []

    def tick():
        now, queued = clock.elapsed(), waited()
        gaps.append((last[0], (now - last[0]) - (queued - last[1])))
        last[:] = [now, queued]

    def progressed(event):  # the pool's per-trial events; the batch is done when every trial is
        if event[0] in ("done", "failed"):
            finished.append(event[1])
        if len(finished) == copies + 1:
            done.set()

    gui = threading.get_ident()
    work_seen, samples = [], [0]

    def sample():  # the GUI thread's stack, every 2 ms, until the last trial is reported
        while not done.is_set():
            frame = sys._current_frames().get(gui)
            samples[0] += 1
            while frame is not None:
                module = frame.f_globals.get("__name__", "")
                if module.startswith(GUI_THREAD_NEVER):
                    work_seen.append(f"{module}.{frame.f_code.co_name}")
                    break
                frame = frame.f_back
            time.sleep(0.002)

    sampler = threading.Thread(target=sample, daemon=True)
    timer = QTimer()
    timer.timeout.connect(tick)
    timer.start(10)
    with qtbot.waitSignal(trk.batchFinished, timeout=120_000):
        trk.run()
        trk.job.jobNotified.connect(progressed)
        sampler.start()
    done.set()
    sampler.join(5)
    timer.stop()
    end = clock.elapsed()
    gaps = [g for start, g in gaps[1:] if start < end]
    print(f"GUI thread sampled {samples[0]} times; event loop {len(gaps)} ticks, longest gap {max(gaps):.0f} ms")
    assert samples[0] > 100 and len(gaps) > 50  # the batch lasted long enough to say anything
    assert not work_seen, sorted(set(work_seen))
    assert max(gaps) < 1000, sorted(gaps)[-5:]  # never a hang


# HandTrack's own work, which the GUI thread must leave to the pool during a batch
GUI_THREAD_NEVER = ("handtrack.tracking", "handtrack.io", "handtrack.calibration", "handtrack.model")


def _run_queue_wait_ms():
    """A reader of the calling thread's total run-queue wait in ms (0 where /proc has no schedstat)."""
    path = Path(f"/proc/self/task/{threading.get_native_id()}/schedstat")
    if not path.exists():
        return lambda: 0.0
    return lambda: int(path.read_text().split()[1]) / 1e6


def test_cancel_mid_batch(qtbot, session, no_dialogs):
    window = _calibrated_window(qtbot, session)
    trk = window.tracking_page
    for k in range(3):
        shutil.copy(session / "pinch.c3d", session / f"copy{k}.c3d")
    trk.add_trials([str(session / f"copy{k}.c3d") for k in range(3)])
    with qtbot.assertNotEmitted(trk.batchFinished):
        trk.run()
        qtbot.waitUntil(lambda: trk.progress.value() > 0, timeout=60_000)
        with qtbot.waitSignal(trk.job.jobFailed, timeout=60_000) as failed:
            trk.cancel()
    assert failed.args[0].startswith("cancelled")
    assert trk.track_button.isEnabled() and not trk.cancel_button.isEnabled()
    # nothing half-done is offered for export: a trial is either whole or marked cancelled
    assert all(np.isfinite(r.states).all(axis=1).sum() == len(r.states) for r in trk.results.values())
    status = [trk.summary.row_texts(r)[1] for r in range(trk.summary.rowCount())]
    assert all(s in ("done", "cancelled") for s in status) and "cancelled" in status
    assert not no_dialogs  # cancelling is not an error dialog


def _split_calibration(session: Path) -> tuple[Path, Path]:
    """The session's calibration trial as two files of one marker placement (its first and second halves), as a lab
    records one trial per digit: the session's calibration trials are then both."""
    from handtrack.io import read_trial, write_trial
    from handtrack.io.markerdata import MarkerData

    whole = read_trial(session / "calibration.c3d")
    (session / "calibration.c3d").unlink()
    half = whole.n_frames // 2 + 123  # unequal halves: a frame offset mistaken for the other's shows
    parts = session / "calibration_a.c3d", session / "calibration_b.c3d"
    for path, points in zip(parts, (whole.points[:half], whole.points[half:])):
        write_trial(MarkerData(whole.labels, whole.rate_hz, points, str(path)), path)
    return parts


def test_reopening_restores_the_session_with_a_placement_calibrated_on_two_trials(qtbot, session, no_dialogs):
    first, second = _split_calibration(session)
    shutil.copy(SAMPLE / "subject.json", session / "subject.json")
    window = MainWindow(session)
    qtbot.addWidget(window)
    cal = window.calibration_page
    assert [Path(t.source).name for t in cal.trials] == [first.name]  # the first; the other is the operator's to add
    assert second.name in window.statusBar().currentMessage() and cal.shown_box.isHidden()
    assert window.tracking_page.files.count() == 1  # nor is the other offered for tracking: pinch only
    assert cal.load_trials([second], add=True)
    assert [Path(t.source).name for t in cal.trials] == [first.name, second.name]
    assert cal.shown_box.count() == 2 and not cal.shown_box.isHidden() and "2 trials" in cal.trial_label.text()
    with qtbot.waitSignal(cal.calibrationFinished, timeout=120_000) as sig:
        cal.run()
        assert not (cal.load_button.isEnabled() or cal.add_button.isEnabled() or cal.run_button.isEnabled())
    assert cal.load_button.isEnabled() and cal.add_button.isEnabled() and cal.run_button.isEnabled()
    result = sig.args[0]
    n1 = cal.trials[0].n_frames
    assert result.model.meta["trials"] == [str(first), str(second)]  # fitted on both, as `calibrate A B` is
    assert (result.frame_index < n1).any() and (result.frame_index >= n1).any()
    cal.shown_box.setCurrentIndex(1)  # the second trial in the 3-D view: its own frames' fitted angles
    assert cal.trial is cal.trials[1] and cal.scrubber.maximum() == cal.trials[1].n_frames - 1
    cal.scrubber.setValue(400)
    markers, joints, predicted = cal.view.view._last
    assert joints is not None and np.nanmedian(np.linalg.norm(markers - predicted, axis=1)) < 1.5
    assert cal.accept()
    window.session_page.operator.setText("MS")
    window.session_page.operator.editingFinished.emit()
    window.close()
    again = MainWindow(session)
    qtbot.addWidget(again)
    assert again.stack.currentWidget() is again.tracking_page  # where the operator was
    assert again.model is not None and again.tracking_page.model is not None
    assert again.subject_page.subject_edit.text() == "SIM01"
    assert again.session_page.operator.text() == "MS"
    assert again.windowTitle().endswith("SIM01")
    assert [t.source for t in again.calibration_page.trials] == [str(first), str(second)]  # the model's trials
    assert again.tracking_page.files.count() == 1  # neither is offered for tracking: pinch only
    # a trial of another marker set is refused by name, and the two stay
    other = session / "other.csv"
    other.write_text("frame,time,A_x,A_y,A_z\n0,0,1,2,3\n1,0.01,1,2,3\n")
    assert not again.calibration_page.load_trials([other], add=True)
    assert "other.csv" in no_dialogs[-1] and len(again.calibration_page.trials) == 2


def test_calibration_report_export(qtbot, session, tmp_path, no_dialogs):
    window = _calibrated_window(qtbot, session)
    window.show()
    pdf = window.calibration_page.export_report(tmp_path / "report.pdf")
    png = window.calibration_page.export_report(tmp_path / "report.png")
    assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size > 20_000  # text page and the picture
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    window.calibration_page.play_button.setChecked(True)
    start = window.calibration_page.scrubber.value()
    qtbot.waitUntil(lambda: window.calibration_page.scrubber.value() > start + 8, timeout=3000)
    window.calibration_page.play_button.setChecked(False)


def test_marker_set_label_map_is_used_and_remembered(qtbot, tmp_path, no_dialogs):
    import json

    from handtrack.io import read_trial, write_trial
    from handtrack.io.markerdata import MarkerData
    from handtrack.session import SessionState

    folder = tmp_path / "S02"
    folder.mkdir()
    cal = read_trial(SAMPLE / "calibration.c3d")
    theirs = tuple(f"lab_{lab}" for lab in cal.labels)  # another lab's names for the same markers
    write_trial(MarkerData(theirs, cal.rate_hz, cal.points, "x"), folder / "calibration.c3d")
    mapping = tmp_path / "our_lab.json"
    mapping.write_text(json.dumps({"labels": {t: o for t, o in zip(theirs, cal.labels)}}))
    window = MainWindow(folder)
    qtbot.addWidget(window)
    assert window.calibration_page.trial is None and "missing required marker label" in no_dialogs[-1]
    assert window.set_label_map(str(mapping))
    assert window.calibration_page.load_trial(folder / "calibration.c3d")
    assert window.calibration_page.trial.labels == cal.labels
    assert window.session_page.marker_set.currentData() == str(mapping)
    assert SessionState.load(folder).label_map == str(mapping)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"x": "NOT_A_MARKER"}))
    assert not window.set_label_map(str(bad))  # refused with a message; the previous map stays
    assert "unknown protocol label" in no_dialogs[-1] and window.state.label_map == str(mapping)
    window.close()
    again = MainWindow(folder)  # reopening uses the session's marker set again
    qtbot.addWidget(again)
    assert again.calibration_page.trial is not None and again.calibration_page.trial.labels == cal.labels


def test_thicknesses_not_measured_are_estimated_and_flagged(qtbot, session, no_dialogs):
    window = MainWindow(session)
    qtbot.addWidget(window)
    page = window.subject_page
    qtbot.keyClicks(page.subject_edit, "S09")
    for key, value in (("bracelet_length", 60), ("bracelet_width", 35), ("marker_height", 2)):
        qtbot.keyClicks(page.fields[key], str(value))
    assert not page.save_button.isEnabled()  # thicknesses are still required ...
    page.estimate_box.setChecked(True)  # ... unless the operator says they were not measured
    assert page.save_button.isEnabled() and not page.fields["I_PIP"].isEnabled()
    qtbot.mouseClick(page.save_button, Qt.MouseButton.LeftButton)
    saved = Subject.load(session / "subject.json")
    assert saved.extra["thickness_estimated"]["hand_scale"] is None  # pending until calibration
    cal = window.calibration_page
    with qtbot.waitSignal(cal.calibrationFinished, timeout=120_000) as sig:
        qtbot.mouseClick(cal.run_button, Qt.MouseButton.LeftButton)
    report = sig.args[0].report
    assert any(c.section == "subject" and c.verdict == "warn" for c in report.checks)
    assert "Subject" in [cal.table.item(r, 0).text() for r in range(cal.table.rowCount())]  # shown to the operator
    qtbot.mouseClick(cal.accept_button, Qt.MouseButton.LeftButton)
    final = Subject.load(session / "subject.json")
    truth = Subject.load(SAMPLE / "subject.json")
    scale = final.extra["thickness_estimated"]["hand_scale"]
    assert 0.8 < scale < 1.2
    err = [abs(final.thickness_mm[k] / truth.thickness_mm[k] - 1) for k in truth.thickness_mm]
    assert max(err) < 0.15  # a nominal hand scaled, against this simulated subject's calipers
    assert window.model.meta["thickness_estimated"]["labels"] == list(truth.thickness_mm)


REALDATA = Path(__file__).resolve().parents[1] / "data" / "realdata" / "qualisys-hand-flexion"
QUALISYS_MAP = Path(__file__).resolve().parents[2] / "resources" / "label_maps" / "qualisys-ganguly-2021.json"


def test_real_qualisys_trial_with_forearm_markers_through_the_app(qtbot, tmp_path, no_dialogs):
    """A real recording without a bracelet: the marker set's forearm markers carry the root frame."""
    folder = tmp_path / "G01"
    folder.mkdir()
    window = MainWindow(folder)
    qtbot.addWidget(window)
    assert window.set_label_map(str(QUALISYS_MAP))
    page = window.subject_page
    assert not page.fields["bracelet_length"].isEnabled()  # this marker set has no bracelet to measure
    qtbot.keyClicks(page.subject_edit, "G01")
    page.estimate_box.setChecked(True)  # no calipers were used for these recordings
    assert page.save_button.isEnabled()
    qtbot.mouseClick(page.save_button, Qt.MouseButton.LeftButton)
    assert "bracelet_mm" not in Subject.load(folder / "subject.json").to_dict()
    cal = window.calibration_page
    assert cal.load_trial(REALDATA / "Middle_flexion_trial0.csv")
    assert cal.trial.labels[:4] == ("RS", "US", "EM", "EL") and cal.trial.labels[-2:] == ("CMC2", "CMC5")
    assert cal.raster.labels == cal.trial.labels  # the dropout raster shows all 26 markers
    with qtbot.waitSignal(cal.calibrationFinished, timeout=120_000) as sig:
        qtbot.mouseClick(cal.run_button, Qt.MouseButton.LeftButton)
    result = sig.args[0]
    rows = {c.item: c for c in result.report.checks}
    assert rows["forearm markers rigid: " + str(REALDATA / "Middle_flexion_trial0.csv")].verdict == "pass"
    assert all(rows[f"{d} marker residual"].value < 2.5 for d in ("thumb", "index", "middle", "ring", "little"))
    assert result.model.marker_set.palm == ("CMC2", "CMC5")
    # one trial moving one finger does not cover the other joints: the report says so, and the model is
    # accepted only "anyway", with a reason (the middle finger is what this trial is for)
    assert result.report.verdict == "fail" and cal.accept_button.text() == "Accept anyway…"
    assert cal.accept(reason="middle-finger flexion study: the other digits rest")
    model = HandModel.load(folder / "MODEL.json")
    assert model.meta["accepted_despite_fail"]["reason"] == "middle-finger flexion study: the other digits rest"
