"""Joint angles against time, one linked plot per digit, channels toggleable, a shared time cursor."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGraphicsItem

from core.model.layout import DIGIT_NAMES, STATE_NAMES

GROUPS = {"wrist": [6, 7]} | {
    DIGIT_NAMES[d]: [i for i, n in enumerate(STATE_NAMES) if n.startswith(f"{d}_")] for d in "TIMRL"
}
PENS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"]


class AnglePlotsWidget(pg.GraphicsLayoutWidget):
    """Emits ``cursorMoved(seconds)`` when the operator drags the time cursor.

    Clicking a channel's sample in a legend hides or shows that channel (pyqtgraph's legend).
    """

    cursorMoved = Signal(float)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setBackground("w")
        self.curves: dict[int, pg.PlotDataItem] = {}
        self.cursors: list[pg.InfiniteLine] = []
        first = None
        for row, (group, idx) in enumerate(GROUPS.items()):
            plot = self.addPlot(row=row, col=0)
            plot.setLabel("left", group, "deg")
            plot.addLegend(offset=(5, 5), labelTextSize="7pt")
            plot.setDownsampling(auto=True, mode="peak")
            plot.setClipToView(True)
            if first is None:
                first = plot
            else:
                plot.setXLink(first)
            for k, i in enumerate(idx):
                curve = plot.plot(pen=pg.mkPen(PENS[k % len(PENS)], width=1), name=STATE_NAMES[i].split("_", 1)[1])
                curve.setDownsampling(auto=True, method="peak")  # at most ~2 points per pixel column
                curve.setClipToView(True)
                # the curves are redrawn from a cached pixmap when only the time cursor moves
                curve.curve.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
                self.curves[i] = curve
            line = pg.InfiniteLine(angle=90, movable=True, pen=pg.mkPen("#444", width=1))
            line.sigPositionChanged.connect(self._cursor_dragged)
            plot.addItem(line)
            self.cursors.append(line)
        first.setLabel("bottom", "time", "s")

    def set_states(self, states_rad: np.ndarray, rate_hz: float) -> None:
        t = np.arange(len(states_rad)) / rate_hz
        gaps = not np.isfinite(states_rad).all()
        for i, curve in self.curves.items():
            # NaN-aware paths are slow to draw: only when there are frames before initialisation
            curve.setData(
                t, np.degrees(states_rad[:, i]), connect="finite" if gaps else "all", skipFiniteCheck=not gaps
            )

    def set_cursor(self, seconds: float) -> None:
        for line in self.cursors:
            line.blockSignals(True)
            line.setValue(seconds)
            line.blockSignals(False)

    def _cursor_dragged(self, line) -> None:
        self.set_cursor(line.value())
        self.cursorMoved.emit(float(line.value()))
