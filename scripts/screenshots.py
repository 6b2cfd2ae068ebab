"""Screenshots of every step of the app on a copy of the sample session (for the README).

Run (needs a display; under CI-like machines use Xvfb):
    xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python scripts/screenshots.py [OUTDIR]
Writes step1_session.png ... step5_live.png, real_qualisys_calibration.png and real_qualisys_placement.png (default
OUTDIR: resources/screenshots).
The whole screen is grabbed, so the VTK (OpenGL) view is captured too.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from PySide6.QtCore import QTimer  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

from handtrack.io import read_trial  # noqa: E402
from handtrack.streaming.recorder import Recorder  # noqa: E402
from handtrack.streaming.replay import replay  # noqa: E402
from handtrack_app.main_window import MainWindow  # noqa: E402


def _splinted_session(folder: Path) -> None:
    """A simulated subject whose little finger is held still through the calibration trial."""
    from handtrack.io.c3d import write_c3d
    from handtrack.io.markerdata import MarkerData
    from handtrack.model.kinematics import HandKinematics
    from handtrack.model.layout import MARKER_LABELS, STATE_INDEX
    from handtrack.simulate.session import subject_of
    from handtrack.simulate.subject import make_subject
    from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe

    folder.mkdir(parents=True, exist_ok=True)
    model = make_subject(61, "right")
    rng = np.random.default_rng(61)
    q = calibration_trajectory(rng, 30.0)
    for j in ("MCP_flex", "MCP_abd", "PIP_flex", "DIP_flex"):
        q[:, STATE_INDEX[f"L_{j}"]] = q[0, STATE_INDEX[f"L_{j}"]]
    obs, _ = observe(HandKinematics(model), q, rng)
    write_c3d(MarkerData(MARKER_LABELS, RATE_HZ, obs, "splint"), folder / "calibration.c3d")
    subject_of(model).save(folder / "subject.json")


def _arched_session(folder: Path) -> None:
    """Population subject 0 with a palm that arches (its pinch and grasp trials to track)."""
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session

    simulate_session(folder, 0, offset_mm=OFFSET_MM, population=True, arch=True)


REAL_TRIAL = ROOT / "tests" / "data" / "realdata" / "qualisys-hand-flexion" / "Middle_flexion_trial0.csv"
QUALISYS_MAP = ROOT / "resources" / "label_maps" / "qualisys-ganguly-2021.json"
PLACEMENT_TRIALS = [REAL_TRIAL.with_name(f"{n}_flexion_trial0.csv") for n in ("Index", "Pinky", "Ring")]


def _real_subject(window: MainWindow) -> None:
    """The subject page filled as for the real recordings: their label map, no calipers (thicknesses estimated)."""
    window.set_label_map(str(QUALISYS_MAP))
    page = window.subject_page
    page.subject_edit.setText("G01")
    page.estimate_box.setChecked(True)
    page.save_button.click()


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "resources" / "screenshots"
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp())
    session = tmp / "SIM01"
    shutil.copytree(ROOT / "sample_data", session, ignore=shutil.ignore_patterns("session.json", "MODEL.json"))
    # a recording the app was killed in the middle of: opening the session recovers it (step1b)
    head = read_trial(session / "calibration.c3d")
    cut = Recorder(session / "calibration_live_20261215-101500.c3d", head.labels, head.rate_hz, {"name": "Qualisys"})
    cut.append(np.arange(1200) / head.rate_hz, head.points[:1200])
    cut.abandon()
    app = QApplication.instance() or QApplication([])
    window = MainWindow(session)
    window.resize(1580, 960)
    window.move(0, 0)
    window.show()

    def shoot(name: str) -> None:
        app.primaryScreen().grabWindow(0).copy(0, 0, 1580, 990).save(str(out / name))
        print("wrote", out / name)

    def shoot_widget(widget, name: str) -> None:
        top_left = widget.mapTo(window, widget.rect().topLeft())
        app.primaryScreen().grabWindow(0).copy(top_left.x(), top_left.y(), widget.width(), widget.height()).save(
            str(out / name)
        )
        print("wrote", out / name)

    steps = []

    def calibrated() -> bool:
        page = window.calibration_page
        return page.result is not None and page.run_button.isEnabled()

    def tracked(folder: str = "SIM01"):
        return lambda: any(folder in str(p) for p in window.tracking_page.results)

    def later(ms, fn):
        steps.append((ms, fn))

    later(1200, lambda: (window.go_to("session"), None))
    later(600, lambda: shoot("step1b_recovered.png"))
    later(100, lambda: window.recovery_notice.close())
    later(600, lambda: shoot("step1_session.png"))
    later(100, lambda: window.go_to("subject"))
    later(300, lambda: window.subject_page.fields["I_PIP"].setFocus())  # the field being edited, on the diagram
    later(600, lambda: shoot("step2_thicknesses.png"))
    later(100, lambda: (window.go_to("calibration"), window.calibration_page.run()))
    later(calibrated, lambda: window.calibration_page.scrubber.setValue(1500))
    later(800, lambda: shoot("step3_calibration_review.png"))
    later(100, lambda: window.calibration_page.accept())
    later(300, lambda: window.tracking_page.run())
    later(tracked(), lambda: window.tracking_page.plots.set_cursor(12.0) or window.tracking_page._cursor(12.0))
    later(800, lambda: shoot("step4_tracking.png"))
    for preset in ("dorsal", "radial", "palmar"):  # the 3-D hand from the three presets, the panel alone
        later(
            100,
            lambda p=preset: (
                window.tracking_page.view.labels.setChecked(p == "radial"),
                window.tracking_page.view.view.set_preset(p),
            ),
        )
        later(700, lambda p=preset: shoot_widget(window.tracking_page.view, f"step4_hand_{p}.png"))
    # live: the sample pinch trial replayed as an LSL stream stands in for the capture system
    stop = threading.Event()
    pinch = read_trial(session / "pinch.c3d")
    later(
        100,
        lambda: threading.Thread(
            target=replay, args=(pinch, "Qualisys (replay)", 1.0, True, stop), daemon=True
        ).start(),
    )
    later(1500, lambda: (window.go_to("live"), window.live_page.picker.refresh()))
    later(2500, lambda: window.live_page.start())
    later(9000, lambda: shoot("step5_live.png"))
    later(100, lambda: window.live_page.stop())
    later(1500, lambda: (window.go_to("calibration"), window.calibration_page.open_live_dialog()))
    later(2500, lambda: window.calibration_page.live_dialog.connect_stream())
    later(3000, lambda: window.calibration_page.live_dialog.start_recording())
    later(5500, lambda: shoot("step3b_record_live.png"))
    later(100, lambda: (window.calibration_page.live_dialog.close(), stop.set()))
    # a population subject whose palm arches: calibration fits the arch, the ring and little plots carry it
    arched = tmp / "ARCH00"
    later(500, lambda: _arched_session(arched))
    later(100, lambda: window.open_session(arched))
    later(100, lambda: (window.go_to("calibration"), window.calibration_page.run()))
    later(calibrated, lambda: shoot("step3d_review_arch.png"))
    later(100, lambda: window.calibration_page.accept())
    later(300, lambda: window.tracking_page.run())
    later(tracked("ARCH00"), lambda: window.tracking_page.plots.set_cursor(20.0) or window.tracking_page._cursor(20.0))
    later(800, lambda: shoot("step4b_tracking_arch.png"))
    # a calibration whose little finger never moved (a splint): the review says so on its card
    failing = tmp / "SPLINT"
    later(500, lambda: _splinted_session(failing))
    later(100, lambda: window.open_session(failing))
    later(100, lambda: (window.go_to("calibration"), window.calibration_page.run()))
    later(calibrated, lambda: shoot("step3c_review_fail.png"))
    # a real Qualisys trial (the study's own marker set through its label map, thicknesses estimated): one finger
    # moves, so the review fails the rest and asks for a reason to accept it
    real = tmp / "G01"
    later(100, lambda: (real.mkdir(), window.open_session(real)))
    later(300, lambda: _real_subject(window))
    later(100, lambda: (window.go_to("calibration"), window.calibration_page.load_trial(REAL_TRIAL)))
    later(100, lambda: window.calibration_page.run())
    later(calibrated, lambda: None)
    later(1500, lambda: shoot("real_qualisys_calibration.png"))  # the 3-D view draws the model a moment later
    # three trials of one marker placement (index, little and ring flexion), calibrated together as a lab would
    later(100, lambda: window.calibration_page.load_trials(PLACEMENT_TRIALS))
    later(100, lambda: window.calibration_page.run())
    later(calibrated, lambda: window.calibration_page.shown_box.setCurrentIndex(1))
    later(1500, lambda: shoot("real_qualisys_placement.png"))
    later(500, lambda: app.quit())

    def run(k=0):
        if k < len(steps):
            ms, fn = steps[k]
            if callable(ms):  # wait until it holds (a calibration or tracking run in the background)
                QTimer.singleShot(200, lambda: (fn(), run(k + 1)) if ms() else run(k))
            else:
                QTimer.singleShot(ms, lambda: (fn(), run(k + 1)))

    run()
    app.exec()
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
