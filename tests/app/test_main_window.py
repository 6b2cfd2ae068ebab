from __future__ import annotations

import shutil

from handtrack.model.layout import THICKNESS_LABELS
from handtrack_app import settings as app_settings
from handtrack_app.main_window import MainWindow
from tests.conftest import SAMPLE


def test_window_opens_the_sample_session(qtbot, tmp_path):
    session = tmp_path / "sample"
    shutil.copytree(SAMPLE, session)  # opening autosaves session.json: keep the repository clean
    window = MainWindow()
    qtbot.addWidget(window)
    with qtbot.waitSignal(window.sessionOpened, timeout=5000):
        window.open_session(session)
    window.show()
    assert window.windowTitle() == "HandTrack — SIM01"
    assert window.subject_page.subject_edit.text() == "SIM01"
    assert window.calibration_page.trial is not None  # calibration.c3d picked up
    assert window.tracking_page.files.count() == 2  # pinch and grasp
    assert app_settings.recent_sessions()[0] == str(session.resolve())
    assert (session / "session.json").exists()


def test_unusable_folder_is_a_message_not_a_crash(qtbot, monkeypatch, tmp_path):
    shown = []
    monkeypatch.setattr("handtrack_app.main_window.QMessageBox.warning", lambda *a: shown.append(a[2]))
    (tmp_path / "a_file").write_text("x")
    window = MainWindow()
    qtbot.addWidget(window)
    window.open_session(tmp_path / "a_file" / "session")  # cannot create a folder inside a file
    assert shown and "Choose a folder you can write to" in shown[0]
    assert window.session is None


def test_opening_another_session_forgets_the_previous_trials_and_model(qtbot, tmp_path, monkeypatch):
    """The first session's trials are another subject's, and its model must not track the second's."""
    from handtrack.model.params import HandModel

    first, second = tmp_path / "first", tmp_path / "second"
    shutil.copytree(SAMPLE, first)
    shutil.copytree(SAMPLE, second, ignore=shutil.ignore_patterns("grasp.c3d"))
    window = MainWindow()
    qtbot.addWidget(window)
    window.open_session(first)
    window.tracking_page.set_model(HandModel.load(SAMPLE / "truth" / "model.json"))
    assert window.tracking_page.files.count() == 2 and window.tracking_page.model is not None
    window.open_session(second)  # no MODEL.json there: nothing to track with until it is calibrated
    listed = [window.tracking_page.files.item(i).text() for i in range(window.tracking_page.files.count())]
    assert listed == [str((second / "pinch.c3d").resolve())]
    assert window.tracking_page.model is None and not window.tracking_page.results
    # nor may its calibration trial, caliper readings or model live on in a new, empty session
    model = HandModel.load(SAMPLE / "truth" / "model.json")
    window.live_page.set_model(model)
    window.model = model
    assert window.calibration_page.trial is not None and window.subject_page.fields["I_PIP"].text() != ""
    bracelet = window.subject_page.fields["bracelet_length"].text()
    window.open_session(tmp_path / "third")
    cal = window.calibration_page
    assert cal.trials == [] and cal.trial is None and cal.subject is None and not cal.run_button.isEnabled()
    assert window.subject_page.subject_edit.text() == ""
    assert all(window.subject_page.fields[lab].text() == "" for lab in THICKNESS_LABELS)
    assert not window.subject_page.save_button.isEnabled()
    assert window.subject_page.fields["bracelet_length"].text() == bracelet  # the lab's kit, not the subject
    assert window.live_page.model is None and window.model is None
    # and the emptied page shows the next trial: its dropout raster on the plot, over the trial's length
    assert cal.load_trial(SAMPLE / "calibration.c3d")
    assert cal.raster.image in cal.raster.getPlotItem().items
    shown = cal.raster.image.mapRectToParent(cal.raster.image.boundingRect())
    assert abs(shown.width() - cal.trial.duration_s) < 0.01 and shown.height() == len(cal.trial.labels)
    # a calibration still running when another session opens ends unseen: its model is the last subject's (a
    # stand-in for the fit, which takes its half second: the page's wiring is what is tested here)
    import time

    monkeypatch.setattr("handtrack_app.pages.calibration_page.calibrate", lambda s, t: time.sleep(0.5) or "fitted")
    window.open_session(first)
    cal.run()
    job = cal.job
    window.open_session(tmp_path / "fourth")
    qtbot.waitUntil(lambda: not job.running(), timeout=120_000)  # (the event loop must run: the thread quits by it)
    qtbot.wait(50)  # its signals, had they stayed connected, are delivered by now
    assert cal.result is None and cal.trials == [] and cal.load_button.isEnabled()
