"""Joint angles against time, one linked plot per digit, channels toggleable, a shared time cursor."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QGraphicsItem

from handtrack.model.layout import ARCH, DIGIT_NAMES, STATE_NAMES

GROUPS = {"wrist": [6, 7]} | {
    DIGIT_NAMES[d]: [i for i, n in enumerate(STATE_NAMES) if n.startswith(f"{d}_") and i != ARCH] for d in "TIMRL"
}
ARCH_PLOTS = {"ring": ("CMC4 (arch)", True), "little": ("CMC5 (arch)", False)}  # label, scaled by the ratio
PENS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00"]
FIT_ROW_MIN_PX = 75  # the fit row's plot, time axis and its label included


class SparseAxis(pg.AxisItem):
    """An axis whose labelled values sit at least ``MIN_LABEL_PX`` apart: pyqtgraph puts two or more intervals on an
    axis however short, and on the digits' short rows their labels overlapped (the fit row's 0.6 / 0.8 / 1.0)."""

    MIN_LABEL_PX = 18.0

    def tickSpacing(self, minVal: float, maxVal: float, size: float):
        levels = super().tickSpacing(minVal, maxVal, size)
        dif = abs(maxVal - minVal)
        if not levels or not np.isfinite(dif) or dif == 0 or size <= 0:  # nothing to thin (and no endless loop)
            return levels
        major = levels[0][0]
        if size * major / dif >= self.MIN_LABEL_PX:
            return levels
        while size * major / dif < self.MIN_LABEL_PX:
            major = _next_nice(major)
        return [(major, 0.0)]  # the major values alone: a minor level's labels would crowd it again


def _next_nice(x: float) -> float:
    """The next spacing after ``x`` among 1, 2 and 5 times a power of ten."""
    power = 10.0 ** np.floor(np.log10(x))
    mantissa = x / power
    for step in (2.0, 5.0, 10.0):
        if mantissa < step * (1 - 1e-9):
            return float(step * power)
    return float(20.0 * power)


class AnglePlotsWidget(pg.GraphicsLayoutWidget):
    """Emits ``cursorMoved(seconds)`` when the operator drags the time cursor or clicks a plot.

    Each digit's legend sits beside its plot, outside the data; clicking a channel's sample there
    hides or shows that channel. The last plot is the per-frame fit error (``fit_rms_mm``).
    """

    cursorMoved = Signal(float)

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setBackground("w")
        self.curves: dict[int, pg.PlotDataItem] = {}
        self.bands: dict[int, tuple] = {}  # channel -> (lower, upper, fill) of its +-1.96 SD band
        self.cursors: list[pg.InfiniteLine] = []
        self.plots: list[pg.PlotItem] = []
        self.arch_ratio: float | None = None
        self.arch_curves: dict[str, pg.PlotDataItem] = {}  # the palm arch's, in the ring and little plots
        self.legends: dict[str, pg.LegendItem] = {}
        first = None
        rows = list(GROUPS.items()) + [("fit", [])]
        for row, (group, idx) in enumerate(rows):
            plot = self.addPlot(row=row, col=0, axisItems={"left": SparseAxis("left")})
            plot.setLabel("left", group, "mm" if group == "fit" else "deg")
            plot.getAxis("bottom").enableAutoSIPrefix(False)  # seconds, never "ms" on an empty plot
            plot.getAxis("left").enableAutoSIPrefix(False)  # mm and deg as they are: a fit under 1 mm read "500 mmm"
            plot.setDownsampling(auto=True, mode="peak")
            plot.setClipToView(True)
            legend = pg.LegendItem(labelTextSize="7pt", verSpacing=-8)
            self.addItem(legend, row=row, col=1)  # beside the plot, not over its curves
            self.legends[group] = legend
            if first is None:
                first = plot
            else:
                plot.setXLink(first)
            for k, i in enumerate(idx):
                curve = plot.plot(pen=pg.mkPen(PENS[k % len(PENS)], width=1))
                curve.setDownsampling(auto=True, method="peak")  # at most ~2 points per pixel column
                curve.setClipToView(True)
                # the curves are redrawn from a cached pixmap when only the time cursor moves
                curve.curve.setCacheMode(QGraphicsItem.CacheMode.DeviceCoordinateCache)
                legend.addItem(curve, STATE_NAMES[i].split("_", 1)[1])
                self.curves[i] = curve
            if group == "fit":
                self.fit_curve = plot.plot(pen=pg.mkPen("#555", width=1))
                legend.addItem(self.fit_curve, "fit RMS")
            line = pg.InfiniteLine(angle=90, movable=True, pen=pg.mkPen("#444", width=1))
            line.sigPositionChanged.connect(self._cursor_dragged)
            plot.addItem(line)
            self.cursors.append(line)
            self.plots.append(plot)
        self.ci.layout.setColumnStretchFactor(0, 6)
        self.ci.layout.setColumnStretchFactor(1, 1)
        for row in range(len(rows)):
            self.ci.layout.setRowStretchFactor(row, 1)
        # the fit row carries the time axis too; without a floor the taller legends of an arched palm's ring and
        # little rows squeezed it to a line
        self.plots[-1].setMinimumHeight(FIT_ROW_MIN_PX)
        first.setXRange(0, 10, padding=0)  # before any trial: ten seconds, not -400..400 ms
        self.plots[-1].setLabel("bottom", "time", "s")
        self.scene().sigMouseClicked.connect(self._clicked)

    def set_arch(self, ratio: float | None) -> None:
        """The model's palm arch (CMC4 / CMC5 ratio), or None for a rigid palm: its two angles are drawn with the
        ring and little fingers' (dashed) only when the model has it."""
        self.arch_ratio = ratio
        if ratio is not None and not self.arch_curves:
            for group, (label, _) in ARCH_PLOTS.items():
                plot = self.plots[list(GROUPS).index(group)]
                curve = plot.plot(pen=pg.mkPen("#455a64", width=1, style=Qt.PenStyle.DashLine))
                curve.setClipToView(True)
                self.legends[group].addItem(curve, label)
                self.arch_curves[group] = curve
        for curve in self.arch_curves.values():
            curve.setVisible(ratio is not None)
            if ratio is None:
                curve.setData([], [])

    def _arch_data(self, t: np.ndarray, states_rad: np.ndarray, connect: str) -> None:
        if self.arch_ratio is None:
            return
        cmc5 = np.degrees(states_rad[:, ARCH])
        for group, (_, scaled) in ARCH_PLOTS.items():
            self.arch_curves[group].setData(t, cmc5 * (self.arch_ratio if scaled else 1.0), connect=connect)

    def set_states(
        self,
        states_rad: np.ndarray,
        rate_hz: float,
        first_frame: int = 0,
        fit_rms_mm: np.ndarray | None = None,
        sd_rad: np.ndarray | None = None,
    ) -> None:
        """Angles against the trial's own time (frame / rate from its first frame), each with its +-1.96 SD band
        when ``sd_rad`` is given (a stretch where a joint was guessed is visibly wide), and the fit error."""
        t = (first_frame + np.arange(len(states_rad))) / rate_hz
        gaps = not np.isfinite(states_rad).all()
        for i, curve in self.curves.items():
            # NaN-aware paths are slow to draw: only when there are frames before initialisation
            y = np.degrees(states_rad[:, i])
            curve.setData(t, y, connect="finite" if gaps else "all", skipFiniteCheck=not gaps)
            if sd_rad is not None:
                half = 1.96 * np.degrees(sd_rad[:, i])
                low, high, _ = self._band(i, curve)
                low.setData(t, y - half, connect="finite")
                high.setData(t, y + half, connect="finite")
        self._arch_data(t, states_rad, "finite")
        if fit_rms_mm is not None:
            self.fit_curve.setData(t, fit_rms_mm, connect="finite")
        self.plots[0].setXRange(t[0], t[-1], padding=0.01)

    def _band(self, i: int, curve: pg.PlotDataItem):
        """The (lower, upper, fill) items of channel ``i``'s band, made on first use; hidden with its curve."""
        if i not in self.bands:
            colour = curve.opts["pen"].color()
            low, high = (pg.PlotDataItem(pen=None) for _ in range(2))
            for item in (low, high):
                item.setDownsampling(auto=True, method="peak")
                item.setClipToView(True)
            colour.setAlpha(70)
            fill = pg.FillBetweenItem(low, high, brush=pg.mkBrush(colour))
            plot = next(p for p in self.plots if curve in p.listDataItems())
            for item in (low, high, fill):
                plot.addItem(item)
            curve.visibleChanged.connect(lambda c=curve, f=fill: f.setVisible(c.isVisible()))
            self.bands[i] = (low, high, fill)
        return self.bands[i]

    def set_cursor(self, seconds: float) -> None:
        for line in self.cursors:
            line.blockSignals(True)
            line.setValue(seconds)
            line.blockSignals(False)

    def _cursor_dragged(self, line) -> None:
        self.set_cursor(line.value())
        self.cursorMoved.emit(float(line.value()))

    def _clicked(self, event) -> None:
        """A click on any plot moves the time cursor (and the 3-D hand) there."""
        for plot in self.plots:
            if plot.vb.sceneBoundingRect().contains(event.scenePos()):
                seconds = float(plot.vb.mapSceneToView(event.scenePos()).x())
                self.set_cursor(seconds)
                self.cursorMoved.emit(seconds)
                return
