"""Calibration: load the trial(s), see their dropout, fit the model off the GUI thread, review, accept.

A marker placement is calibrated once, on one trial or on several (say one per digit, as some labs record it):
the model is fitted on all of them together, as ``handtrack calibrate SUBJECT MODEL T1 T2 ...`` does."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QFont, QPageSize, QPainter, QPdfWriter
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QFrame,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QMessageBox,
    QPushButton,
    QScrollArea,
    QSlider,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from handtrack.calibration.calibrate import CalibrationResult, calibrate
from handtrack.calibration.quality import QualityReport, acceptance_line, accepted_despite_failure
from handtrack.io import read_trial
from handtrack.io.markerdata import MarkerData
from handtrack.model.kinematics import HandKinematics
from handtrack.tracking.tracker import root_from_markers
from handtrack_app.views.dropout_view import DropoutRasterWidget
from handtrack_app.views.hand_view import HandViewPanel
from handtrack_app.views.report_cards import ReportCardsWidget
from handtrack_app.views.report_table import QualityTableWidget
from handtrack_app.workers import Job

TRIAL_FILTER = "Marker trials (*.c3d *.csv *.tsv *.trc *.txt);;All files (*)"


class CalibrationPage(QWidget):
    """Emits ``calibrationFinished(result)`` when fitted and ``modelAccepted(model)`` on accept."""

    calibrationFinished = Signal(object)
    modelAccepted = Signal(object)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.subject = None
        self.trials: list[MarkerData] = []  # the placement's calibration trials, fitted together
        self.trial: MarkerData | None = None  # the one of them shown (dropout raster, 3-D view)
        self.result: CalibrationResult | None = None
        self.job: Job | None = None
        layout = QVBoxLayout(self)
        row = QHBoxLayout()
        self.load_button = QPushButton("Load calibration trial(s)…")
        self.load_button.setToolTip(
            "One trial, or several of one marker placement (select them together): the model is fitted on all"
        )
        self.load_button.clicked.connect(self._choose)
        self.add_button = QPushButton("Add trial…")
        self.add_button.setToolTip("Add another trial of the same marker placement to the calibration")
        self.add_button.setEnabled(False)
        self.add_button.clicked.connect(self._choose_more)
        self.shown_box = QComboBox()  # which of several trials the raster and the 3-D view show
        self.shown_box.setToolTip("The trial shown in the dropout raster and the 3-D view")
        self.shown_box.setVisible(False)
        self.shown_box.currentIndexChanged.connect(self._show_trial)
        self.live_button = QPushButton("Record live…")
        self.live_button.setToolTip("Record the calibration trial from a motion-capture stream (LSL)")
        self.live_button.setEnabled(False)
        self.live_button.clicked.connect(self.open_live_dialog)
        self.folder: Path | None = None
        self.live_dialog = None
        self.label_map: dict[str, str] = {}
        self.trial_label = QLabel("No trial loaded")
        self.run_button = QPushButton("Calibrate")
        self.run_button.setEnabled(False)
        self.run_button.clicked.connect(self.run)
        self.accept_button = QPushButton("Accept model")
        self.accept_button.setEnabled(False)
        self.accept_button.clicked.connect(lambda: self.accept())  # not clicked(bool) as the reason
        self.report_button = QPushButton("Export report…")
        self.report_button.setEnabled(False)
        self.report_button.clicked.connect(self._choose_report)
        for w in (self.load_button, self.add_button, self.live_button):
            row.addWidget(w)
        row.addStretch(1)
        row.addWidget(self.run_button)
        row.addWidget(self.report_button)
        row.addWidget(self.accept_button)
        layout.addLayout(row)
        # the trial(s): which one is shown (of several), and what they are; a long name wraps, never widens the page
        trials_row = QHBoxLayout()
        self.shown_box.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.shown_box.setMinimumContentsLength(28)
        self.trial_label.setWordWrap(True)
        trials_row.addWidget(self.shown_box)
        trials_row.addWidget(self.trial_label, 1)
        layout.addLayout(trials_row)
        self.verdict_label = QLabel("")
        self.verdict_label.setStyleSheet("font-size: 14pt; font-weight: 600;")
        layout.addWidget(self.verdict_label)
        split = QSplitter(Qt.Orientation.Vertical)
        self.raster = DropoutRasterWidget()
        split.addWidget(self.raster)
        lower = QSplitter(Qt.Orientation.Horizontal)
        review = QWidget()
        rv = QVBoxLayout(review)
        rv.setContentsMargins(0, 0, 0, 0)
        self.cards = ReportCardsWidget()
        self.details_button = QPushButton("Details: every check…")
        self.details_button.setCheckable(True)
        self.table = QualityTableWidget()
        self.table.setVisible(False)
        self.details_button.toggled.connect(self.table.setVisible)
        self.details_button.toggled.connect(self.cards.setHidden)
        self.details_button.toggled.connect(
            lambda on: self.details_button.setText("Summary per digit" if on else "Details: every check…")
        )
        self.forced_label = QLabel("")
        self.forced_label.setWordWrap(True)
        # the report's notes: what came from the trial and what from priors, limits widened, frames left out
        self.notes_label = QLabel("")
        self.notes_label.setWordWrap(True)
        self.notes_label.setStyleSheet("color: #444;")
        self.notes_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.notes_label.setAlignment(Qt.AlignmentFlag.AlignTop | Qt.AlignmentFlag.AlignLeft)
        # a real trial's report carries a dozen notes: they scroll under the cards instead of pushing over them
        self.notes_area = QScrollArea()
        self.notes_area.setWidgetResizable(True)
        self.notes_area.setFrameShape(QFrame.Shape.NoFrame)
        self.notes_area.setWidget(self.notes_label)
        self.notes_area.setMinimumHeight(120)
        rv.addWidget(self.cards, 1)
        rv.addWidget(self.table, 1)
        rv.addWidget(self.notes_area, 1)
        rv.addWidget(self.forced_label)
        rv.addWidget(self.details_button)
        lower.addWidget(review)
        view_box = QWidget()
        vb = QVBoxLayout(view_box)
        vb.setContentsMargins(0, 0, 0, 0)
        self.view = HandViewPanel(view_box)
        vb.addWidget(self.view, 1)
        play_row = QHBoxLayout()
        self.play_button = QPushButton("Play")
        self.play_button.setCheckable(True)
        self.play_button.toggled.connect(self._play)
        self.scrubber = QSlider(Qt.Orientation.Horizontal)
        self.scrubber.setEnabled(False)
        self.scrubber.valueChanged.connect(self._show_frame)
        play_row.addWidget(self.play_button)
        play_row.addWidget(self.scrubber, 1)
        vb.addLayout(play_row)
        self.play_timer = QTimer(self)
        self.play_timer.timeout.connect(self._advance)
        lower.addWidget(view_box)
        lower.setSizes([700, 500])
        split.addWidget(lower)
        split.setSizes([160, 600])
        layout.addWidget(split, 1)

    def clear(self) -> None:
        """Forget the trials, the fit and the subject (another session is opened). A calibration still running is
        left to finish unseen: its model is the last session's subject's."""
        if self.job is not None:
            for signal in (self.job.jobFinished, self.job.jobFailed):
                signal.disconnect()
            self.job = None
        self._set_busy(False)
        self.play_button.setChecked(False)
        self.trials, self.trial, self.result, self.subject = [], None, None, None
        self.trial_label.setText("No trial loaded")
        self.verdict_label.setText("")
        self.verdict_label.setStyleSheet("font-size: 14pt; font-weight: 600;")
        for b in (self.run_button, self.accept_button, self.report_button, self.add_button, self.scrubber):
            b.setEnabled(False)
        self.shown_box.clear()
        self.shown_box.setVisible(False)
        self.table.setRowCount(0)
        self.cards.set_report(QualityReport(()))
        self.forced_label.setText("")
        self.notes_label.setText("")
        self.raster.reset()
        self.view.show_nothing()

    def set_subject(self, subject) -> None:
        self.subject = subject
        self.run_button.setEnabled(self.trial is not None and subject is not None and self.job is None)

    def set_folder(self, folder: str | Path) -> None:
        """The session folder: live recordings are saved there."""
        self.folder = Path(folder)
        self.live_button.setEnabled(True)

    def open_live_dialog(self) -> None:
        from handtrack_app.pages.live_record_dialog import LiveRecordDialog

        if self.folder is None:
            return
        if self.live_dialog is None:
            self.live_dialog = LiveRecordDialog(self.folder, self.label_map, parent=self)
            self.live_dialog.recordingSaved.connect(self.load_trial)
        self.live_dialog.show()

    def close_live_dialog(self) -> None:
        if self.live_dialog is not None:
            self.live_dialog.close()

    def _choose(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self, "Calibration trial(s)", "", TRIAL_FILTER)
        if paths:
            self.load_trials(paths)

    def _choose_more(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self, "Add calibration trial(s)", "", TRIAL_FILTER)
        if paths:
            self.load_trials(paths, add=True)

    def load_trial(self, path: str | Path) -> bool:
        """Calibrate from this one trial (replacing those loaded)."""
        return self.load_trials([path])

    def load_trials(self, paths, add: bool = False) -> bool:
        """Calibrate from these trials (``add``: and those already loaded), fitted together: one marker placement.
        A file that cannot be read is named in a message and nothing changes: the trials loaded before stay."""
        read = list(self.trials) if add else []
        seen = {Path(t.source).resolve() for t in read}
        for path in paths:
            where = Path(path).resolve()
            if where in seen:  # each file once, however its path is written
                continue
            seen.add(where)
            try:
                trial = read_trial(path).select(label_map=self.label_map)
                if read and trial.labels != read[0].labels:
                    raise ValueError(
                        f"{trial.source}: its markers differ from {read[0].source}'s; the trials calibrated together "
                        "must share one marker set"
                    )
            except ValueError as exc:
                QMessageBox.warning(
                    self, "Cannot use this trial", f"{exc}\n\nChoose another file, or check its marker labels."
                )
                return False
            read.append(trial)
        if not read or (add and len(read) == len(self.trials)):
            return bool(read)
        self.trials = read
        if self.result is not None:  # the previous fit belongs to other trials: review it no longer
            self.result = None
            self.verdict_label.setText("New trial loaded: calibrate again")
            self.verdict_label.setStyleSheet("font-size: 14pt; font-weight: 600;")
            self.accept_button.setEnabled(False)
            self.report_button.setEnabled(False)
            self.table.setRowCount(0)
            self.cards.set_report(QualityReport(()))
            self.forced_label.setText("")
            self.notes_label.setText("")
        self.trial_label.setText(self._trials_text())
        self.shown_box.blockSignals(True)
        self.shown_box.clear()
        self.shown_box.addItems([f"{Path(t.source).name} ({t.n_frames} frames)" for t in read])
        self.shown_box.setCurrentIndex(0)
        self.shown_box.blockSignals(False)
        self.shown_box.setVisible(len(read) > 1)
        self.add_button.setEnabled(True)
        self._show_trial(0)
        self.run_button.setEnabled(self.subject is not None)
        return True

    def _trials_text(self) -> str:
        """One trial: its name, frames, length and rate; several: how many and their frames in all. Then the trials'
        notices (e.g. a forearm marker not exported), each with its trial's name when there are several."""
        ts = self.trials
        if len(ts) == 1:
            t = ts[0]
            text = f"{Path(t.source).name}: {t.n_frames} frames, {t.duration_s:.1f} s at {t.rate_hz:g} Hz"
        else:
            text = f"{len(ts)} trials fitted together: {sum(t.n_frames for t in ts)} frames, "
            text += f"{sum(t.duration_s for t in ts):.1f} s"
        for t in ts:
            where = f"{Path(t.source).name}: " if len(ts) > 1 else ""
            text += "".join(f"\nNote: {where}{n.split(': ', 1)[-1]}" for n in t.notices)
        return text

    def _show_trial(self, k: int) -> None:
        """Show trial ``k`` of those loaded in the dropout raster and the 3-D view."""
        if not 0 <= k < len(self.trials):
            return
        trial = self.trial = self.trials[k]
        self.raster.set_visibility(trial.visible(), trial.rate_hz, labels=trial.labels)
        self.scrubber.blockSignals(True)
        self.scrubber.setRange(0, trial.n_frames - 1)
        self.scrubber.setValue(0)
        self.scrubber.blockSignals(False)
        self.scrubber.setEnabled(True)
        self.view.reframe()  # a new trial: its hand may lie anywhere in the lab
        self._show_frame(0)

    def _first_frame(self) -> int:
        """The shown trial's first frame among the trials' frames as calibration concatenated them."""
        k = next(i for i, t in enumerate(self.trials) if t is self.trial)
        return sum(t.n_frames for t in self.trials[:k])

    def run(self) -> None:
        if not self.trials or self.subject is None:
            return
        subject, trials = self.subject, list(self.trials)
        self._set_busy(True)
        self.verdict_label.setText("Calibrating…" if len(trials) == 1 else f"Calibrating on {len(trials)} trials…")
        self.job = Job(lambda progress, stop: calibrate(subject, trials), self)
        self.job.jobFinished.connect(self._finished)
        self.job.jobFailed.connect(self._failed)
        self.job.start()

    def _set_busy(self, busy: bool) -> None:
        """While a calibration runs, its trials stay as they are (its frames are theirs): no load, add or fit."""
        self.run_button.setEnabled(not busy and bool(self.trials) and self.subject is not None)
        self.load_button.setEnabled(not busy)
        self.add_button.setEnabled(not busy and bool(self.trials))
        self.live_button.setEnabled(not busy and self.folder is not None)

    def _finished(self, result: CalibrationResult) -> None:
        self.result = result
        self.job = None
        self._set_busy(False)
        self.table.set_report(result.report)
        self.cards.set_report(result.report)
        self.notes_label.setText("\n".join(f"• {n[0].upper()}{n[1:]}" for n in result.report.notes))
        self.view.set_model(result.model, self.trial.labels if self.trial is not None else None)
        self.forced_label.setText("")
        colour = {"pass": "#2e7d32", "warn": "#ef6c00", "fail": "#c62828"}[result.report.verdict]
        self.verdict_label.setText(f"Calibration quality: {result.report.verdict.upper()}")
        self.verdict_label.setStyleSheet(f"font-size: 14pt; font-weight: 600; color: {colour};")
        failed = result.report.verdict == "fail"
        self.accept_button.setText("Accept anyway…" if failed else "Accept model")
        self.accept_button.setToolTip(
            "The verdict is FAIL: accepting asks for a reason, kept in the model" if failed else ""
        )
        self.accept_button.setEnabled(True)
        self.report_button.setEnabled(True)
        self._show_frame(self.scrubber.value())
        self.calibrationFinished.emit(result)

    def _failed(self, message: str) -> None:
        self.job = None
        self._set_busy(False)
        self.verdict_label.setText("Calibration failed")
        QMessageBox.warning(
            self, "Calibration failed", f"{message}\n\nFix the trial or the subject entries and try again."
        )

    def _show_frame(self, frame: int) -> None:
        if self.trial is None:
            return
        joints = predicted = None
        first = self._first_frame() if self.result is not None else 0
        fi = self.result.frame_index - first if self.result is not None else np.zeros(0, int)
        mine = np.flatnonzero((fi >= 0) & (fi < self.trial.n_frames))  # the fitted frames of the trial shown
        if len(mine):
            k = int(mine[np.argmin(np.abs(fi[mine] - frame))])  # the nearest frame the model was fitted on
            kin = HandKinematics(self.result.model)
            q = root_from_markers(kin, np.nan_to_num(self.trial.points[fi[k]]), self.trial.visible()[fi[k]])
            angles = self.result.angles_rad[k]  # 23, or 24 with the palm arch
            q[6 : 6 + len(angles)] = angles
            pts = kin.points(q)
            joints, predicted = pts[kin.n_markers :], pts[: kin.n_markers]
            frame = int(fi[k])
        self.view.show_frame(self.trial.points[frame], joints, predicted if joints is not None else None)

    def _play(self, on: bool) -> None:
        if on:
            self.play_timer.start(33)  # ~30 updates per second, 4 frames a step (real time at 120 Hz)
        else:
            self.play_timer.stop()
        self.play_button.setText("Pause" if on else "Play")

    def _advance(self) -> None:
        nxt = self.scrubber.value() + 4
        self.scrubber.setValue(nxt if nxt <= self.scrubber.maximum() else 0)

    def _choose_report(self) -> None:
        path, _ = QFileDialog.getSaveFileName(
            self, "Export calibration report", "calibration_report.pdf", "PDF (*.pdf);;PNG image (*.png)"
        )
        if path:
            self.export_report(path)

    def export_report(self, path: str | Path) -> Path:
        """The review for the lab notebook: verdict, every check with its hint, and a picture of the page."""
        path = Path(path)
        picture = self.window().screen().grabWindow(self.window().winId()) if self.window().isVisible() else self.grab()
        if path.suffix.lower() == ".png":
            picture.save(str(path))
            return path
        writer = QPdfWriter(str(path))
        writer.setPageSize(QPageSize(QPageSize.PageSizeId.A4))
        writer.setResolution(150)
        painter = QPainter(writer)
        width = writer.width()
        subject = self.subject.subject if self.subject else "?"
        y = 60
        painter.setFont(QFont("Sans", 14, QFont.Weight.Bold))
        painter.drawText(0, y, f"HandTrack calibration report: {subject}")
        y += 40
        painter.setFont(QFont("Sans", 9))
        painter.drawText(0, y, self.trial_label.text())
        y += 50
        painter.setFont(QFont("Monospace", 7))
        for line in self.report_lines():
            if y > writer.height() - 40:
                writer.newPage()
                y = 40
            painter.drawText(0, y, line)
            y += 22
        writer.newPage()
        scaled = picture.scaledToWidth(width, Qt.TransformationMode.SmoothTransformation)
        painter.drawPixmap(0, 0, scaled)
        painter.end()
        return path

    def report_lines(self) -> list[str]:
        """The exported report's text: the acceptance of a failing model (with its reason) first, then every check."""
        if self.result is None:
            return ["no calibration yet"]
        forced = acceptance_line(self.result.model.meta)
        return ([forced] if forced else []) + self.result.report.text().splitlines()

    def accept(self, reason: str | None = None) -> bool:
        """Accept the model; a failing one only with a reason (asked for here), which the model keeps."""
        if self.result is None:
            return False
        model = self.result.model
        if self.result.report.verdict == "fail":
            if reason is None:
                reason, ok = QInputDialog.getText(
                    self,
                    "Accept a failing calibration",
                    "The calibration FAILED some checks. Why use it anyway? (kept in the model and the report)",
                )
                if not ok:
                    return False
            try:
                meta = accepted_despite_failure(model.meta, reason, "app")
            except ValueError as exc:
                QMessageBox.information(self, "A reason is needed", str(exc))
                return False
            model = replace(model, meta=meta)
            self.result = replace(self.result, model=model)
            self.forced_label.setText(acceptance_line(meta))
        self.modelAccepted.emit(model)
        return True
