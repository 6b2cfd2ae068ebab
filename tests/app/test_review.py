"""The calibration review as an operator meets it: cards per digit first, details behind a toggle, and a
failing calibration accepted only with a reason that the model and the report keep."""

from __future__ import annotations

import json
import shutil

import numpy as np
from PySide6.QtCore import Qt

from handtrack.calibration.quality import report_cards
from handtrack.cli import main
from handtrack.io import read_trial
from handtrack.io.c3d import write_c3d
from handtrack.model.layout import MARKER_LABELS, STATE_INDEX
from handtrack_app.main_window import MainWindow
from tests.conftest import SAMPLE
from tests.core.helpers import calibration_case

LITTLE = [STATE_INDEX[f"L_{j}"] for j in ("MCP_flex", "MCP_abd", "PIP_flex", "DIP_flex")]


def _frozen_little_session(tmp_path):
    """A calibration trial in which the little finger never moves (a splint): its range of motion fails."""
    subject, trial, _, _ = calibration_case(seed=61, freeze=tuple(LITTLE))
    folder = tmp_path / "S02"
    folder.mkdir()
    write_c3d(trial, folder / "calibration.c3d")
    subject.save(folder / "subject.json")
    return folder


def test_cards_summarise_and_a_failing_model_is_accepted_with_a_reason(qtbot, tmp_path, monkeypatch):
    folder = _frozen_little_session(tmp_path)
    window = MainWindow(folder)
    qtbot.addWidget(window)
    window.resize(1400, 900)
    window.go_to("calibration")
    cal = window.calibration_page
    with qtbot.waitSignal(cal.calibrationFinished, timeout=120_000) as done:
        qtbot.mouseClick(cal.run_button, Qt.MouseButton.LeftButton)
    report = done.args[0].report
    assert report.verdict == "fail"
    cards = {c.name: c for c in report_cards(report)}
    assert cards["little"].verdict == "fail" and "little" in cards["little"].sentence
    assert cards["index"].verdict == "pass" and cards["index"].sentence.startswith("all ")
    shown = {w.title.text(): w for w in cal.cards.cards if not w.isHidden()}
    assert len(shown) == 6 and any("Little" in t and "redo" in t for t in shown)
    assert cal.table.isHidden()  # the full table is behind the details toggle
    # the report's notes are shown, among them where the model's parameters came from
    notes = cal.notes_label.text()
    assert notes.count("•") == len(report.notes) and "From priors" in notes and "From the trial" in notes
    cal.details_button.click()
    assert not cal.table.isHidden() and cal.table.rowCount() == len(report.checks) and cal.cards.isHidden()
    assert cal.accept_button.text() == "Accept anyway…" and cal.accept_button.isEnabled()
    # cancelling the reason dialog accepts nothing; an empty reason is refused
    monkeypatch.setattr("PySide6.QtWidgets.QInputDialog.getText", lambda *a, **k: ("", False))
    qtbot.mouseClick(cal.accept_button, Qt.MouseButton.LeftButton)
    assert not (folder / "MODEL.json").exists()
    monkeypatch.setattr("PySide6.QtWidgets.QInputDialog.getText", lambda *a, **k: ("little finger splinted", True))
    qtbot.mouseClick(cal.accept_button, Qt.MouseButton.LeftButton)
    meta = json.loads((folder / "MODEL.json").read_text())["meta"]
    assert meta["accepted_despite_fail"]["reason"] == "little finger splinted"
    assert meta["accepted_despite_fail"]["via"] == "app"
    assert cal.report_lines()[0].startswith("Accepted despite FAIL (app, ")
    assert cal.report_lines()[0].endswith("little finger splinted")
    pdf = cal.export_report(tmp_path / "report.pdf")
    assert pdf.stat().st_size > 1000
    assert window.stack.currentWidget() is window.tracking_page


def test_cli_force_records_that_the_model_was_forced(tmp_path, capsys):
    folder = _frozen_little_session(tmp_path)
    out = tmp_path / "MODEL.json"
    args = ["calibrate", str(folder / "subject.json"), str(folder / "calibration.c3d"), "-o", str(out)]
    assert main(args) == 2 and not out.exists()
    assert main(args + ["--force"]) == 0
    forced = json.loads(out.read_text())["meta"]["accepted_despite_fail"]
    assert forced["via"] == "cli" and forced["reason"] == "forced (--force on the command line)"
    assert "Accepted despite FAIL (cli, " in capsys.readouterr().out
    shutil.rmtree(folder)
    assert SAMPLE.exists()


