"""The main window. For now: open a session folder and show what it holds."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QFileDialog, QLabel, QListWidget, QMainWindow, QMessageBox, QVBoxLayout, QWidget

from app import settings as app_settings
from core import __version__
from core.session import SessionFolder


class MainWindow(QMainWindow):
    """Top-level window of HandTrack."""

    sessionOpened = Signal(str)

    def __init__(self, session: str | Path | None = None) -> None:
        super().__init__()
        self.setWindowTitle("HandTrack")
        self.resize(1200, 800)
        self.session: SessionFolder | None = None
        central = QWidget(self)
        layout = QVBoxLayout(central)
        self.title_label = QLabel("No session open", central)
        self.title_label.setObjectName("sessionTitle")
        self.title_label.setStyleSheet("font-size: 22pt; font-weight: 600;")
        self.detail_label = QLabel("", central)
        self.detail_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.trials_list = QListWidget(central)
        layout.addWidget(self.title_label)
        layout.addWidget(self.detail_label)
        layout.addWidget(QLabel("Trials in this session:", central))
        layout.addWidget(self.trials_list, 1)
        self.setCentralWidget(central)
        self._build_menus()
        self.statusBar().showMessage("Ready")
        if session is not None:
            self.open_session(session)

    def _build_menus(self) -> None:
        file_menu = self.menuBar().addMenu("&File")
        open_action = QAction("&Open session…", self)
        open_action.setShortcut(QKeySequence.StandardKey.Open)
        open_action.triggered.connect(self._choose_session)
        file_menu.addAction(open_action)
        quit_action = QAction("&Quit", self)
        quit_action.setShortcut(QKeySequence.StandardKey.Quit)
        quit_action.triggered.connect(self.close)
        file_menu.addAction(quit_action)
        help_menu = self.menuBar().addMenu("&Help")
        about = QAction("&About HandTrack", self)
        about.triggered.connect(self._about)
        help_menu.addAction(about)

    def _choose_session(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open session folder")
        if folder:
            self.open_session(folder)

    def open_session(self, path: str | Path) -> None:
        try:
            session = SessionFolder.open(path)
        except ValueError as exc:
            QMessageBox.warning(self, "Cannot open session", f"{exc}\n\nChoose a folder that holds a session.")
            return
        self.session = session
        self.title_label.setText(f"Session {session.name}")
        subj = session.subject
        if subj is not None:
            details = f"{subj.hand} hand · bracelet {subj.bracelet_length_mm:g} × {subj.bracelet_width_mm:g} mm · {session.path}"
        else:
            details = f"{session.subject_error or 'no subject.json yet'} · {session.path}"
        self.detail_label.setText(details)
        self.trials_list.clear()
        self.trials_list.addItems([p.name for p in session.trials])
        self.statusBar().showMessage(f"Opened {session.path}")
        app_settings.remember_session(str(session.path))
        self.sessionOpened.emit(str(session.path))

    def _about(self) -> None:
        import numpy
        import PySide6
        import vtkmodules

        QMessageBox.about(
            self,
            "About HandTrack",
            f"HandTrack {__version__}\nWhole-hand kinematics with an extended Kalman filter.\n\n"
            f"PySide6 {PySide6.__version__} · numpy {numpy.__version__} · VTK {getattr(vtkmodules, '__version__', '?')}",
        )
