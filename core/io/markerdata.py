"""The one in-memory form of a marker trial, and the checks every reader applies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from core.model.layout import ROLES, marker_set_from_map


class TrialFormatError(ValueError):
    """A trial file (or stream) that cannot be used; the message names the source and the fault."""


@dataclass(frozen=True)
class MarkerData:
    """Labelled 3-D marker trajectories.

    Attributes
    ----------
    labels : marker labels, one per column of ``points``.
    rate_hz : sampling rate, Hz.
    points : (frames, markers, 3) positions in mm, NaN where a sample is missing.
    source : where the data came from (file path or stream name), for messages.
    first_frame : number of the first frame in the source.
    """

    labels: tuple[str, ...]
    rate_hz: float
    points: np.ndarray
    source: str = "<memory>"
    first_frame: int = 0
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        pts = self.points
        if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] != len(self.labels):
            raise TrialFormatError(f"{self.source}: points must be (frames, {len(self.labels)}, 3), got {pts.shape}")
        if not np.isfinite(self.rate_hz) or self.rate_hz <= 0:
            raise TrialFormatError(f"{self.source}: missing or non-positive sampling rate ({self.rate_hz})")
        dup = sorted({lab for lab in self.labels if self.labels.count(lab) > 1})
        if dup:
            raise TrialFormatError(f"{self.source}: duplicate marker label(s) {', '.join(dup)}")

    @property
    def n_frames(self) -> int:
        return int(self.points.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.rate_hz

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.rate_hz

    def visible(self) -> np.ndarray:
        """(frames, markers) bool: True where the sample is present."""
        return np.isfinite(self.points).all(axis=2)

    def select(self, labels: tuple[str, ...] | None = None, label_map: Mapping[str, str] | None = None) -> MarkerData:
        """Map the source's labels onto ours and keep ``labels`` in that order.

        ``labels`` defaults to the marker set the map describes (the 24 protocol markers for a
        map without ``forearm``/``palm`` roles); markers with a role keep their own label.
        Unknown extra markers are dropped; a required label that is absent, or that two source
        labels map onto, or that is missing in every frame, raises :class:`TrialFormatError`.
        """
        if labels is None:
            try:
                labels = marker_set_from_map(dict(label_map or {})).labels
            except ValueError as exc:
                raise TrialFormatError(f"{self.source}: label map: {exc}") from None
        mapping = {k: (k if v in ROLES else v) for k, v in (label_map or {}).items()}
        ours: dict[str, int] = {}
        for i, lab in enumerate(self.labels):
            target = mapping.get(lab, lab)
            if target in ours and target in labels:
                raise TrialFormatError(
                    f"{self.source}: labels {self.labels[ours[target]]!r} and {lab!r} both map to {target!r}"
                )
            ours[target] = i
        missing = [lab for lab in labels if lab not in ours]
        if missing:
            raise TrialFormatError(f"{self.source}: missing required marker label(s): {', '.join(missing)}")
        idx = [ours[lab] for lab in labels]
        pts = self.points[:, idx, :]
        dead = [lab for lab, alive in zip(labels, np.isfinite(pts).all(axis=2).any(axis=0)) if not alive]
        if dead:
            raise TrialFormatError(f"{self.source}: marker(s) missing in every frame: {', '.join(dead)}")
        return MarkerData(tuple(labels), self.rate_hz, pts, self.source, self.first_frame, dict(self.meta))


def check_units_mm(points: np.ndarray, source: str) -> None:
    """Reject data that is plainly not in millimetres (a hand spans well over 50 mm).

    The check uses the median, over frames, of the extent of all visible markers.
    """
    fin = np.isfinite(points).all(axis=2)
    if not fin.any():
        raise TrialFormatError(f"{source}: no marker sample in any frame")
    ext = []
    step = max(1, points.shape[0] // 200)
    for t in range(0, points.shape[0], step):
        p = points[t][fin[t]]
        if len(p) >= 2:
            ext.append(float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))))
    if ext and np.median(ext) < 2.0:
        raise TrialFormatError(
            f"{source}: marker cloud spans only {np.median(ext):.3g} units; the values look like metres, "
            "but millimetres are required"
        )
