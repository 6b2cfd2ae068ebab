"""Start page: new or open a session folder, recent sessions, operator and notes."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QPlainTextEdit,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from app import settings as app_settings


class SessionPage(QWidget):
    """Emits ``sessionChosen(folder)``; operator and notes edits emit ``detailsEdited()``."""

    sessionChosen = Signal(str)
    detailsEdited = Signal()

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        layout = QVBoxLayout(self)
        title = QLabel("HandTrack")
        title.setStyleSheet("font-size: 24pt; font-weight: 700;")
        layout.addWidget(title)
        layout.addWidget(QLabel("Whole-hand kinematics from 24 markers. Start a session or open one."))
        row = QHBoxLayout()
        new = QPushButton("New session…")
        new.clicked.connect(self._new)
        opn = QPushButton("Open session…")
        opn.clicked.connect(self._open)
        row.addWidget(new)
        row.addWidget(opn)
        row.addStretch(1)
        layout.addLayout(row)
        layout.addWidget(QLabel("Recent sessions (double-click to open):"))
        self.recent = QListWidget()
        self.recent.itemDoubleClicked.connect(lambda item: self.sessionChosen.emit(item.text()))
        layout.addWidget(self.recent, 1)
        form = QFormLayout()
        self.folder_label = QLabel("—")
        self.operator = QLineEdit()
        self.notes = QPlainTextEdit()
        self.notes.setMaximumHeight(90)
        form.addRow("Session folder", self.folder_label)
        form.addRow("Operator", self.operator)
        form.addRow("Notes", self.notes)
        layout.addLayout(form)
        self.operator.editingFinished.connect(self.detailsEdited)
        self.notes.textChanged.connect(self.detailsEdited)
        self.refresh_recent()

    def refresh_recent(self) -> None:
        self.recent.clear()
        self.recent.addItems(app_settings.recent_sessions())

    def _new(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder for the new session (an empty folder)")
        if folder:
            self.sessionChosen.emit(folder)

    def _open(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open session folder")
        if folder:
            self.sessionChosen.emit(folder)