def test_the_thickness_diagram_numbers_the_form_and_follows_the_field(qtbot):
    from handtrack.model.nominal import NOMINAL_THICKNESS_MM
    from handtrack_app.pages.thickness_page import ThicknessPage, typical_range_mm
    from handtrack_app.views.hand_diagram import ORDER

    page = ThicknessPage()
    qtbot.addWidget(page)
    page.show()
    page.activateWindow()
    qtbot.waitActive(page)
    assert ORDER[0] == "T_TM" and ORDER[4] == "I_MCP" and len(ORDER) == 20  # thumb first, proximal to distal
    for k, lab in enumerate(ORDER, start=1):
        assert page.diagram.number(lab) == k
        lo, hi = typical_range_mm(lab)
        assert lo < NOMINAL_THICKNESS_MM[lab] < hi and page.fields[lab].placeholderText() == f"{lo:.0f}–{hi:.0f}"
    page.fields["R_DIP"].setFocus()
    qtbot.waitUntil(lambda: page.diagram.current == "R_DIP", timeout=2000)
    page.fields["T_TIP"].setFocus()
    qtbot.waitUntil(lambda: page.diagram.current == "T_TIP", timeout=2000)
    page.fields["marker_height"].setFocus()  # not a thickness: the highlight stays where it was
    qtbot.wait(50)
    assert page.diagram.current == "T_TIP"
    assert not page.diagram.grab().isNull()


def test_clicking_a_plot_moves_the_3d_hand_there(qtbot, tmp_path):
    from PySide6.QtCore import QPointF

    from handtrack.model.params import HandModel
    from handtrack_app.pages.tracking_page import TrackingPage

    page = TrackingPage()
    qtbot.addWidget(page)
    page.resize(1400, 900)
    page.show()
    page.set_model(HandModel.load(SAMPLE / "truth" / "model.json"))
    page.add_trials([str(SAMPLE / "grasp.c3d")])
    with qtbot.waitSignal(page.batchFinished, timeout=120_000):
        page.run()
    qtbot.wait(300)  # the plots laid out and drawn
    plot = page.plots.plots[2]  # the index finger's angles
    scene = plot.vb.mapViewToScene(QPointF(5.0, 20.0))
    pos = page.plots.mapFromScene(scene)
    with qtbot.waitSignal(page.plots.cursorMoved) as moved:
        qtbot.mousePress(page.plots.viewport(), Qt.MouseButton.LeftButton, pos=pos)
        qtbot.mouseRelease(page.plots.viewport(), Qt.MouseButton.LeftButton, pos=pos, delay=50)
    assert abs(moved.args[0] - 5.0) < 0.05
    result = page.results[str(SAMPLE / "grasp.c3d")]
    frame = int(round(moved.args[0] * result.rate_hz))
    shown_markers = page.view.view._last[0]
    np.testing.assert_array_equal(shown_markers, page.trials[str(SAMPLE / "grasp.c3d")].points[frame])
    assert all(abs(c.value() - frame / result.rate_hz) < 1e-9 for c in page.plots.cursors)
    # every angle is drawn with its +-1.96 SD band, which hides with its channel
    from handtrack.model.layout import STATE_INDEX

    i = STATE_INDEX["I_DIP_flex"]
    low, high, fill = page.plots.bands[i]
    y = np.degrees(result.states[frame, i])
    half = 1.96 * np.degrees(result.sd[frame, i])
    assert abs(low.yData[frame] - (y - half)) < 1e-9 and abs(high.yData[frame] - (y + half)) < 1e-9
    page.plots.curves[i].setVisible(False)
    assert not fill.isVisible()
    rows = page.summary.row_texts(0)
    assert rows[1] == "done" and 0.0 <= float(rows[7]) <= 100.0  # the share of frames with a hinge SD over 5 deg
    # on every row, digits' and fit's alike, the labelled values sit far enough apart not to overlap
    from handtrack_app.views.angle_plots import SparseAxis

    for plot in page.plots.plots:
        axis = plot.getAxis("left")
        lo, hi = axis.range
        size = axis.geometry().height()
        spacing = axis.tickValues(lo, hi, size)[0][0]
        assert size * spacing / (hi - lo) >= SparseAxis.MIN_LABEL_PX, (axis.labelText, size, spacing, lo, hi)


