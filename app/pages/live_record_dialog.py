"""Record the calibration trial live: pick the stream, see every marker, count down, record, stop.

Run states: idle -> connecting -> preview -> countdown -> recording -> done | failed. Samples go
to disk as they arrive (``core.streaming.recorder``), so a crash loses nothing recorded.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (
    QDialog,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QPlainTextEdit,
    QPushButton,
    QVBoxLayout,
)

from handtrack.io.markerdata import TrialFormatError
from handtrack.io.unfinished import is_disk_full
from handtrack.model.layout import marker_set_from_map
from handtrack.streaming.channels import protocol_index
from handtrack.streaming.recorder import Recorder
from handtrack.streaming.source import MarkerSource
from handtrack_app.views.live_views import MarkerVisibilityWidget
from handtrack_app.views.stream_picker import StreamPickerWidget
from handtrack_app.workers import Job


class LiveRecordDialog(QDialog):
    """Emits ``recordingSaved(path)`` with the C3D when a recording has been written."""

    recordingSaved = Signal(str)

    def __init__(self, folder: str | Path, label_map: dict[str, str] | None = None, parent=None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Record calibration trial from a live stream")
        self.resize(900, 560)
        self.folder = Path(folder)
        self.label_map = label_map or {}
        self.state = "idle"
        self.source: MarkerSource | None = None
        self.recorder: Recorder | None = None
        self.saved: Path | None = None
        self.failure_notice: QMessageBox | None = None
        self._t_record = 0.0
        self._t_count = 0.0
        layout = QVBoxLayout(self)
        self.picker = StreamPickerWidget()
        layout.addWidget(self.picker)
        form = QFormLayout()
        self.duration = QDoubleSpinBox()
        self.duration.setRange(5, 600)
        self.duration.setValue(30)
        self.duration.setSuffix(" s")
        self.countdown = QDoubleSpinBox()
        self.countdown.setRange(0, 10)
        self.countdown.setValue(3)
        self.countdown.setSuffix(" s")
        form.addRow("Recording length", self.duration)
        form.addRow("Countdown", self.countdown)
        layout.addLayout(form)
        self.status = QLabel("Pick the motion-capture stream and press Connect.")
        self.status.setStyleSheet("font-size: 13pt; font-weight: 600;")
        layout.addWidget(self.status)
        self.bars = MarkerVisibilityWidget()
        layout.addWidget(self.bars, 1)
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumHeight(110)
        layout.addWidget(self.log)
        row = QHBoxLayout()
        self.connect_button = QPushButton("Connect")
        self.connect_button.clicked.connect(self.connect_stream)
        self.record_button = QPushButton("Start recording")
        self.record_button.setEnabled(False)
        self.record_button.clicked.connect(self.start_recording)
        self.stop_button = QPushButton("Stop and save")
        self.stop_button.setEnabled(False)
        self.stop_button.clicked.connect(self.stop_recording)
        close = QPushButton("Close")
        close.clicked.connect(self.close)
        for w in (self.connect_button, self.record_button, self.stop_button):
            row.addWidget(w)
        row.addStretch(1)
        row.addWidget(close)
        layout.addLayout(row)
        self.timer = QTimer(self)
        self.timer.setInterval(100)
        self.timer.timeout.connect(self._tick)
        self.picker.refresh()

    # -- actions ------------------------------------------------------------------------
    def say(self, text: str) -> None:
        self.log.appendPlainText(time.strftime("%H:%M:%S  ") + text)

    def connect_stream(self, summary=None) -> None:
        summary = summary or self.picker.current()
        if summary is None:
            self.say("no stream chosen: start the capture system's LSL bridge, then press Refresh")
            return
        self._stop_source()
        self.state = "connecting"
        self.status.setText(f"Connecting to {summary.name}…")
        self.connect_button.setEnabled(False)
        source = MarkerSource(summary)

        def work(progress, stop):
            layout = source.open()
            wanted = marker_set_from_map(self.label_map).labels  # the session's marker set
            protocol_index(layout.labels, wanted, self.label_map, f"LSL stream {summary.name!r}")
            return source

        self.job = Job(work, self)
        self.job.jobFinished.connect(self._connected)
        self.job.jobFailed.connect(self._failed)
        self.job.start()

    def _connected(self, source: MarkerSource) -> None:
        self.source = source
        source.start()
        self.bars.set_labels(source.layout.labels)
        self.state = "preview"
        self.status.setText("Connected: check that every marker is seen, then start recording.")
        self.connect_button.setEnabled(True)
        self.record_button.setEnabled(True)
        self.timer.start()

    def _failed(self, message: str) -> None:
        self.state = "failed"
        self.status.setText("Cannot use this stream")
        self.say(message)
        self.connect_button.setEnabled(True)

    def start_recording(self) -> None:
        if self.source is None or self.state != "preview":
            return
        self.record_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        self.state = "countdown"
        self._t_count = time.monotonic() + self.countdown.value()
        self._tick()

    def _begin(self) -> None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = self.folder / f"calibration_live_{stamp}.c3d"
        s = self.source.summary
        try:
            self.recorder = Recorder(
                path, self.source.layout.labels, s.rate_hz, {"name": s.name, "source_id": s.source_id}
            )
        except (OSError, TrialFormatError) as exc:
            self._failed(f"cannot record into {self.folder}: {exc}")
            self.stop_button.setEnabled(False)
            return
        self.source.add_consumer(self.recorder.append)
        self.state = "recording"
        self._t_record = time.monotonic()
        self.say(f"recording to {path.name} (written to disk as it arrives)")

    def stop_recording(self) -> None:
        if self.state == "countdown":
            self.state = "preview"
            self.record_button.setEnabled(True)
            self.stop_button.setEnabled(False)
            self.status.setText("Countdown cancelled")
            return
        if self.state != "recording" or self.recorder is None:
            return
        self.source.remove_consumer(self.recorder.append)
        recorder, self.recorder = self.recorder, None
        self.stop_button.setEnabled(False)
        try:
            info = recorder.finish()
        except (OSError, TrialFormatError) as exc:
            self._failed(f"the recording could not be converted ({exc}); its samples stay in {recorder.dir}")
            return
        self.state = "done"
        self.record_button.setEnabled(True)
        if info is None:
            self.status.setText("Nothing was recorded (no sample arrived)")
            return
        self.saved = info.c3d
        gaps = f", {info.gaps} gap(s) kept as missing frames" if info.gaps else ""
        self.status.setText(f"Saved {info.c3d.name}: {info.samples} samples{gaps}")
        self.say(f"saved {info.c3d} ({info.samples} samples, {info.frames} frames{gaps})")
        self.recordingSaved.emit(str(info.c3d))
        self.state = "preview"

    def _recording_failed(self, src: MarkerSource) -> None:
        """A write failed (a full disk, ...): stop, keep every sample written, and tell the operator where."""
        recorder, self.recorder = self.recorder, None
        self.stop_button.setEnabled(False)
        self.state = "failed"
        cause = "The disk is full" if is_disk_full(src.exception) else f"Recording failed ({src.error})"
        try:
            info = recorder.finish()  # works if the cause was not the disk, or space was freed meanwhile
        except (OSError, TrialFormatError):
            recorder.close_for_recovery()
            info = None
        if info is not None:
            where = f"The {info.samples} samples recorded so far are saved in {info.c3d}."
            self.saved = info.c3d
            self.recordingSaved.emit(str(info.c3d))
        else:
            where = (
                f"The {recorder.samples} samples recorded so far are kept in {recorder.dir}; "
                "they become a C3D file when the session is next opened (free some space first)."
            )
        self.status.setText(f"{cause}: recording stopped")
        self.say(f"{cause}: recording stopped. {where}")
        self.failure_notice = QMessageBox(
            QMessageBox.Icon.Critical, "Recording stopped", f"{cause}: the recording stopped.\n\n{where}", parent=self
        )
        self.failure_notice.open()  # not modal: the dialog stays usable

    # -- the display timer --------------------------------------------------------------------
    def _tick(self) -> None:
        src = self.source
        if src is None:
            return
        for ev in src.drain_events():
            self.say(ev.message)
        rate = src.summary.rate_hz if src.summary.rate_hz > 0 else 100.0
        rows, _ = src.ring.latest(int(rate))
        if len(rows):
            self.bars.update_visible(np.isfinite(rows[:, 1:].reshape(len(rows), -1, 3)).all(axis=2))
        if src.state == "failed" and self.state == "recording":
            self._recording_failed(src)
            return
        if src.state == "lost":
            self.status.setText("Stream lost: what was recorded is kept; waiting for it to return…")
        elif self.state == "countdown":
            left = self._t_count - time.monotonic()
            if left <= 0:
                self._begin()
            else:
                self.status.setText(f"Recording starts in {left:.0f} s — hold the calibration pose")
        if self.state == "recording":
            elapsed = time.monotonic() - self._t_record
            self.status.setText(
                f"● Recording {elapsed:5.1f} / {self.duration.value():.0f} s   ({self.recorder.samples} samples)"
            )
            if elapsed >= self.duration.value():
                self.stop_recording()

    def _stop_source(self) -> None:
        if self.recorder is not None:
            self.stop_recording()
        if self.source is not None:
            self.source.stop()
            self.source = None

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt API)
        self.timer.stop()
        self._stop_source()  # a recording in progress is finished and saved, not dropped
        super().closeEvent(event)
