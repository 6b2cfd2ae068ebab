"""Marker dropout raster: markers x time, dark where a sample is missing."""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from handtrack.model.layout import MARKER_LABELS, MarkerSet

# The flagged frames' row above the markers is kept this tall on screen, whatever the rows' count and the widget's
# height, so that its name stays clear of the first marker group's (at 26 markers and 100 px the rows are 4 px: a
# row's worth of band put the two names on each other)
FLAG_BAND_PX = 24.0
NO_FLAG_BAND_ROWS = 1.5  # the margin above the markers without flags, in rows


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
        self.rows = len(MARKER_LABELS)
        self.flag_times = np.zeros(0)
        self.set_labels(MARKER_LABELS)
        self.setMinimumHeight(140)
        self.setMouseEnabled(x=True, y=False)
        self.getPlotItem().vb.sigResized.connect(self._place_band)

    def band_rows(self) -> float:
        """The height of the band above the markers, in rows: FLAG_BAND_PX on screen where there are flags."""
        height = self.getPlotItem().vb.height()
        if not self.has_flags or height <= 2 * FLAG_BAND_PX:
            return NO_FLAG_BAND_ROWS
        return max(NO_FLAG_BAND_ROWS, FLAG_BAND_PX * self.rows / (height - FLAG_BAND_PX))

    def _place_band(self, *_) -> None:
        """The y range, the flags' row and its name, for the band's height now."""
        band = self.band_rows()
        self.flags.setData(self.flag_times, np.full(len(self.flag_times), -band / 2))
        self._set_ticks()
        self.getPlotItem().setYRange(-band, self.rows, padding=0)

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
        self.groups = groups
        self._set_ticks()

    def _set_ticks(self) -> None:
        """Major ticks name each group's first marker; every marker is a minor tick; flags in the band above."""
        major = ([(-self.band_rows() / 2, "flags")] if self.has_flags else []) + [(i + 0.5, n) for i, n in self.groups]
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
        self.rows = visible.shape[1]
        self._place_band()

    def reset(self) -> None:
        """No trial: an empty raster. (Not ``clear``: PlotWidget binds that name to its PlotItem's, which takes the
        raster's items off the plot.)"""
        self.image.clear()
        self.set_flags(np.zeros(0))

    def set_flags(self, times_s: np.ndarray) -> None:
        """Mark flagged frames (re-initialised or misfitting digits) in a row above the markers (none: no row)."""
        self.flag_times = np.asarray(times_s, dtype=float)
        self.has_flags = len(self.flag_times) > 0
        self._place_band()
