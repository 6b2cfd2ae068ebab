"""Tracking: one or many trials in a worker (progress, cancel), plots, 3-D playback, export."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QUrl, Signal
from PySide6.QtGui import QDesktopServices
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QLabel,
    QListWidget,
    QMessageBox,
    QProgressBar,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from handtrack.io.mot import angles_csv_to_mot
from handtrack.io.results import write_angles_csv, write_positions_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.tracking.api import TrackingResult
from handtrack.tracking.batch import track_batch, trial_files
from handtrack_app.views.angle_plots import AnglePlotsWidget
from handtrack_app.views.batch_summary import BatchSummaryWidget
from handtrack_app.views.dropout_view import DropoutRasterWidget
from handtrack_app.views.hand_view import HandViewPanel
from handtrack_app.views.settings_panel import SettingsPanelWidget
from handtrack_app.workers import Job

TRIAL_FILTER = "Marker trials (*.c3d *.csv *.tsv *.trc *.txt);;All files (*)"


class TrackingPage(QWidget):
    """Emits ``batchFinished(results)`` ({trial path: TrackingResult}) and ``exported(folder)``."""

    batchFinished = Signal(object)
    exported = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = None
        self.kin: HandKinematics | None = None
        self.batch_paths: list[str] = []  # the trials of the last batch, in the summary table's order
        self.batch_fraction: dict[int, float] = {}
        self.results: dict[str, TrackingResult] = {}
        self.label_map: dict[str, str] = {}
        self.trials: dict[str, object] = {}
        self.positions: dict[str, np.ndarray] = {}  # per trial, computed once for playback
        self.job: Job | None = None
        layout = QHBoxLayout(self)
        left = QVBoxLayout()
        self.files = QListWidget()
        add = QPushButton("Add trials…")
        add.clicked.connect(self._choose)
        add_folder = QPushButton("Add a folder of trials…")
        add_folder.clicked.connect(self._choose_folder)
        self.track_button = QPushButton("Track")
        self.track_button.clicked.connect(self.run)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        self.cancel_button.clicked.connect(self.cancel)
        self.progress = QProgressBar()
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.export_button = QPushButton("Export CSVs and OpenSim .mot…")
        self.export_button.setEnabled(False)
        self.export_button.clicked.connect(self._choose_export)
        self.settings = SettingsPanelWidget()
        for w in (
            QLabel("Trials to track"),
            self.files,
            add,
            add_folder,
            self.track_button,
            self.cancel_button,
            self.progress,
            self.status,
            self.export_button,
            self.settings,
        ):
            left.addWidget(w)
        left.addStretch(1)
        holder = QWidget()
        holder.setLayout(left)
        holder.setMaximumWidth(380)
        layout.addWidget(holder)
        right = QSplitter(Qt.Orientation.Vertical)
        self.plots = AnglePlotsWidget()
        self.raster = DropoutRasterWidget()
        self.view = HandViewPanel()
        self.summary = BatchSummaryWidget()
        self.summary.trialChosen.connect(self._summary_clicked)
        data = QSplitter(Qt.Orientation.Vertical)  # the angles over the dropout raster, on one time axis
        data.addWidget(self.plots)
        data.addWidget(self.raster)
        data.setSizes([560, 150])
        data.setMinimumWidth(420)
        below = QSplitter(Qt.Orientation.Horizontal)  # the 3-D hand beside them, tall enough to fill
        below.addWidget(data)
        below.addWidget(self.view)
        below.setStretchFactor(0, 3)
        below.setStretchFactor(1, 2)
        below.setSizes([600, 400])
        right.addWidget(self.summary)
        right.addWidget(below)
        right.setSizes([120, 740])
        layout.addWidget(right, 1)
        self.files.currentTextChanged.connect(self.show_trial)
        self.plots.cursorMoved.connect(self._cursor)

    def set_model(self, model) -> None:
        self.model = model
        self.kin = HandKinematics(model)
        self.view.set_model(model)

    def clear(self) -> None:
        """Forget the trials, results and model of the session before (another session is being opened): its
        trials are not this subject's, and its model must not track the new session's trials."""
        if self.job is not None:  # a batch still running: cancelled, and what it still sends is not shown
            self.job.cancel()
            for signal in (self.job.jobNotified, self.job.jobFinished, self.job.jobFailed):
                signal.disconnect()
            self.job = None
        self.track_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.progress.setValue(0)
        self.files.clear()
        for table in (self.results, self.trials, self.positions):
            table.clear()
        self.batch_paths, self.batch_fraction = [], {}
        self.summary.set_trials([])
        self.model = self.kin = None
        self.export_button.setEnabled(False)
        self.status.setText("")

    def add_trials(self, paths) -> None:
        """Add trial files; one file is listed once however its path is written (relative, absolute, a link)."""
        for p in paths:
            resolved = str(Path(p).resolve())
            if not self.files.findItems(resolved, Qt.MatchFlag.MatchExactly):
                self.files.addItem(resolved)

    def _choose_folder(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Folder of trials")
        if folder:
            self.add_folder(folder)

    def add_folder(self, folder: str | Path) -> int:
        """Add every marker trial in ``folder`` (not HandTrack's own outputs); returns how many were new."""
        before = self.files.count()
        self.add_trials([str(p) for p in trial_files(folder)])
        return self.files.count() - before

    def _summary_clicked(self, k: int) -> None:
        path = self.batch_paths[k]
        if path in self.results:
            self.files.setCurrentRow([self.files.item(i).text() for i in range(self.files.count())].index(path))

    def _choose(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self, "Trials to track", "", TRIAL_FILTER)
        self.add_trials(paths)

    def run(self) -> None:
        if self.model is None:
            QMessageBox.information(self, "No model yet", "Calibrate and accept a model first.")
            return
        paths = [self.files.item(i).text() for i in range(self.files.count())]
        if not paths:
            return
        model, options, label_map = self.model, self.settings.options(), dict(self.label_map)
        smooth = self.settings.smooth.isChecked()

        def work(progress, should_stop, notify):
            track_batch(
                model,
                paths,
                options,
                label_map,
                smooth,
                on_progress=lambda k, frac: notify(("progress", k, frac)),
                on_done=lambda k, data, result, summary, pos: notify(("done", k, data, result, summary, pos)),
                on_failed=lambda k, message: notify(("failed", k, message)),
                should_stop=should_stop,
            )
            return paths

        self.batch_paths = paths
        self.batch_fraction = dict.fromkeys(range(len(paths)), 0.0)
        self.summary.set_trials(paths)
        self.progress.setRange(0, 1000)
        self.progress.setValue(0)
        self.track_button.setEnabled(False)
        self.cancel_button.setEnabled(True)
        self.status.setText(f"Tracking {len(paths)} trial(s) on {min(len(paths), os.cpu_count() or 1)} process(es)…")
        self.job = Job(work, self, notify=True)
        self.job.jobNotified.connect(self._batch_event)
        self.job.jobFinished.connect(self._finished)
        self.job.jobFailed.connect(self._failed)
        self.job.start()

    def _batch_event(self, event) -> None:
        """Per-trial progress and results, as they come from the pool (in the GUI thread)."""
        kind, k = event[0], event[1]
        path = self.batch_paths[k]
        if kind == "progress":
            self.batch_fraction[k] = event[2]
            self.summary.set_status(k, f"tracking {100 * event[2]:.0f} %")
        elif kind == "done":
            _, _, data, result, summary, positions = event
            self.results[path], self.trials[path], self.positions[path] = result, data, positions
            self.batch_fraction[k] = 1.0
            self.summary.set_summary(k, summary)
            self.export_button.setEnabled(True)
        else:
            self.batch_fraction[k] = 1.0
            self.summary.set_status(k, "failed: " + event[2], failed=True)
        self.progress.setValue(int(1000 * sum(self.batch_fraction.values()) / max(1, len(self.batch_fraction))))

    def cancel(self) -> None:
        if self.job is not None:
            self.job.cancel()

    def _finished(self, paths) -> None:
        results = {p: self.results[p] for p in paths if p in self.results}
        self.track_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.export_button.setEnabled(bool(self.results))
        failed = len(paths) - len(results)
        self.status.setText(
            f"Tracked {len(results)} of {len(paths)} trial(s)"
            + (f"; {failed} failed (see the table)" if failed else "")
        )
        if results:
            first = next(iter(results))
            self.files.setCurrentRow([self.files.item(i).text() for i in range(self.files.count())].index(first))
            self.show_trial(first)
        self.batchFinished.emit(results)

    def _failed(self, message: str) -> None:
        self.track_button.setEnabled(True)
        self.cancel_button.setEnabled(False)
        self.export_button.setEnabled(bool(self.results))
        self.status.setText(message.splitlines()[0])
        if message.startswith("cancelled"):
            for k, frac in self.batch_fraction.items():
                if frac < 1.0:
                    self.summary.set_status(k, "cancelled")
        if not message.startswith("cancelled"):
            QMessageBox.warning(self, "Tracking failed", f"{message}\n\nCheck the trial file and its labels.")

    def show_trial(self, path: str) -> None:
        result = self.results.get(path)
        if result is None:
            return
        self.plots.set_arch(self.kin.model.arch_ratio)
        self.plots.set_states(result.states, result.rate_hz, result.first_frame, result.fit_rms_mm, result.sd)
        trial = self.trials[path]
        self.view.reframe()  # another trial: its hand may lie elsewhere in the lab
        self.raster.set_visibility(trial.visible(), result.rate_hz, labels=trial.labels, first_frame=result.first_frame)
        flagged = [t for t, f in enumerate(result.flags) if "reinit:" in f or "misfit:" in f]
        self.raster.set_flags((result.first_frame + np.array(flagged, dtype=float)) / result.rate_hz)
        self._cursor(result.first_frame / result.rate_hz)

    def _cursor(self, seconds: float) -> None:
        path = self.files.currentItem().text() if self.files.currentItem() else None
        result = self.results.get(path)
        if result is None:
            return
        t = int(np.clip(round(seconds * result.rate_hz) - result.first_frame, 0, len(result.states) - 1))
        tracked = np.isfinite(result.states[t]).all()
        joints = self.positions[path][t] if tracked else None
        predicted = self.kin.points(result.states[t])[: self.kin.n_markers] if tracked else None
        self.view.show_frame(self.trials[path].points[t], joints, predicted)
        self.plots.set_cursor((result.first_frame + t) / result.rate_hz)

    def _choose_export(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Export to folder")
        if folder:
            self.export(folder)
            QDesktopServices.openUrl(QUrl.fromLocalFile(folder))  # show the operator what was written

    def export(self, folder: str | Path) -> list[Path]:
        folder = Path(folder)
        written = []
        for path, result in self.results.items():
            stem = Path(path).stem
            a, p, m = folder / f"{stem}_angles.csv", folder / f"{stem}_positions.csv", folder / f"{stem}_angles.mot"
            write_angles_csv(
                a, result.states, result.rate_hz, result.n_missing, result.first_frame, result.fit_rms_mm,
                result.flags, self.kin.model.arch_ratio,
            )  # fmt: skip
            write_positions_csv(p, self.positions[path], result.rate_hz, result.first_frame)
            angles_csv_to_mot(a, m, stem)  # for OpenSim
            written += [a, p, m]
        self.status.setText(f"Exported {len(written)} files to {folder}")
        self.exported.emit(str(folder))
        return written
