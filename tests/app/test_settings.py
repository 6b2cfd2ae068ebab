"""Tracker settings: one source of truth from the settings panel to the session file and the live tracker."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

from handtrack.cli import _tracker_options, build_parser
from handtrack.io import read_trial
from handtrack.io.markerdata import MarkerData
from handtrack.model.params import HandModel
from handtrack.tracking.options import TrackerOptions, option_specs
from handtrack_app.main_window import MainWindow
from handtrack_app.pages.live_page import engine_command
from handtrack_app.views.settings_panel import SettingsPanelWidget
from tests.app.test_live import _replaying
from tests.conftest import SAMPLE


def _session(tmp_path):
    folder = tmp_path / "S01"
    folder.mkdir()
    shutil.copy(SAMPLE / "subject.json", folder)
    return folder


def test_every_option_has_a_field_a_unit_or_choices_and_help(qtbot):
    panel = SettingsPanelWidget()
    qtbot.addWidget(panel)
    for s in option_specs():
        assert s.name in panel.fields and s.help and s.label
        assert s.kind is bool or s.choices or s.unit or s.name == "gate", s.name  # the gate is a pure number
        assert s.text in panel.fields[s.name].toolTip()


def test_the_basic_choices_set_the_options_and_the_advanced_fields(qtbot):
    panel = SettingsPanelWidget()
    qtbot.addWidget(panel)
    with qtbot.waitSignal(panel.optionsChanged) as changed:
        panel.speed.setCurrentText("fast movements")
        panel.speed.activated.emit(panel.speed.currentIndex())
    opts = changed.args[0]
    d = TrackerOptions()
    assert (
        opts.finger_velocity_sd == 2 * d.finger_velocity_sd
        and opts.root_rotation_accel_sd == 2 * d.root_rotation_accel_sd
    )
    assert panel.fields["finger_velocity_sd"].value() == 2 * d.finger_velocity_sd
    panel.trust.setCurrentText("less (noisy markers, loose skin)")
    panel.trust.activated.emit(panel.trust.currentIndex())
    assert panel.options().marker_sd_mm == 1.0 and panel.options().skin_slide_sd_mm == 2.0
    panel.fields["lost_after_frames"].setValue(7)  # an advanced field (an int with a unit)
    assert panel.options().lost_after_frames == 7 and panel.options().finger_velocity_sd == 2 * d.finger_velocity_sd
    panel.reset()
    assert panel.options() == TrackerOptions() and panel.speed.currentText() == "normal"


def test_engine_command_round_trips_through_the_cli_parser():
    opts = replace(
        TrackerOptions(),
        scheme="cascade",  # not the default: the round trip must carry it
        gate=15.5,
        marker_sd_mm=0.9,
        joint_limits=False,
        coupling=False,
        lost_after_frames=5,
        thumb_velocity_sd=123.25,
    )
    cmd = engine_command(SAMPLE / "m.json", SAMPLE / "a.csv", "S", "P", None, opts)
    args = build_parser().parse_args(cmd[3:])  # after "python -m handtrack"
    assert _tracker_options(args) == opts
    assert _tracker_options(build_parser().parse_args(["live", "m.json", "-o", "a.csv"])) == TrackerOptions()


def test_an_operators_setting_reaches_the_live_tracker_and_the_session(qtbot, tmp_path):
    folder = _session(tmp_path)
    window = MainWindow(folder)
    qtbot.addWidget(window)
    panel = window.tracking_page.settings
    panel.fields["gate"].setValue(13.0)
    panel.limits.setChecked(False)
    expected = replace(TrackerOptions(), gate=13.0, joint_limits=False)
    assert panel.options() == expected and window.live_page.options == expected
    saved = json.loads((folder / "session.json").read_text())["tracker_options"]
    assert TrackerOptions.from_dict(saved) == expected
    # the live tracker process itself reports the settings it runs with
    window.live_page.set_model(HandModel.load(SAMPLE / "truth" / "model.json"))
    window.live_page.record_box.setChecked(False)
    head = read_trial(SAMPLE / "pinch.c3d")
    summary, stop, th = _replaying(MarkerData(head.labels, head.rate_hz, head.points[:600], "head"))
    window.live_page.start(summary)
    qtbot.waitUntil(lambda: window.live_page.state == "running", timeout=30000)
    assert TrackerOptions.from_dict(window.live_page.engine_options) == expected
    assert "tracker settings: --gate 13.0 --no-limits" in window.live_page.log.toPlainText()
    with qtbot.waitSignal(window.live_page.liveStopped, timeout=20000):
        window.live_page.stop()
    stop.set()
    window.close()
    # reopening the session brings the settings back
    again = MainWindow(folder)
    qtbot.addWidget(again)
    assert again.tracking_page.settings.options() == expected and again.live_page.options == expected
    assert again.tracking_page.settings.limits.isChecked() is False
