"""Views for live data: rolling joint-angle plots and per-marker visibility bars.

Both are redrawn from a buffer on a GUI timer (never once per sample); :meth:`update` takes the
rows the live tracker or the source keeps.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from handtrack.model.layout import DIGIT_NAMES, MARKER_LABELS, N_STATES, STATE_INDEX

ROLLING_GROUPS: dict[str, list[str]] = {
    "MCP flexion": ["I_MCP_flex", "M_MCP_flex", "R_MCP_flex", "L_MCP_flex"],
    "PIP flexion": ["I_PIP_flex", "M_PIP_flex", "R_PIP_flex", "L_PIP_flex"],
    "thumb": ["T_TM_flex", "T_TM_abd", "T_MCP_flex", "T_IP_flex"],
    "wrist": ["wrist_flex", "wrist_dev"],
}
# fixed ranges (deg), about the physiological ones: axes that do not jump, and no bounds to
# recompute on every redraw; the operator can still drag or zoom the vertical axis
Y_RANGES = {"MCP flexion": (-30, 100), "PIP flexion": (-10, 120), "thumb": (-60, 90), "wrist": (-80, 80)}
PENS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a"]
MAX_POINTS = 300  # per curve and redraw: a 10 s window is thinned to 30 points per second, ample for hand motion


def _legend(state: str) -> str:
    """'I_MCP_flex' -> 'index', 'T_TM_abd' -> 'TM abd', 'wrist_dev' -> 'deviation'."""
    digit, _, rest = state.partition("_")
    if digit in "IMRL" and len(digit) == 1:
        return DIGIT_NAMES[digit]
    if digit == "T":
        return rest.replace("_", " ")
    return {"flex": "flexion", "dev": "deviation"}.get(rest, rest)


class RollingAnglesWidget(pg.GraphicsLayoutWidget):
    """The last ``window_s`` seconds of selected joint angles, newest at the right."""

    def __init__(self, window_s: float = 10.0, parent=None) -> None:
        super().__init__(parent)
        self.setBackground("w")
        self.window_s = window_s
        self.curves: list[tuple[int, pg.PlotDataItem]] = []
        first = None
        for row, (title, names) in enumerate(ROLLING_GROUPS.items()):
            plot = self.addPlot(row=row, col=0)
            plot.setLabel("left", title, "deg")
            legend = pg.LegendItem(labelTextSize="7pt", verSpacing=-6)
            self.addItem(legend, row=row, col=1)  # beside the plot, not over its curves
            plot.setXRange(-window_s, 0, padding=0)
            plot.setYRange(*Y_RANGES[title], padding=0)
            plot.enableAutoRange(enable=False)
            plot.setMouseEnabled(x=False, y=True)
            if first is None:
                first = plot
            else:
                plot.setXLink(first)
            for k, name in enumerate(names):
                curve = pg.PlotCurveItem(pen=pg.mkPen(PENS[k % len(PENS)], width=1), name=_legend(name))
                plot.addItem(curve)
                legend.addItem(curve, _legend(name))
                self.curves.append((STATE_INDEX[name], curve))
        plot.setLabel("bottom", "seconds before now", "s")
        self.ci.layout.setColumnStretchFactor(0, 6)
        self.ci.layout.setColumnStretchFactor(1, 1)

    def update_rows(self, rows: np.ndarray) -> None:
        """``rows``: (n, 1 + 29 + ...) time_s then states (deg) as the live tracker keeps them."""
        if len(rows) == 0:
            return
        t = rows[:, 0]
        keep = t >= t[-1] - self.window_s
        rows = rows[keep]
        step = max(1, len(rows) // MAX_POINTS)
        rows = rows[::step]
        x = rows[:, 0] - rows[-1, 0]
        finite = bool(np.isfinite(rows[:, 1 : 1 + N_STATES]).all())
        for i, curve in self.curves:
            curve.setData(x, rows[:, 1 + i], connect="all" if finite else "finite", skipFiniteCheck=finite)


class MarkerVisibilityWidget(pg.PlotWidget):
    """One bar per marker: the share of the last second in which it was seen (red below half)."""

    def __init__(self, labels: tuple[str, ...] = MARKER_LABELS, parent=None) -> None:
        super().__init__(parent)
        self.setBackground("w")
        self.setMinimumHeight(130)
        self.set_labels(labels)
        self.getPlotItem().setYRange(0, 100, padding=0.02)
        self.getPlotItem().setLabel("left", "seen", "%")
        self.setMouseEnabled(x=False, y=False)

    def set_labels(self, labels: tuple[str, ...]) -> None:
        self.labels = tuple(labels)
        self.getPlotItem().clear()
        n = len(self.labels)
        self.bars = pg.BarGraphItem(x=np.arange(n), height=np.zeros(n), width=0.8, brushes=["#bbb"] * n)
        self.addItem(self.bars)
        ax = self.getPlotItem().getAxis("bottom")
        ax.setTicks([[(i, lab) for i, lab in enumerate(self.labels)]])
        ax.setStyle(tickFont=pg.QtGui.QFont("Sans", 6))
        self.getPlotItem().setXRange(-0.6, n - 0.4, padding=0)
        self.percent = np.zeros(n)

    def update_visible(self, visible: np.ndarray) -> None:
        """``visible``: (samples, markers) bool over the last second."""
        if len(visible) == 0:
            return
        self.percent = 100.0 * visible.mean(axis=0)
        brushes = ["#2e7d32" if p >= 90 else "#f9a825" if p >= 50 else "#c62828" for p in self.percent]
        self.bars.setOpts(height=self.percent, brushes=brushes)
