from __future__ import annotations

import shutil

import pytest
from PySide6.QtCore import QSettings

from tests.conftest import SAMPLE


@pytest.fixture(autouse=True)
def isolated_settings(tmp_path, monkeypatch):
    """Every GUI test gets its own QSettings files, never the user's."""
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(tmp_path / "settings"))
    yield


@pytest.fixture
def session(tmp_path):
    folder = tmp_path / "S01"
    folder.mkdir()
    for name in ("calibration.c3d", "pinch.c3d"):
        shutil.copy(SAMPLE / name, folder / name)
    return folder


@pytest.fixture
def no_dialogs(monkeypatch):
    shown = []
    for kind in ("warning", "information"):
        monkeypatch.setattr(f"PySide6.QtWidgets.QMessageBox.{kind}", lambda *a, shown=shown: shown.append(a[2]))
    return shown
