"""What the kill tests' child processes run (see ``tests/forkserver.py``): each writer's real code.

Each target prints, with flush, what it has handed to the OS so far (``saved N`` / ``samples N``),
so that after the kill the test knows which data must be on disk.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "sample_data" / "truth" / "model.json"


def warm_core() -> None:
    """Load the compiled kernels into the server before it forks (children then start at once)."""
    import handtrack.cli  # noqa: F401
    import handtrack.streaming.headless  # noqa: F401
    from handtrack.model.params import HandModel
    from handtrack.streaming.live import warm_up

    warm_up(HandModel.load(MODEL), 120.0)
    import handtrack.calibration.calibrate  # noqa: F401
    import handtrack.tracking.stream  # noqa: F401


def warm_app() -> None:
    """Import the app (PySide6, VTK, pyqtgraph) without creating a QApplication."""
    warm_core()
    import handtrack_app.main_window  # noqa: F401
    import handtrack_app.pages.live_record_dialog  # noqa: F401


def live_record(out_dir: str, stream: str) -> int:
    """``handtrack live --record`` as the CLI runs it, printing the samples tracked 20 times a second."""
    from handtrack.model.params import HandModel
    from handtrack.streaming.headless import LiveJob, run_live

    out = Path(out_dir)

    def status(d: dict) -> None:
        if d.get("event") == "status":
            print(f"samples {d['samples']}", flush=True)
        else:
            print(json.dumps(d), flush=True)

    job = LiveJob(
        out / "a.csv", out / "p.csv", stream, duration_s=60.0, record=out / "raw.c3d", wait_s=10.0, status_every_s=0.05
    )
    summary = run_live(HandModel.load(MODEL), job, status)
    print(summary.text(), flush=True)
    return 0


def _qt_app(settings_dir: str):
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, settings_dir)
    return QApplication.instance() or QApplication(sys.argv[:1])


def record_dialog(folder: str, stream: str, settings_dir: str) -> int:
    """The calibration step's live-recording dialog: connect, record; prints the samples on disk."""
    from PySide6.QtCore import QTimer

    from handtrack.streaming.lsl import find_marker_streams
    from handtrack_app.pages.live_record_dialog import LiveRecordDialog

    app = _qt_app(settings_dir)
    found = find_marker_streams(10.0, name=stream)
    dialog = LiveRecordDialog(folder)
    dialog.countdown.setValue(0)
    dialog.duration.setValue(600)
    dialog.show()

    def tick() -> None:
        if dialog.state == "preview" and dialog.recorder is None:
            dialog.start_recording()
        if dialog.recorder is not None:
            print(f"samples {dialog.recorder.samples}", flush=True)  # every append returned: in the OS

    timer = QTimer()
    timer.setInterval(20)
    timer.timeout.connect(tick)
    timer.start()
    dialog.connect_stream(found[0])
    return app.exec()


def autosave(folder: str, settings_dir: str) -> int:
    """The app on a session: edit the notes (autosaved) and save the subject, over and over."""
    from dataclasses import replace

    from PySide6.QtCore import QTimer

    from handtrack_app.main_window import MainWindow

    app = _qt_app(settings_dir)
    window = MainWindow(folder)
    window.show()
    subject = window.session.subject
    count = {"i": 0}

    def edit() -> None:
        i = count["i"]
        window.session_page.notes.setPlainText(f"edit {i}")  # textChanged -> autosave of session.json
        print(f"saved notes {i}", flush=True)
        if i % 4 == 0:
            window._subject_saved(replace(subject, subject=f"S{i:05d}"))
            print(f"saved subject {i}", flush=True)
        count["i"] += 1

    timer = QTimer()
    timer.setInterval(0)
    timer.timeout.connect(edit)
    timer.start()
    print("ready", flush=True)
    return app.exec()
