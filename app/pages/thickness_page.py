"""Caliper thicknesses, bracelet and marker height: a form in the order a person measures."""

from __future__ import annotations

from PySide6.QtCore import QEvent, Signal
from PySide6.QtGui import QDoubleValidator
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from handtrack.calibration.subject import Subject, SubjectError
from handtrack.calibration.thickness import estimated_labels, pending_estimate
from handtrack.model.layout import DIGIT_NAMES, DIGITS, THICKNESS_LABELS, digit_marker_labels
from handtrack.model.nominal import NOMINAL_THICKNESS_MM
from handtrack_app.views.hand_diagram import HandDiagramWidget

JOINT_NAMES = {"TM": "TM (base)", "MCP": "MCP", "PIP": "PIP", "DIP": "DIP", "IP": "IP", "TIP": "fingertip"}
_INVALID = "QLineEdit { border: 2px solid #c62828; background: #ffebee; }"


def typical_range_mm(label: str) -> tuple[float, float]:
    """The range an adult's caliper reading usually falls in: the nominal hand's, from a small hand to a large
    one (0.75-1.3 x; readings outside it are allowed, only values outside 3-60 mm are refused)."""
    nominal = NOMINAL_THICKNESS_MM[label]
    return 0.75 * nominal, 1.3 * nominal


