"""Pick an LSL marker stream; discovery runs off the GUI thread."""

from __future__ import annotations

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QLabel, QPushButton, QWidget

from handtrack.streaming.lsl import StreamSummary, find_marker_streams
from handtrack_app.workers import Job


class StreamPickerWidget(QWidget):
    """A combo of marker streams on the network; emits ``streamsListed(count)`` after each refresh."""

    streamsListed = Signal(int)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        row = QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        row.addWidget(QLabel("Stream"))
        self.combo = QComboBox()
        self.combo.setMinimumWidth(380)
        self.combo.setPlaceholderText("no marker stream found yet: press Refresh")
        row.addWidget(self.combo, 1)
        self.refresh_button = QPushButton("Refresh")
        self.refresh_button.clicked.connect(self.refresh)
        row.addWidget(self.refresh_button)
        self.streams: list[StreamSummary] = []
        self.job: Job | None = None

    def refresh(self) -> None:
        if self.job is not None and self.job.running():
            return
        self.refresh_button.setEnabled(False)
        self.refresh_button.setText("Looking…")
        self.job = Job(lambda progress, stop: find_marker_streams(1.0), self)
        self.job.jobFinished.connect(self._listed)
        self.job.jobFailed.connect(lambda msg: self._listed([]))
        self.job.start()

    def _listed(self, streams: list[StreamSummary]) -> None:
        current = self.current()
        self.streams = list(streams)
        self.combo.clear()
        self.combo.addItems([s.text() for s in self.streams])
        self.combo.setCurrentIndex(0 if self.streams else -1)  # with a placeholder, Qt would select none
        if current is not None:
            for i, s in enumerate(self.streams):
                if s.name == current.name:
                    self.combo.setCurrentIndex(i)
        self.refresh_button.setEnabled(True)
        self.refresh_button.setText("Refresh")
        self.streamsListed.emit(len(self.streams))

    def current(self) -> StreamSummary | None:
        i = self.combo.currentIndex()
        return self.streams[i] if 0 <= i < len(self.streams) else None
