"""The batch summary: one row per trial with its progress, then frames, missing %, rejected samples,
median fit error and flagged frames; a row is coloured when the trial needs a look."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import QAbstractItemView, QHeaderView, QTableWidget, QTableWidgetItem

COLUMNS = ("Trial", "Status", "Frames", "Missing %", "Rejected", "Median fit (mm)", "Flagged frames", "SD > 5° %")
LOOK_FIT_MM = 2.0  # a median fit error above this, or any flagged frame, colours the row amber


class BatchSummaryWidget(QTableWidget):
    """Emits ``trialChosen(row)`` when the operator clicks a trial."""

    trialChosen = Signal(int)

    def __init__(self, parent=None) -> None:
        super().__init__(0, len(COLUMNS), parent)
        self.setHorizontalHeaderLabels(COLUMNS)
        self.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self.horizontalHeader().setStretchLastSection(True)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.verticalHeader().setVisible(False)
        self.cellClicked.connect(lambda row, _col: self.trialChosen.emit(row))
        self.setToolTip(
            f"Missing: share of marker samples not recorded. Rejected: marker samples the filter set aside as outliers "
            f"(a swapped label or a stray marker: too far from where the model expects it). "
            f"Fit: RMS distance of the seen markers from the model. Flagged: frames with a re-initialised digit "
            f"or one the model no longer fits. SD > 5°: share of frames where some hinge's uncertainty exceeds 5°. "
            f"Amber: median fit over {LOOK_FIT_MM:g} mm or flagged frames."
        )

    def set_trials(self, paths: list[str]) -> None:
        self.setRowCount(0)
        for p in paths:
            r = self.rowCount()
            self.insertRow(r)
            self.setItem(r, 0, QTableWidgetItem(Path(p).name))
            self.item(r, 0).setToolTip(p)
            self.setItem(r, 1, QTableWidgetItem("queued"))
            for c in range(2, len(COLUMNS)):
                self.setItem(r, c, QTableWidgetItem(""))

    def set_status(self, row: int, text: str, failed: bool = False) -> None:
        self.item(row, 1).setText(text)
        if failed:
            self.item(row, 1).setToolTip(text)
            self._colour(row, "#f8d7da")

    def set_summary(self, row: int, s) -> None:
        cells = (
            "done",
            f"{s.frames}",
            f"{s.missing_pct:.1f}",
            f"{s.rejected}",
            f"{s.median_fit_mm:.2f}",
            f"{s.flagged_frames}",
            f"{s.wide_sd_pct:.1f}",
        )
        for c, text in enumerate(cells, start=1):
            self.item(row, c).setText(text)
        self._colour(row, "#fff3cd" if s.flagged_frames or s.median_fit_mm > LOOK_FIT_MM else "#d4edda")

    def _colour(self, row: int, colour: str) -> None:
        for c in range(self.columnCount()):
            self.item(row, c).setBackground(QBrush(QColor(colour)))

    def row_texts(self, row: int) -> list[str]:
        return [self.item(row, c).text() for c in range(self.columnCount())]