def test_a_short_axis_labels_fewer_values_and_a_long_one_as_pyqtgraph_does(qtbot):
    import pyqtgraph as pg

    from handtrack_app.views.angle_plots import SparseAxis

    sparse, plain = SparseAxis("left"), pg.AxisItem("left")
    assert plain.tickSpacing(0.55, 1.05, 40.0)[0][0] == 0.2  # 16 px apart: the fit row's overlapping labels
    assert sparse.tickSpacing(0.55, 1.05, 40.0) == [(0.5, 0.0)]  # 40 px apart
    assert sparse.tickSpacing(-5.0, 85.0, 45.0) == [(50.0, 0.0)]  # a digit's row: 0 and 50 deg, not every 20
    assert sparse.tickSpacing(-5.0, 85.0, 400.0) == plain.tickSpacing(-5.0, 85.0, 400.0)  # room enough: unchanged
    assert sparse.tickSpacing(1.0, 1.0, 40.0) == []  # an empty range, as pyqtgraph's own


def test_the_flags_row_keeps_its_name_clear_of_the_first_marker_groups_at_any_height(qtbot):
    """The flagged frames' row sits in a band above the markers kept FLAG_BAND_PX tall on screen: on a real
    marker set (26 rows) at the tracking page's 100-odd px a one-row band had put "flags" on "arm" (5 px apart) and
    cut it at the top. Its name is at least 12 px from the first group's and inside the plot, short or tall; the
    flags are drawn in its middle; without flags there is no such row."""
    from handtrack_app.views.dropout_view import FLAG_BAND_PX, DropoutRasterWidget

    labels = ("RS", "US", "EM", "EL") + MARKER_LABELS[4:] + ("CMC2", "CMC5")
    raster = DropoutRasterWidget()
    qtbot.addWidget(raster)
    raster.set_visibility(np.ones((900, len(labels)), dtype=bool), 150.0, labels=labels)
    raster.set_flags(np.array([4.5, 4.6]))
    for height in (150, 400):
        raster.resize(500, height)
        raster.show()
        qtbot.waitExposed(raster)
        qtbot.wait(50)
        vb = raster.getPlotItem().vb
        ticks = dict((name, y) for y, name in raster.getPlotItem().getAxis("left")._tickLevels[0])
        to_px = vb.height() / (vb.viewRange()[1][1] - vb.viewRange()[1][0])
        assert (ticks["arm"] - ticks["flags"]) * to_px >= 12.0, (height, ticks, to_px)
        assert (ticks["flags"] - vb.viewRange()[1][0]) * to_px >= FLAG_BAND_PX / 2 - 1e-6  # not cut at the top
        assert np.allclose(raster.flags.data["y"], ticks["flags"])
    raster.set_flags(np.zeros(0))
    assert "flags" not in [name for _, name in raster.getPlotItem().getAxis("left")._tickLevels[0]]


def test_the_3d_view_frames_a_new_trials_hand_wherever_it_lies(qtbot):
    """The camera frames the hand once and then stays where the operator turns it; a new model or trial frames it
    anew. It had stayed on the first session's hand: a real trial opened next, recorded 2 m away in its lab's
    coordinates, left the view empty."""
    from handtrack.model.params import HandModel
    from handtrack_app.views.hand_view import HandViewWidget

    model = HandModel.load(SAMPLE / "truth" / "model.json")
    markers = read_trial(SAMPLE / "grasp.c3d").points[0]
    view = HandViewWidget()
    qtbot.addWidget(view)
    view.resize(400, 400)
    view.show()
    qtbot.waitExposed(view)
    view.set_model(model)
    view.show_frame(markers)
    first = np.array(view.renderer.GetActiveCamera().GetFocalPoint())
    assert np.linalg.norm(first - np.nanmean(markers, axis=0)) < 50.0
    far = markers + np.array([2000.0, -1500.0, 300.0])
    view.show_frame(far)  # the same trial's frames: the camera stays
    np.testing.assert_allclose(view.renderer.GetActiveCamera().GetFocalPoint(), first)
    view.reframe()  # a new trial
    view.show_frame(far)
    moved = np.array(view.renderer.GetActiveCamera().GetFocalPoint())
    assert np.linalg.norm(moved - np.nanmean(far, axis=0)) < 50.0, moved
    view.set_model(model)  # a new model frames anew too
    view.show_frame(markers)
    assert np.linalg.norm(np.array(view.renderer.GetActiveCamera().GetFocalPoint()) - first) < 1e-6
