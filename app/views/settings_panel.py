"""Tracker settings for people: three choices in words, and every option (with units and help) behind a toggle.

The fields are generated from ``core.tracking.options.option_specs``; the panel holds one
``TrackerOptions`` and emits ``optionsChanged`` whenever it changes, so the tracking page, the
live page and the session file all use the same settings.
"""

from __future__ import annotations

from dataclasses import replace

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QPushButton,
    QScrollArea,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from handtrack.tracking.options import TrackerOptions, option_specs, scaled_speeds

SPEEDS = {"slow, careful movements": 0.5, "normal": 1.0, "fast movements": 2.0}
TRUST = {  # marker noise (mm), skin slide (mm); "normal" is TrackerOptions' defaults
    "more (clean markers, rigid placement)": (0.4, 0.0),
    "normal": (0.6, 0.0),
    "less (noisy markers, loose skin)": (1.0, 2.0),
}


class SettingsPanelWidget(QGroupBox):
    """Emits ``optionsChanged(TrackerOptions)``; :attr:`smooth` is the offline-only backward pass."""

    optionsChanged = Signal(object)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__("Tracking settings", parent)
        self._opts = TrackerOptions()
        self._quiet = False
        outer = QVBoxLayout(self)
        basic = QFormLayout()
        self.speed = QComboBox()
        self.speed.addItems(list(SPEEDS))
        self.speed.setToolTip("How fast the hand moves: sets every velocity and acceleration setting together")
        self.trust = QComboBox()
        self.trust.addItems(list(TRUST))
        self.trust.setToolTip("How much to believe each marker sample: sets marker noise and skin slide")
        self.limits = QCheckBox("keep joint angles within physiological limits")
        self.smooth = QCheckBox("smooth offline (better angles; not live)")
        self.smooth.setToolTip(
            "A backward (Rauch-Tung-Striebel) pass after the filter; across a hidden fingertip it also uses the "
            "posture after the gap. Offline tracking only"
        )
        basic.addRow("Movement speed", self.speed)
        basic.addRow("Trust the markers", self.trust)
        basic.addRow(self.limits)
        basic.addRow(self.smooth)
        outer.addLayout(basic)
        self.more = QPushButton("Show every setting…")
        self.more.setCheckable(True)
        outer.addWidget(self.more)
        self.advanced = QWidget()
        form = QFormLayout(self.advanced)
        form.setContentsMargins(0, 0, 0, 0)
        self.fields: dict[str, QWidget] = {}
        for s in option_specs():
            w = self._field(s)
            w.setToolTip(s.text)
            self.fields[s.name] = w
            form.addRow(s.label, w)
        reset = QPushButton("Reset to defaults")
        reset.clicked.connect(self.reset)
        form.addRow(reset)
        scroll = QScrollArea()
        scroll.setWidget(self.advanced)
        scroll.setWidgetResizable(True)
        scroll.setMinimumHeight(320)
        scroll.setVisible(False)
        outer.addWidget(scroll)
        self.more.toggled.connect(scroll.setVisible)
        self.more.toggled.connect(lambda on: self.more.setText("Hide the settings" if on else "Show every setting…"))
        self.speed.activated.connect(self._basic_changed)
        self.trust.activated.connect(self._basic_changed)
        self.limits.toggled.connect(self._basic_changed)
        self.set_options(self._opts)

    def _field(self, s) -> QWidget:
        if s.kind is bool:
            w = QCheckBox()
            w.toggled.connect(self._advanced_changed)
        elif s.choices:
            w = QComboBox()
            w.addItems(list(s.choices))
            w.activated.connect(self._advanced_changed)
        elif s.kind is int:
            w = QSpinBox()
            w.setRange(0, 10000)
            w.setSuffix(f" {s.unit}" if s.unit else "")
            w.valueChanged.connect(self._advanced_changed)
        else:
            w = QDoubleSpinBox()
            w.setRange(0.0, 100000.0)
            w.setDecimals(2)
            w.setSuffix(f" {s.unit}" if s.unit else "")
            w.valueChanged.connect(self._advanced_changed)
        return w

    # -- the one TrackerOptions ----------------------------------------------------------
    def options(self) -> TrackerOptions:
        return self._opts

    def reset(self) -> None:
        self.set_options(TrackerOptions())
        self.optionsChanged.emit(self._opts)

    def set_options(self, opts: TrackerOptions) -> None:
        """Show ``opts`` (the session's) in both panels, without emitting."""
        self._opts = opts
        self._quiet = True
        try:
            for s in option_specs():
                w, v = self.fields[s.name], getattr(opts, s.name)
                if isinstance(w, QCheckBox):
                    w.setChecked(v)
                elif isinstance(w, QComboBox):
                    w.setCurrentText(v)
                else:
                    w.setValue(v)
            self.limits.setChecked(opts.joint_limits)
            self.speed.setCurrentIndex(_closest(SPEEDS, opts.finger_velocity_sd / TrackerOptions().finger_velocity_sd))
            self.trust.setCurrentIndex(_closest({k: v[0] for k, v in TRUST.items()}, opts.marker_sd_mm))
        finally:
            self._quiet = False

    def _advanced_changed(self, *_args) -> None:
        if self._quiet:
            return
        values = {}
        for s in option_specs():
            w = self.fields[s.name]
            values[s.name] = (
                w.isChecked()
                if isinstance(w, QCheckBox)
                else w.currentText()
                if isinstance(w, QComboBox)
                else w.value()
            )
        self._apply(TrackerOptions(**values))

    def _basic_changed(self, *_args) -> None:
        if self._quiet:
            return
        marker, slide = TRUST[self.trust.currentText()]
        base = scaled_speeds(TrackerOptions(), SPEEDS[self.speed.currentText()])
        speeds = {
            s.name: getattr(base, s.name) for s in option_specs() if s.name.endswith(("_velocity_sd", "_accel_sd"))
        }
        opts = replace(self._opts, marker_sd_mm=marker, skin_slide_sd_mm=slide, joint_limits=self.limits.isChecked())
        self._apply(replace(opts, **speeds))

    def _apply(self, opts: TrackerOptions) -> None:
        if opts != self._opts:
            self.set_options(opts)
            self.optionsChanged.emit(opts)


def _closest(choices: dict[str, float], value: float) -> int:
    return min(range(len(choices)), key=lambda i: abs(list(choices.values())[i] - value))