class ThicknessPage(QWidget):
    """Emits ``subjectSaved(Subject)`` when every field is valid and the operator saves."""

    subjectSaved = Signal(object)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fields: dict[str, QLineEdit] = {}
        self.bracelet_needed = True
        outer = QVBoxLayout(self)
        intro = QLabel(
            "Measure each joint's dorsal-palmar thickness with the caliper, thumb first, "
            "proximal to distal. All values in millimetres."
        )
        intro.setWordWrap(True)
        outer.addWidget(intro)
        top = QFormLayout()
        self.subject_edit = QLineEdit()
        self.subject_edit.setPlaceholderText("e.g. S01")
        self.hand_combo = QComboBox()
        self.hand_combo.addItems(["right", "left"])
        top.addRow("Subject ID", self.subject_edit)
        top.addRow("Hand", self.hand_combo)
        for key, label in (
            ("bracelet_length", "Bracelet length (WR1-WR2)"),
            ("bracelet_width", "Bracelet width (WR2-WR3)"),
            ("marker_height", "Marker height above skin"),
        ):
            top.addRow(label, self._field(key))
        outer.addLayout(top)
        self.estimate_box = QCheckBox(
            "Thicknesses not measured: estimate them from the calibration trial (a nominal hand scaled to this "
            "one; flagged as estimates in the model and the report)"
        )
        self.estimate_box.toggled.connect(self._estimate_toggled)
        outer.addWidget(self.estimate_box)
        self.diagram = HandDiagramWidget()
        outer.addWidget(self.diagram, 1)
        grid = QGridLayout()
        for col, d in enumerate(DIGITS):
            box = QGroupBox(DIGIT_NAMES[d].capitalize())
            form = QFormLayout(box)
            for lab in digit_marker_labels(d):
                edit = self._field(lab)
                lo, hi = typical_range_mm(lab)
                edit.setPlaceholderText(f"{lo:.0f}–{hi:.0f}")
                edit.setToolTip(f"{lab}: caliper thickness, dorsal to palmar; typical adult {lo:.0f}–{hi:.0f} mm")
                edit.installEventFilter(self)
                form.addRow(f"{self.diagram.number(lab)}  {JOINT_NAMES[lab.split('_')[1]]}", edit)
            grid.addWidget(box, 0, col)
        outer.addLayout(grid)
        self.message = QLabel("")
        self.message.setObjectName("validationMessage")
        self.message.setStyleSheet("color: #c62828;")
        self.message.setWordWrap(True)
        outer.addWidget(self.message)
        row = QHBoxLayout()
        row.addStretch(1)
        self.save_button = QPushButton("Save subject")
        self.save_button.clicked.connect(self.save)
        row.addWidget(self.save_button)
        outer.addLayout(row)
        self.subject_edit.textChanged.connect(self.validate)

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt API)
        """The field being edited is highlighted on the hand diagram."""
        if event.type() == QEvent.Type.FocusIn:
            key = obj.objectName().removeprefix("field_")
            if key in THICKNESS_LABELS:
                self.diagram.highlight(key)
        return super().eventFilter(obj, event)

    def _field(self, key: str) -> QLineEdit:
        edit = QLineEdit()
        edit.setObjectName(f"field_{key}")
        edit.setValidator(QDoubleValidator(0.0, 1000.0, 2))
        edit.setMaximumWidth(90)
        edit.textChanged.connect(self.validate)
        self.fields[key] = edit
        return edit

    def set_bracelet_needed(self, needed: bool) -> None:
        """The session's marker set uses the WR1-WR4 bracelet (its size is then required) or other
        forearm markers (their geometry is learned in calibration: no bracelet fields)."""
        self.bracelet_needed = needed
        for key in ("bracelet_length", "bracelet_width"):
            self.fields[key].setEnabled(needed)
            self.fields[key].setPlaceholderText("" if needed else "no bracelet")
        self.validate()

    def _estimate_toggled(self, on: bool) -> None:
        for key, edit in self.fields.items():
            if key in THICKNESS_LABELS:
                edit.setEnabled(not on)
        self.validate()

    def clear_subject(self) -> None:
        """Empty what belongs to one subject (ID, thicknesses, the estimate box) when another session is opened, so
        that no caliper reading of the last subject is saved as this one's; the hand, the bracelet and the marker
        height, which the protocol and the lab's kit fix, stay."""
        self.subject_edit.clear()
        self.estimate_box.setChecked(False)
        for lab in THICKNESS_LABELS:
            self.fields[lab].clear()
        self.validate()

    def set_subject(self, subject: Subject) -> None:
        self.estimate_box.setChecked(bool(estimated_labels(subject)))
        self.subject_edit.setText(subject.subject)
        self.hand_combo.setCurrentText(subject.hand)
        for key, value in (
            ("bracelet_length", subject.bracelet_length_mm),
            ("bracelet_width", subject.bracelet_width_mm),
        ):
            self.fields[key].setText("" if value is None else f"{value:g}")
        self.fields["marker_height"].setText(f"{subject.marker_height_mm:g}")
        for lab, v in subject.thickness_mm.items():
            self.fields[lab].setText(f"{v:g}")

    def _as_dict(self) -> dict:
        def num(key: str):
            text = self.fields[key].text().strip().replace(",", ".")
            try:
                return float(text)
            except ValueError:
                return text or None

        d = {
            "subject": self.subject_edit.text().strip(),
            "hand": self.hand_combo.currentText(),
            "bracelet_mm": {"length": num("bracelet_length"), "width": num("bracelet_width")},
            "marker_height_mm": num("marker_height") if self.fields["marker_height"].text().strip() else 0.0,
            "thickness_mm": {lab: num(lab) for lab in self.fields if "_" in lab and lab[0] in DIGITS},
        }
        if not self.bracelet_needed:
            del d["bracelet_mm"]
        return d

    def validate(self) -> Subject | None:
        """Check the form; mark the first bad field red with a sentence. Returns the Subject or None."""
        for edit in self.fields.values():
            edit.setStyleSheet("")
        d = self._as_dict()
        d["thickness_mm"] = {k: v for k, v in d["thickness_mm"].items() if v is not None}
        try:
            if self.estimate_box.isChecked():
                d.pop("thickness_mm")
                subject = pending_estimate(d)
            else:
                subject = Subject.from_dict(d)
        except SubjectError as exc:
            text = str(exc)
            key = text.split(":")[0].replace("thickness_mm.", "").replace("bracelet_mm.", "bracelet_")
            key = {"marker_height_mm": "marker_height"}.get(key, key)
            if key in self.fields:
                self.fields[key].setStyleSheet(_INVALID)
                self.fields[key].setToolTip(text)
            self.message.setText(self._sentence(text))
            self.save_button.setEnabled(False)
            return None
        self.message.setText("")
        self.save_button.setEnabled(True)
        return subject

    @staticmethod
    def _sentence(text: str) -> str:
        field, _, why = text.partition(": ")
        name = field.replace("thickness_mm.", "").replace("bracelet_mm.", "bracelet ").replace("_", " ")
        if why.endswith("missing"):
            return f"Enter {name}."
        return f"Check {name}: {why}."

    def save(self) -> None:
        subject = self.validate()
        if subject is not None:
            self.subjectSaved.emit(subject)
