from __future__ import annotations

import shutil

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
