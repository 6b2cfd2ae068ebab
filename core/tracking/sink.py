"""The one output sink of a frame loop: rows of the joint-angle CSV (with ``fit_rms_mm`` and ``flags``),
the positions CSV and the SD CSV of interfaces.md, written block by block from a tracker's
:class:`~core.tracking.bundles.FrameLog`.

``handtrack track`` (``stream.track_file``) hands it a block of up to a few thousand frames at a
time; the live path (``streaming.live``) one frame per sample. Where the rows go (an atomically
replaced file, or a ``.partial`` that a killed run leaves for recovery) is the caller's choice: any
object with ``write(str)``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from handtrack.io.results import angle_rows, position_rows, sd_rows
from handtrack.model.params import HandModel
from handtrack.tracking.bundles import FrameLog
from handtrack.tracking.quality import FrameQuality

SLICE = 512


class TextOut(Protocol):
    def write(self, text: str) -> object: ...


class RowSink:
    """Writes the rows of consecutive frames of one trial; the misfit runs carry over between blocks."""

    def __init__(
        self,
        model: HandModel,
        rate_hz: float,
        angles: TextOut | None,
        positions: TextOut | None = None,
        sd: TextOut | None = None,
    ) -> None:
        self.quality = FrameQuality(model)
        self.kin = self.quality.kin
        self.rate_hz = float(rate_hz)
        self.arch_ratio = model.arch_ratio
        self.angles, self.positions, self.sd = angles, positions, sd

    def write(self, first_frame: int, log: FrameLog, z: np.ndarray, events: dict[int, list[str]]) -> None:
        """Rows for the frames of ``log`` (frames ``first_frame``, ``first_frame + 1``, ...); ``z`` (k, M, 3)
        the markers of those frames, ``events[t]`` the tracker's flags of log row t. Formatted a slice of
        ``SLICE`` frames at a time (the text of a whole chunk would be most of the memory used)."""
        for a in range(0, len(z), SLICE):
            b = min(a + SLICE, len(z))
            part = FrameLog(*(arr[a:b] for arr in log[:4]), *log[4:])
            self._write(first_frame + a, part, z[a:b], {t - a: e for t, e in events.items() if a <= t < b})

    def _write(self, first_frame: int, log: FrameLog, z: np.ndarray, events: dict[int, list[str]]) -> None:
        k = len(z)
        states = log.states
        tracked = np.isfinite(states).all(axis=1)
        if tracked.all():  # once, for the fit and the positions
            points = self.kin.points_many(states)
        else:
            points = np.full((k, len(self.kin.point_names), 3), np.nan)
            points[tracked] = self.kin.points_many(states[tracked])
        if self.angles is not None:
            missing = (~np.isfinite(z).all(axis=2)).sum(axis=1)
            fit, flags = self.quality.block(states, z, log.gated, [events.get(t, ()) for t in range(k)], points)
            self.angles.write(angle_rows(first_frame, self.rate_hz, states, missing, fit, flags, self.arch_ratio))
        if self.positions is not None:
            self.positions.write(position_rows(first_frame, self.rate_hz, points[:, self.kin.n_markers :]))
        if self.sd is not None:
            self.sd.write(
                sd_rows(first_frame, self.rate_hz, np.where(tracked[:, None], log.sd, np.nan), self.arch_ratio)
            )
