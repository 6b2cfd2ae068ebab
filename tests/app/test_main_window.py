from __future__ import annotations

from app import settings as app_settings
from app.main_window import MainWindow
from tests.conftest import SAMPLE


def test_window_shows_sample_session(qtbot):
    window = MainWindow()
    qtbot.addWidget(window)
    with qtbot.waitSignal(window.sessionOpened, timeout=2000):
        window.open_session(SAMPLE)
    window.show()
    assert window.title_label.text() == "Session SIM01"
    assert window.trials_list.count() == 3
    assert app_settings.recent_sessions()[0] == str(SAMPLE.resolve())


def test_missing_folder_is_a_message_not_a_crash(qtbot, monkeypatch, tmp_path):
    shown = []
    monkeypatch.setattr("app.main_window.QMessageBox.warning", lambda *a: shown.append(a[2]))
    window = MainWindow()
    qtbot.addWidget(window)
    window.open_session(tmp_path / "nope")
    assert shown and "session folder not found" in shown[0]
    assert window.session is None
