"""Marker dropout raster: markers x time, dark where a sample is missing."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from handtrack.model.layout import MARKER_LABELS, MarkerSet


class DropoutRasterWidget(pg.PlotWidget):
    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setBackground("w")
        self.image = pg.ImageItem(axisOrder="row-major")
        self.addItem(self.image)
        self.getPlotItem().setLabel("bottom", "time", "s")
        self.getPlotItem().invertY(True)
        self.labels: tuple[str, ...] = ()
        self.has_flags = False
        self.flags = pg.ScatterPlotItem(symbol="s", size=6, pen=None, brush=pg.mkBrush("#c62828"))
        self.flags.setToolTip("flagged frames: a digit re-initialised or no longer fitting its markers")
        self.addItem(self.flags)
        self.set_labels(MARKER_LABELS)
        self.setMinimumHeight(140)
        self.setMouseEnabled(x=True, y=False)

    def set_labels(self, labels: tuple[str, ...]) -> None:
        """Rows in marker-set order: root (bracelet "WR" or forearm markers), the digits, palm markers."""
        if tuple(labels) == self.labels:
            return
        self.labels = tuple(labels)
        try:
            ms = MarkerSet.from_labels(self.labels)
            groups = [(0, "WR" if ms.is_bracelet else "arm")]
            groups += [(len(ms.root) + 4 * k, d) for k, d in enumerate("TIMRL")]
            if ms.palm:
                groups.append((ms.palm_rows[0], "palm"))
        except ValueError:
            groups = [(0, "")]
        # major ticks name each group's first marker; every marker is a minor tick; flags above row 0
        major = ([(-0.75, "flags")] if self.has_flags else []) + [(i + 0.5, name) for i, name in groups]
        self.getPlotItem().getAxis("left").setTicks([major, [(i + 0.5, "") for i in range(len(self.labels))]])

    def set_visibility(
        self,
        visible: np.ndarray,
        rate_hz: float,
        ending_now: bool = False,
        labels: tuple[str, ...] | None = None,
        first_frame: int = 0,
    ) -> None:
        """``visible``: (frames, markers) bool. Long trials are reduced to at most 4000 columns (any dropout kept).

        ``ending_now``: the time axis is seconds before now (live), not seconds from the start.
        ``labels``: the rows' markers (default: as before, first the 24 of the protocol).
        """
        if labels is not None:
            self.set_labels(labels)
        n = visible.shape[0]
        step = max(1, int(np.ceil(n / 4000)))
        cols = -(-n // step)
        padded = np.ones((cols * step, visible.shape[1]), dtype=bool)
        padded[:n] = visible
        reduced = padded.reshape(cols, step, -1).all(axis=1)  # a column is dark if any frame in it is missing
        img = np.where(reduced.T, 235, 40).astype(np.uint8)
        self.image.setImage(img, levels=(0, 255))
        start = -n / rate_hz if ending_now else first_frame / rate_hz
        self.image.setRect(start, 0, n / rate_hz, visible.shape[1])
        if ending_now:
            self.getPlotItem().setLabel("bottom", "seconds before now", "s")
        self.getPlotItem().setYRange(-1.5, visible.shape[1], padding=0)

    def set_flags(self, times_s: np.ndarray) -> None:
        """Mark flagged frames (re-initialised or misfitting digits) in a row above the markers."""
        times_s = np.asarray(times_s, dtype=float)
        self.flags.setData(times_s, np.full(len(times_s), -0.75))
        if len(times_s) and not self.has_flags:
            self.has_flags = True
            labels, self.labels = self.labels, ()
            self.set_labels(labels)  # the "flags" row gets its name
