"""Live tracking: connect to a marker stream, track every sample, watch angles, dropout and the hand.

The tracking runs in its own process, ``handtrack live`` (the headless engine of
``core.streaming``): it records the raw stream, writes the angle rows, and publishes the angles as
a JointAngles LSL stream. The engine's latency therefore does not depend on what the GUI is
painting, and a GUI that hangs or dies loses nothing. This page listens to the marker stream and
to the engine's JointAngles stream and redraws from their buffers on a ~30 Hz timer; the engine
reports its counts and latency once a second on stdout (JSON lines).

Run states: idle -> starting -> running -> stopping -> idle | failed.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from PySide6.QtCore import QElapsedTimer, QProcess, Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QHBoxLayout,
    QLabel,
    QMessageBox,
    QPlainTextEdit,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from handtrack.io.markerdata import TrialFormatError
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import N_STATES, marker_set_from_map
from handtrack.streaming.channels import protocol_index
from handtrack.streaming.listen import StreamListener
from handtrack.streaming.lsl import ANGLES_TYPE
from handtrack.streaming.source import MarkerSource
from handtrack.tracking.options import TrackerOptions, option_argv
from handtrack_app.views.dropout_view import DropoutRasterWidget
from handtrack_app.views.hand_view import HandViewPanel
from handtrack_app.views.live_views import RollingAnglesWidget
from handtrack_app.views.stream_picker import StreamPickerWidget

REDRAW_MS = 30  # ~33 redraws of the plots per second (>= 30 with a margin for a slow tick)
POLL_S = 0.03  # the page's own stream readers fetch in batches: the display needs no per-sample wake-ups
RASTER_EVERY = 3  # the dropout raster at ~11 Hz
HAND_EVERY = 6  # the 3-D hand at ~5.5 Hz: without a GPU one render costs ~20 ms of CPU (measured: at 11 Hz
# it took a quarter of a core, and the tracker's p99 latency rose by about 1.5 ms on 2 cores)
WINDOW_S = 10.0


def engine_command(
    model_path: Path, angles: Path, stream: str, publish: str, record: Path | None, opts: TrackerOptions
):
    """The ``handtrack live`` command line the page runs, with the session's tracker options."""
    cmd = [sys.executable, "-m", "handtrack", "live", str(model_path), "-o", str(angles), "--stream", stream]
    cmd += ["--publish", publish, "--status-json", *option_argv(opts)]
    if record is not None:
        cmd += ["--record", str(record)]
    return cmd


def _set_batch(on: bool) -> None:
    """Linux: run the GUI thread (and threads it starts meanwhile, which inherit it) as SCHED_BATCH while live.

    A batch thread does not preempt others when it wakes, so the tracker process and the capture
    stream get a core promptly even while the plots repaint. Allowed without root; the engine
    resets itself to the normal policy if it inherited this one. Elsewhere it does nothing.
    """
    if not hasattr(os, "SCHED_BATCH"):
        return
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH if on else os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass


