"""The main window: the operator's steps on the left, the current step on the right."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import QFileDialog, QHBoxLayout, QListWidget, QMainWindow, QMessageBox, QStackedWidget, QWidget

from handtrack import __version__
from handtrack.calibration.thickness import estimated_labels
from handtrack.io.labels import load_label_map
from handtrack.model.layout import marker_set_from_map
from handtrack.model.params import HandModel
from handtrack.session import SessionFolder, SessionState
from handtrack.streaming.recorder import recover_unfinished
from handtrack.tracking.options import TrackerOptions
from handtrack_app import settings as app_settings
from handtrack_app.pages.calibration_page import CalibrationPage
from handtrack_app.pages.live_page import LivePage
from handtrack_app.pages.session_page import SessionPage
from handtrack_app.pages.thickness_page import ThicknessPage
from handtrack_app.pages.tracking_page import TrackingPage

STEPS = ("session", "subject", "calibration", "tracking", "live")
STEP_TITLES = {
    "session": "1  Session",
    "subject": "2  Thicknesses",
    "calibration": "3  Calibration",
    "tracking": "4  Tracking & export",
    "live": "5  Live tracking",
}


class MainWindow(QMainWindow):
    """Top-level window; ``sessionOpened(folder)`` when a session folder is opened."""

    sessionOpened = Signal(str)

    def __init__(self, session: str | Path | None = None) -> None:
        super().__init__()
        self.setWindowTitle("HandTrack")
        self.resize(1400, 900)
        self.session: SessionFolder | None = None
        self.state = SessionState()
        self.model: HandModel | None = None
        central = QWidget(self)
        layout = QHBoxLayout(central)
        self.steps = QListWidget()
        self.steps.addItems([STEP_TITLES[s] for s in STEPS])
        self.steps.setMaximumWidth(200)
        self.steps.setMinimumWidth(180)  # the step names stay readable whatever the page beside them needs
        self.steps.setStyleSheet("QListWidget { font-size: 12pt; } QListWidget::item { padding: 8px; }")
        self.stack = QStackedWidget()
        self.session_page = SessionPage()
        self.subject_page = ThicknessPage()
        self.calibration_page = CalibrationPage()
        self.tracking_page = TrackingPage()
        self.live_page = LivePage()
        for page in (self.session_page, self.subject_page, self.calibration_page, self.tracking_page, self.live_page):
            self.stack.addWidget(page)
        layout.addWidget(self.steps)
        layout.addWidget(self.stack, 1)
        self.setCentralWidget(central)
        self.steps.currentRowChanged.connect(self._go)
        self.session_page.sessionChosen.connect(self.open_session)
        self.session_page.detailsEdited.connect(self._details_edited)
        self.session_page.labelMapChosen.connect(self.set_label_map)
        self.subject_page.subjectSaved.connect(self._subject_saved)
        self.calibration_page.modelAccepted.connect(self._model_accepted)
        self.tracking_page.exported.connect(lambda folder: self.statusBar().showMessage(f"Exported to {folder}"))
        self.tracking_page.settings.optionsChanged.connect(self.set_tracker_options)
        self._build_menus()
        self.statusBar().showMessage("Ready: open or create a session")
        self.steps.setCurrentRow(0)
        if session is not None:
            self.open_session(session)

    # -- navigation and session -------------------------------------------------------
    def _go(self, row: int) -> None:
        self.stack.setCurrentIndex(row)
        if self.session is not None and 0 <= row < len(STEPS):
            self.state.step = STEPS[row]
            self._autosave()

    def go_to(self, step: str) -> None:
        self.steps.setCurrentRow(STEPS.index(step))

    def open_session(self, path: str | Path) -> None:
        path = Path(path)
        try:
            path.mkdir(parents=True, exist_ok=True)
            session = SessionFolder.open(path)
        except (ValueError, OSError) as exc:
            QMessageBox.warning(self, "Cannot open session", f"{exc}\n\nChoose a folder you can write to.")
            return
        recovered = recover_unfinished(session.path)  # recordings cut short by a crash or a killed process
        if recovered:
            session = SessionFolder.open(path)
        self.session = session
        self.state = SessionState.load(session.path)
        self.set_label_map(self.state.label_map or "", save=False)
        try:
            options = TrackerOptions.from_dict(self.state.tracker_options)
        except ValueError as exc:
            QMessageBox.warning(self, "Tracking settings reset", f"session.json: {exc}\n\nThe defaults are used.")
            options = TrackerOptions()
        self.tracking_page.settings.set_options(options)
        self.set_tracker_options(options, save=False)
        self.calibration_page.set_folder(session.path)
        self.live_page.set_folder(session.path)
        self.session_page.folder_label.setText(str(session.path))
        self.session_page.show_recovered([p.relative_to(session.path) for p in session.recovered])
        self.session_page.operator.setText(self.state.operator)
        self.session_page.notes.blockSignals(True)
        self.session_page.notes.setPlainText(self.state.notes)
        self.session_page.notes.blockSignals(False)
        self.calibration_page.clear()  # the previous session's trials, fit and subject are another subject's
        self.subject_page.clear_subject()
        if session.subject is not None:
            self.subject_page.set_subject(session.subject)
            self.calibration_page.set_subject(session.subject)
        elif session.subject_error:
            self.statusBar().showMessage(session.subject_error)
        cal = [t for t in session.trials if t.stem.lower().startswith("calibration")]
        # the trials of the accepted model, or else the first calibration file: the others (a retake, a recording
        # recovered after a crash) are the operator's to add, never fitted unasked
        chosen = [Path(p) for p in (self.state.calibration_trials or [])] or cal[:1]
        others = [p.name for p in cal if p not in chosen]
        gone = [p for p in chosen if not p.exists()]
        if len(gone) < len(chosen):  # the calibration's trials (those still there; a missing one is said below)
            self.calibration_page.load_trials([p for p in chosen if p.exists()])
        self.tracking_page.clear()  # the previous session's trials and model are another subject's
        self.live_page.forget_model()
        self.model = None
        # the task trials: neither the calibration's nor any other calibration file
        self.tracking_page.add_trials([str(t) for t in session.trials if t not in chosen and t not in cal])
        if session.model_path is not None:
            try:
                self.model = HandModel.load(session.model_path)
                self.tracking_page.set_model(self.model)
                self.live_page.set_model(self.model)
            except ValueError as exc:
                QMessageBox.warning(self, "Model not loaded", f"{exc}\n\nCalibrate again to make a new model.")
        self.setWindowTitle(f"HandTrack — {session.name}")
        app_settings.remember_session(str(session.path))
        self.session_page.refresh_recent()
        self.statusBar().showMessage(f"Opened {session.path}")
        if others:
            self.statusBar().showMessage(
                f"Opened {session.path}; other calibration files here: {', '.join(others)} (Add trial… fits them too)"
            )
        if gone:
            self.statusBar().showMessage(
                f"Opened {session.path}; calibration trial(s) no longer there: {', '.join(str(p) for p in gone)}"
            )
        if recovered:
            self.recovery_notice = QMessageBox(
                QMessageBox.Icon.Information, "Recording recovered", "\n".join(recovered), parent=self
            )
            self.recovery_notice.open()  # not modal: the operator reads it and goes on
            self.statusBar().showMessage("; ".join(recovered))
        self.go_to(self.state.step if self.state.step in STEPS else "subject")
        self.sessionOpened.emit(str(session.path))

    def _autosave(self) -> None:
        if self.session is not None:
            self.state.operator = self.session_page.operator.text()
            self.state.notes = self.session_page.notes.toPlainText()
            self.state.save(self.session.path)

    def set_label_map(self, path: str, save: bool = True) -> bool:
        """Use the label map at ``path`` ("" = none) for every trial and stream read from now on."""
        try:
            mapping = load_label_map(path or None)
        except ValueError as exc:
            QMessageBox.warning(self, "Label map not used", f"{exc}\n\nThe previous marker set stays in use.")
            self.session_page.show_label_map(self.state.label_map)
            return False
        for page in (self.calibration_page, self.tracking_page, self.live_page):
            page.label_map = mapping
        self.subject_page.set_bracelet_needed(marker_set_from_map(mapping).is_bracelet)
        self.live_page.label_map_path = path or None
        if self.calibration_page.live_dialog is not None:
            self.calibration_page.live_dialog.label_map = mapping
        self.session_page.show_label_map(path)
        self.state.label_map = path or None
        if save:
            self._autosave()
            self.statusBar().showMessage(f"Marker set: {Path(path).stem if path else 'protocol labels'}")
        return True

    def set_tracker_options(self, options: TrackerOptions, save: bool = True) -> None:
        """The session's tracker settings, used by offline and live tracking alike (and saved with the session)."""
        self.live_page.options = options
        self.state.tracker_options = options.to_dict()
        if save:
            self._autosave()

    def _details_edited(self) -> None:
        self._autosave()

    def _subject_saved(self, subject) -> None:
        if self.session is None:
            QMessageBox.information(self, "No session", "Open or create a session first; the subject is saved in it.")
            return
        subject.save(self.session.path / "subject.json")
        self.calibration_page.set_subject(subject)
        self.statusBar().showMessage(f"Saved {self.session.path / 'subject.json'}")
        self.go_to("calibration")

    def _model_accepted(self, model: HandModel) -> None:
        if self.session is None:
            return
        model.save(self.session.path / "MODEL.json")
        result = self.calibration_page.result
        if result is not None and result.subject is not None and estimated_labels(result.subject):
            result.subject.save(
                self.session.path / "subject.json"
            )  # the estimates, flagged, replace the nominal values
        self.model = model
        self.tracking_page.set_model(model)
        self.live_page.set_model(model)
        if self.calibration_page.trials:
            self.state.calibration_trials = [t.source for t in self.calibration_page.trials]
        self._autosave()
        self.statusBar().showMessage(f"Model accepted and saved to {self.session.path / 'MODEL.json'}")
        self.go_to("tracking")

    # -- menus -----------------------------------------------------------------------------
    def _build_menus(self) -> None:
        file_menu = self.menuBar().addMenu("&File")
        new_action = QAction("&New session…", self)
        new_action.setShortcut(QKeySequence.StandardKey.New)
        new_action.triggered.connect(self._choose_session)
        file_menu.addAction(new_action)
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

    def _about(self) -> None:
        import numpy
        import pyqtgraph
        import PySide6
        import vtkmodules

        QMessageBox.about(
            self,
            "About HandTrack",
            f"HandTrack {__version__}\nWhole-hand kinematics with an extended Kalman filter (after Fu & Santello 2010).\n\n"
            f"PySide6 {PySide6.__version__} · pyqtgraph {pyqtgraph.__version__} · VTK {vtkmodules.__version__} · numpy {numpy.__version__}",
        )

    def closeEvent(self, event) -> None:  # noqa: N802 (Qt API)
        self._autosave()
        self.live_page.shutdown()
        self.calibration_page.close_live_dialog()
        for job in (self.calibration_page.job, self.tracking_page.job):
            if job is not None and job.running():
                job.cancel()
                job.wait(5000)
        super().closeEvent(event)
