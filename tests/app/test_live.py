"""Live pages over real LSL on loopback: record the calibration trial, track live, recover after a crash."""

from __future__ import annotations

import shutil
import threading
import uuid

import numpy as np
import pytest

from handtrack.io import read_trial
from handtrack.io.markerdata import MarkerData
from handtrack.io.results import read_angles_csv
from handtrack.model.params import HandModel
from handtrack.streaming.lsl import find_marker_streams
from handtrack.streaming.recorder import Recorder, partial_dir
from handtrack.streaming.replay import replay
from handtrack_app.main_window import MainWindow
from handtrack_app.pages.live_page import LivePage
from handtrack_app.pages.live_record_dialog import LiveRecordDialog
from tests.conftest import SAMPLE


@pytest.fixture(scope="module")
def head():
    data = read_trial(SAMPLE / "pinch.c3d")
    return MarkerData(data.labels, data.rate_hz, data.points[:960], "pinch-head")


def _replaying(data, rate_scale=2.0, loop=False, wait_s=30.0):
    name = f"ht-gui-{uuid.uuid4().hex[:8]}"
    stop = threading.Event()

    def run():
        try:
            replay(data, name, rate_scale, loop, stop, wait_for_consumer_s=wait_s)
        except TimeoutError:  # nobody connected: expected where the page refuses the stream
            pass

    th = threading.Thread(target=run, daemon=True)
    th.start()
    found = find_marker_streams(5.0, name=name)
    assert found
    return found[0], stop, th


def test_record_calibration_trial_live(qtbot, tmp_path, head):
    summary, stop, th = _replaying(head)
    dialog = LiveRecordDialog(tmp_path)
    qtbot.addWidget(dialog)
    dialog.show()
    dialog.countdown.setValue(0)
    dialog.duration.setValue(5)
    dialog.connect_stream(summary)
    qtbot.waitUntil(lambda: dialog.state == "preview", timeout=10000)
    # every marker of the file is present in its first second: the bars say so
    qtbot.waitUntil(lambda: dialog.bars.percent.size == 24 and dialog.bars.percent.min() > 0, timeout=5000)
    with qtbot.waitSignal(dialog.recordingSaved, timeout=15000) as saved:
        dialog.start_recording()
    th.join(10)
    dialog.close()
    stop.set()
    rec = read_trial(saved.args[0])
    assert rec.labels == head.labels and rec.rate_hz == pytest.approx(head.rate_hz * 2)
    # the recording is a contiguous run of the source's samples (it started after the preview)
    first = (
        int(np.nanargmin(np.abs(head.points[:, 4, 0] - rec.points[0, 4, 0])))
        if np.isfinite(rec.points[0, 4, 0])
        else None
    )
    assert rec.n_frames >= 2 * head.rate_hz * 0.9 and first is not None
    np.testing.assert_allclose(rec.points, head.points[first : first + rec.n_frames], atol=1e-3, equal_nan=True)
    assert "saved" in dialog.log.toPlainText()


def test_live_page_tracks_plots_and_writes(qtbot, tmp_path, head):
    model = HandModel.load(SAMPLE / "truth" / "model.json")
    summary, stop, th = _replaying(head)
    page = LivePage()
    qtbot.addWidget(page)
    page.resize(1200, 800)
    page.show()
    page.set_model(model)
    page.set_folder(tmp_path)
    page.start(summary)
    qtbot.waitUntil(lambda: page.state == "running", timeout=30000)
    qtbot.waitUntil(lambda: page.last_status.get("samples", 0) >= head.n_frames, timeout=30000)
    qtbot.wait(300)
    assert page.redraws > 10
    x, y = page.plots.curves[0][1].getData()
    assert len(x) > 100 and np.isfinite(y).any() and x.max() <= 0
    assert "samples" in page.figures.text() and "latency" in page.figures.text()
    with qtbot.waitSignal(page.liveStopped, timeout=20000) as stopped:
        page.stop()
    stop.set()
    angles = read_angles_csv(stopped.args[0])
    assert angles.shape[0] == head.n_frames and np.isfinite(angles[:, 5:31]).all()
    # what the page showed is what the engine wrote (the published angles, last 10 s)
    shown = page.angles.ring.latest()[0]
    tail = angles[-len(shown) :, 2:31]
    np.testing.assert_allclose(shown[:, 1:30], tail, atol=1e-3)
    raw = read_trial(page.record_path)
    np.testing.assert_allclose(raw.points, head.points, atol=1e-3, equal_nan=True)
    assert page.summary["samples"] == head.n_frames and page.state == "idle"


def test_live_page_says_why_a_stream_cannot_be_tracked(qtbot, tmp_path, head):
    model = HandModel.load(SAMPLE / "truth" / "model.json")
    short = MarkerData(head.labels[:-1] + ("XX",), head.rate_hz, head.points, "renamed")
    summary, stop, th = _replaying(short, wait_s=8.0)
    page = LivePage()
    qtbot.addWidget(page)
    page.set_model(model)
    page.set_folder(tmp_path)
    page.start(summary)
    qtbot.waitUntil(lambda: page.state == "failed", timeout=30000)
    stop.set()
    assert "lacks protocol marker(s) L_TIP" in page.log.toPlainText()
    assert not list((tmp_path / "live").glob("*_angles.csv*"))  # no file that looks like a result
    th.join(15)


def test_opening_a_session_recovers_a_cut_short_recording(qtbot, tmp_path, head):
    folder = tmp_path / "S01"
    folder.mkdir()
    shutil.copy(SAMPLE / "calibration.c3d", folder)
    rec = Recorder(folder / "calibration_live.c3d", head.labels, head.rate_hz, {"name": "x"})
    rec.append(np.arange(200) / head.rate_hz, head.points[:200])
    rec.abandon()  # the app was killed here
    window = MainWindow(folder)
    qtbot.addWidget(window)
    assert not partial_dir(folder / "calibration_live.c3d").exists()
    assert not (folder / "calibration_live.c3d").exists()  # a name a later recording may take
    recovered = list(folder.glob("calibration_live.recovered-*.c3d"))
    assert len(recovered) == 1 and recovered[0] in window.session.recovered
    assert window.session_page.recovered.count() == 2 and not window.session_page.recovered.isHidden()
    back = read_trial(recovered[0])
    np.testing.assert_allclose(back.points, head.points[:200], atol=1e-3, equal_nan=True)
    assert "recovered 200 samples" in window.statusBar().currentMessage()
    assert window.recovery_notice.text().startswith("recovered 200 samples")