class LivePage(QWidget):
    """Emits ``liveStopped(angles_csv)`` when a live run ends with its file written."""

    liveStopped = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.model = None
        self.kin: HandKinematics | None = None
        self.folder: Path | None = None
        self.options = TrackerOptions()
        self.label_map: dict[str, str] = {}
        self.label_map_path: str | None = None
        self.engine: QProcess | None = None
        self.markers: MarkerSource | None = None
        self.angles: StreamListener | None = None
        self.marker_index: np.ndarray | None = None
        self.marker_labels: tuple[str, ...] | None = None  # the rows of marker_index
        self.angles_path: Path | None = None
        self.record_path: Path | None = None
        self.last_status: dict = {}
        self.summary: dict = {}
        self.engine_error = ""  # the engine's one-line reason when it fails
        self.engine_options: dict | None = None
        self.failure_notice: QMessageBox | None = None
        self.state = "idle"
        self.redraws = 0
        self._ticks = 0
        self._fps_clock = QElapsedTimer()
        self._fps_count = 0
        self.fps = 0.0
        layout = QVBoxLayout(self)
        self.picker = StreamPickerWidget()
        layout.addWidget(self.picker)
        row = QHBoxLayout()
        self.record_box = QCheckBox("also record the raw stream (C3D in the session folder)")
        self.record_box.setChecked(True)
        self.start_button = QPushButton("Start live tracking")
        self.start_button.clicked.connect(self.start)
        self.stop_button = QPushButton("Stop")
        self.stop_button.setEnabled(False)
        self.stop_button.clicked.connect(self.stop)
        row.addWidget(self.record_box)
        row.addStretch(1)
        row.addWidget(self.start_button)
        row.addWidget(self.stop_button)
        layout.addLayout(row)
        self.status = QLabel("Calibrate (or open a session with a model), then connect to a stream.")
        self.status.setStyleSheet("font-size: 12pt; font-weight: 600;")
        layout.addWidget(self.status)
        self.figures = QLabel("")
        layout.addWidget(self.figures)
        split = QSplitter(Qt.Orientation.Horizontal)
        self.plots = RollingAnglesWidget(WINDOW_S)
        split.addWidget(self.plots)
        right = QSplitter(Qt.Orientation.Vertical)
        self.view = HandViewPanel()
        right.addWidget(self.view)
        self.raster = DropoutRasterWidget()
        self.raster.setXRange(-WINDOW_S, 0, padding=0)
        right.addWidget(self.raster)
        right.setSizes([500, 180])
        split.addWidget(right)
        split.setSizes([700, 500])
        layout.addWidget(split, 1)
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumHeight(90)
        layout.addWidget(self.log)
        self.timer = QTimer(self)
        self.timer.setInterval(REDRAW_MS)
        self.timer.timeout.connect(self.redraw)

    # -- inputs from the main window ---------------------------------------------------------
    def set_model(self, model) -> None:
        self.model = model
        self.kin = HandKinematics(model)
        self.view.set_model(model)
        if self.state == "idle":
            self.status.setText(f"Model ready ({model.hand} hand): pick the stream and press Start live tracking.")

    def forget_model(self) -> None:
        """Another session is opened: its subject is not tracked with the last one's model (a live run still going
        keeps the model it started with until it stops)."""
        if self.state in ("starting", "running", "stopping"):
            return
        self.model = self.kin = None
        self.status.setText("No model yet: accept a calibrated model on the calibration step first.")

    def set_folder(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def say(self, text: str) -> None:
        self.log.appendPlainText(time.strftime("%H:%M:%S  ") + text)

    # -- run states ------------------------------------------------------------------------------
    def start(self, summary=None) -> None:
        summary = summary or self.picker.current()
        if self.model is None or self.folder is None:
            QMessageBox.information(self, "No model yet", "Open a session and accept a calibrated model first.")
            return
        if summary is None:
            self.say("no stream chosen: start the capture system's LSL bridge, then press Refresh")
            return
        if self.state in ("starting", "running", "stopping"):
            return
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = self.folder / "live"  # results beside, not among, the trials
        out.mkdir(exist_ok=True)
        model_path = out / f"{stamp}_model.json"  # the model this run used, kept with its results
        self.model.save(model_path)
        self.angles_path = out / f"{stamp}_angles.csv"
        self.record_path = self.folder / f"live_{stamp}.c3d" if self.record_box.isChecked() else None
        self.publish = f"HandTrack joint angles ({summary.name})"
        self.stream = summary
        self.last_status, self.summary = {}, {}
        self.engine_error = ""
        self.engine = QProcess(self)
        self.engine.setWorkingDirectory(str(Path(__file__).resolve().parents[2]))
        self.engine.readyReadStandardOutput.connect(self._engine_stdout)
        self.engine.readyReadStandardError.connect(self._engine_stderr)
        self.engine.finished.connect(self._engine_finished)
        cmd = engine_command(model_path, self.angles_path, summary.name, self.publish, self.record_path, self.options)
        if self.label_map_path:
            cmd += ["--labels", self.label_map_path]
        self.state = "starting"
        self.engine_options = None
        self.say(f"tracker settings: {' '.join(option_argv(self.options)) or 'the defaults'}")
        self.start_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        self.status.setText(f"Starting the tracker on {summary.name}…")
        self.engine.start(cmd[0], cmd[1:])

    def _engine_stdout(self) -> None:
        while self.engine is not None and self.engine.canReadLine():
            line = bytes(self.engine.readLine()).decode(errors="replace").strip()
            if not line.startswith("{"):
                if line:
                    self.say(line)
                continue
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                self.say(line)
                continue
            if msg.get("event") == "ready":
                self.engine_options = msg.get("options")  # the settings the tracker process really runs with
                self._engine_ready()
            elif msg.get("event") == "status":
                self.last_status = msg
            elif msg.get("event") == "summary":
                self.summary = msg

    def _engine_stderr(self) -> None:
        text = bytes(self.engine.readAllStandardError()).decode(errors="replace")
        for line in text.splitlines():
            if line.strip():
                self.say(line.removeprefix("handtrack: "))
            if line.startswith("handtrack: error: "):
                self.engine_error = line.removeprefix("handtrack: error: ")

    def _engine_ready(self) -> None:
        try:
            self.markers = MarkerSource(self.stream, poll_s=POLL_S)
            layout = self.markers.open()
            self.marker_labels = (
                self.kin.marker_labels if self.kin is not None else marker_set_from_map(self.label_map).labels
            )
            self.marker_index = protocol_index(layout.labels, self.marker_labels, self.label_map, self.stream.name)
            self.markers.start()
            self.angles = StreamListener(self.publish, ANGLES_TYPE, WINDOW_S * 1.5, poll_s=POLL_S)
        except TrialFormatError as exc:
            self.say(f"display only: {exc}")
        self.state = "running"
        self.status.setText(f"Tracking {self.stream.name} live")
        where = f"angles → live/{self.angles_path.name}"
        if self.record_path is not None:
            where += f", raw stream → {self.record_path.name}"
        self.say(where)
        self.redraws = 0
        self._fps_count = 0
        self._fps_clock.start()
        _set_batch(True)  # while live, painting yields the CPU to the tracker and the stream
        self.timer.start()

    def stop(self) -> None:
        if self.engine is None or self.state not in ("starting", "running"):
            return
        self.state = "stopping"
        self.status.setText("Stopping: the tracker finishes its files…")
        self.engine.terminate()  # SIGTERM: the engine stops as on Ctrl-C and finishes its files
        if not self.engine.waitForFinished(15000):
            self.engine.kill()

    def _engine_finished(self, code: int, _status) -> None:
        _set_batch(False)
        self._engine_stdout()
        self._engine_stderr()
        self.timer.stop()
        for listener in (self.markers, self.angles):
            if listener is not None:
                listener.stop()
        self.redraw()
        stopping = self.state == "stopping"
        ok = code == 0 and self.angles_path is not None and self.angles_path.exists()
        self.state = "idle" if ok else "failed"
        self.start_button.setEnabled(True)
        self.stop_button.setEnabled(False)
        s = self.summary
        if ok:
            text = f"Stopped: {s.get('samples', 0)} samples, {s.get('tracked', 0)} tracked"
            if "latency_p99_ms" in s:
                text += f"; latency median {s['latency_p50_ms']:.1f} ms, p99 {s['latency_p99_ms']:.1f} ms"
            self.status.setText(text)
            self.say(f"stopped; angles in live/{self.angles_path.name}")
            self.liveStopped.emit(str(self.angles_path))
        else:
            why = "stopped" if stopping else "ended on its own"
            self.status.setText(f"The tracker {why} with an error (exit code {code}); see the log")
            if self.engine_error:
                self.failure_notice = QMessageBox(
                    QMessageBox.Icon.Critical, "Live tracking stopped", self.engine_error, parent=self
                )
                self.failure_notice.open()  # not modal
        self.engine = None

    # -- redraw from the buffers ---------------------------------------------------------------
    def redraw(self) -> None:
        if self.angles is None:
            return
        rows, _ = self.angles.ring.latest()
        if len(rows):
            self.plots.update_rows(rows)
            self._ticks += 1
            if self._ticks % RASTER_EVERY == 0:
                self._draw_raster()
            elif self._ticks % HAND_EVERY == 1:
                self._draw_hand(rows[-1])
        self.redraws += 1
        self._fps_count += 1
        ms = self._fps_clock.elapsed()
        if ms >= 1000:
            self.fps = 1000.0 * self._fps_count / ms
            self._fps_count = 0
            self._fps_clock.restart()
            self._show_figures()

    def _show_figures(self) -> None:
        s = self.last_status
        if not s:
            return
        lost = self.markers is not None and self.markers.state == "lost"
        state = "LOST — waiting for the stream to return" if lost or s.get("state") == "lost" else "running"
        lat = (
            f"latency (last 5 s) median {s['latency_p50_ms']:.1f} ms, p99 {s['latency_p99_ms']:.1f} ms"
            if "latency_p99_ms" in s
            else "latency —"
        )
        self.figures.setText(
            f"{state} · {s['samples']} samples · {s['tracked']} tracked · {lat} · rejected {s['rejected']} · "
            f"{self.fps:.0f} redraws/s"
        )

    def _marker_rows(self, n: int) -> np.ndarray | None:
        if self.markers is None or self.markers.ring is None:
            return None
        raw, _ = self.markers.ring.latest(n)
        if not len(raw):
            return None
        return raw[:, 1:].reshape(len(raw), -1, 3)[:, self.marker_index]

    def _draw_raster(self) -> None:
        rate = self.stream.rate_hz if self.stream.rate_hz > 0 else 100.0
        pts = self._marker_rows(int(WINDOW_S * rate))
        if pts is not None:
            self.raster.set_visibility(np.isfinite(pts).all(axis=2), rate, ending_now=True, labels=self.marker_labels)

    def _draw_hand(self, row: np.ndarray) -> None:
        pts = self._marker_rows(1)
        if pts is None:
            return
        x = row[1 : 1 + N_STATES].copy()
        joints = predicted = None
        if np.isfinite(x).all():
            x[3:] = np.radians(x[3:])
            model_pts = self.kin.points(x)
            joints, predicted = model_pts[self.kin.n_markers :], model_pts[: self.kin.n_markers]
        self.view.show_frame(pts[0], joints, predicted)

    def shutdown(self) -> None:
        """Stop cleanly when the window closes (the engine finishes its files, nothing is dropped)."""
        if self.engine is not None:
            self.stop()
