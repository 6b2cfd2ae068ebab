"""The calibration quality report as a table with pass / warn / fail colours and plain hints."""

from __future__ import annotations

from PySide6.QtGui import QColor
from PySide6.QtWidgets import QHeaderView, QTableWidget, QTableWidgetItem

from handtrack.calibration.quality import QualityReport

COLOURS = {"pass": QColor("#c8e6c9"), "warn": QColor("#fff3c4"), "fail": QColor("#ffcdd2")}
SECTIONS = {
    "subject": "Subject",
    "labels": "Labels",
    "visibility": "Visibility",
    "digits": "Plane fit",
    "links": "Link length",
    "wrist": "Wrist centre",
    "motion": "Range of motion",
    "markers": "Off midline",
    "along": "Off joint",
    "model": "Model fit",
}


class QualityTableWidget(QTableWidget):
    def __init__(self, parent=None) -> None:
        super().__init__(0, 5, parent)
        self.setHorizontalHeaderLabels(["Check", "Item", "Value", "Verdict", "What to do"])
        self.horizontalHeader().setSectionResizeMode(4, QHeaderView.ResizeMode.Stretch)
        self.verticalHeader().setVisible(False)
        self.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)

    def set_report(self, report: QualityReport, failures_first: bool = True) -> None:
        order = {"fail": 0, "warn": 1, "pass": 2}
        checks = sorted(report.checks, key=lambda c: order[c.verdict]) if failures_first else list(report.checks)
        self.setRowCount(len(checks))
        for r, c in enumerate(checks):
            cells = [SECTIONS.get(c.section, c.section), c.item, f"{c.value:.2f} {c.unit}", c.verdict.upper(), c.hint]
            for col, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setBackground(COLOURS[c.verdict])
                self.setItem(r, col, item)
        self.resizeColumnsToContents()
