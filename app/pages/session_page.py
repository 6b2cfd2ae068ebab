"""Start page: new or open a session folder, recent sessions, operator and notes."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QComboBox,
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

from handtrack_app import settings as app_settings

LABEL_MAP_DIR = Path(__file__).resolve().parents[2] / "resources" / "label_maps"
NO_MAP = "HandTrack protocol labels (no map)"


class SessionPage(QWidget):
    """Emits ``sessionChosen(folder)``; operator and notes edits emit ``detailsEdited()``;
    ``labelMapChosen(path)`` when the marker set changes ("" = the protocol's own labels)."""

    sessionChosen = Signal(str)
    detailsEdited = Signal()
    labelMapChosen = Signal(str)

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
        self.marker_set = QComboBox()
        self.marker_set.setToolTip(
            "How this lab's marker labels map onto HandTrack's (label maps in resources/label_maps)"
        )
        self.marker_set.addItem(NO_MAP, "")
        for path in sorted(LABEL_MAP_DIR.glob("*.json")):
            self.marker_set.addItem(path.stem, str(path))
        self.marker_set.addItem("Other label map file…", "?")
        self.marker_set.activated.connect(self._marker_set_chosen)
        form.addRow("Session folder", self.folder_label)
        form.addRow("Marker set", self.marker_set)
        form.addRow("Operator", self.operator)
        form.addRow("Notes", self.notes)
        layout.addLayout(form)
        self.recovered_label = QLabel("Recovered after a crash (kept under these names; nothing was overwritten):")
        self.recovered = QListWidget()
        self.recovered.setMaximumHeight(90)
        self.recovered.setToolTip(
            "Recordings and angle files of runs that were cut short, saved when the session opened"
        )
        layout.addWidget(self.recovered_label)
        layout.addWidget(self.recovered)
        self.show_recovered([])
        self.operator.editingFinished.connect(self.detailsEdited)
        self.notes.textChanged.connect(self.detailsEdited)
        self.refresh_recent()

    def _marker_set_chosen(self, index: int) -> None:
        path = self.marker_set.itemData(index)
        if path == "?":
            path, _ = QFileDialog.getOpenFileName(self, "Label map", str(LABEL_MAP_DIR), "Label maps (*.json)")
            if not path:
                return
            self.show_label_map(path)
        self.labelMapChosen.emit(path)

    def show_label_map(self, path: str | None) -> None:
        """Select ``path`` in the marker-set list (added to it if it is not a bundled map)."""
        path = path or ""
        i = self.marker_set.findData(path)
        if i < 0:
            self.marker_set.insertItem(self.marker_set.count() - 1, Path(path).stem, path)
            i = self.marker_set.findData(path)
        self.marker_set.setCurrentIndex(i)

    def show_recovered(self, paths) -> None:
        """List the session's recovered files (the list is hidden when there are none)."""
        self.recovered.clear()
        self.recovered.addItems([str(p) for p in paths])
        self.recovered_label.setVisible(bool(paths))
        self.recovered.setVisible(bool(paths))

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
