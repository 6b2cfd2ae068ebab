"""The one in-memory form of a marker trial, and the checks every reader applies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from handtrack.model.layout import MIN_ROOT_MARKERS, ROLES, MarkerSet, marker_set_from_map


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

    def decimated(self, step: int) -> MarkerData:
        """Every ``step``-th frame, at the rate over ``step``: the same motion seen by a slower camera."""
        if step < 1:
            raise ValueError(f"{self.source}: a decimation step is 1 or more, not {step}")
        return self if step == 1 else replace(self, points=self.points[::step], rate_hz=self.rate_hz / step)

    def noise_sd_mm(self) -> float:
        """The markers' measurement noise, SD per axis (mm), read from the trial itself; NaN if it cannot be.

        White noise of SD s gives third differences of SD s * sqrt(20), while a hand's smooth motion adds
        little at capture rates (at 120 Hz a 5 m/s^3 jerk is 0.003 mm). A robust scale (1.4826 x the median
        absolute value) of every marker's third differences, pooled, so that a swap or a glitch does not
        count. Reads 0.2 / 0.4 / 0.8 mm on simulated trials of that noise, within 1 %; the real Qualisys
        exports (filtered by their software) read 0.004-0.007 mm.
        """
        d = np.diff(self.points, n=3, axis=0)
        d = np.abs(d[np.isfinite(d)])
        return float(1.4826 * np.median(d) / np.sqrt(20.0)) if d.size >= 30 else float("nan")

    def select(self, labels: tuple[str, ...] | None = None, label_map: Mapping[str, str] | None = None) -> MarkerData:
        """Map the source's labels onto ours and keep ``labels`` in that order.

        ``labels`` defaults to the marker set the map describes (the 24 protocol markers for a
        map without ``forearm``/``palm`` roles); markers with a role keep their own label.
        Unknown extra markers are dropped; a required label that is absent, or that two source
        labels map onto, or that is missing in every frame, raises :class:`TrialFormatError` --
        except a forearm or palm marker whose role keeps enough markers without
        it (3 forearm markers; any number of palm markers): that is a notice in ``meta["notices"]``,
        and the marker is left out of a derived marker set, or kept as missing in every frame
        when ``labels`` were given (a model's marker set; the tracker does without it).
        """
        derived = labels is None
        if derived:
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
        alive = {lab for lab, i in ours.items() if np.isfinite(self.points[:, i]).all(axis=1).any()}
        spare = _spare_markers(tuple(labels), alive)
        missing = [lab for lab in labels if lab not in ours and lab not in spare]
        if missing:
            raise TrialFormatError(f"{self.source}: missing required marker label(s): {', '.join(missing)}")
        dead = [lab for lab in labels if lab in ours and lab not in alive and lab not in spare]
        if dead:
            raise TrialFormatError(f"{self.source}: marker(s) missing in every frame: {', '.join(dead)}")
        notices = [
            f"{self.source}: marker {lab} is {'not in the file' if lab not in ours else 'missing in every frame'}; "
            f"{'left out of the marker set' if derived else 'tracked without it'} (its role has enough markers)"
            for lab in spare
        ]
        if derived:
            labels = tuple(lab for lab in labels if lab not in spare)
        pts = np.full((self.n_frames, len(labels), 3), np.nan)
        for k, lab in enumerate(labels):
            if lab in ours:
                pts[:, k] = self.points[:, ours[lab]]
        meta = dict(self.meta) | ({"notices": notices} if notices else {})
        return MarkerData(tuple(labels), self.rate_hz, pts, self.source, self.first_frame, meta)

    @property
    def notices(self) -> list[str]:
        """What :meth:`select` did without (a forearm or palm marker absent from the file), for the operator."""
        return list(self.meta.get("notices", []))


def _spare_markers(labels: tuple[str, ...], present: set[str]) -> list[str]:
    """Root/palm markers of ``labels`` not in ``present`` whose role still has enough markers without them."""
    try:
        ms = MarkerSet.from_labels(labels)
    except ValueError:
        return []
    root_absent = [lab for lab in ms.root if lab not in present]
    # forearm markers only: the bracelet is one rigid rectangle whose known size the calibration uses
    root_ok = not ms.is_bracelet and len(ms.root) - len(root_absent) >= MIN_ROOT_MARKERS
    return (root_absent if root_ok else []) + [lab for lab in ms.palm if lab not in present]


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


def common_marker_set(trials: list[MarkerData], label_map: Mapping[str, str] | None = None) -> list[MarkerData]:
    """Each trial label-mapped onto the marker set they all hold (a forearm or palm marker one trial lacks
    is left out of every trial, with a notice); see :meth:`MarkerData.select`."""
    selected = [t.select(label_map=label_map) for t in trials]
    shared = [lab for lab in selected[0].labels if all(lab in t.labels for t in selected[1:])]
    if all(t.labels == tuple(shared) for t in selected):
        return selected
    out = []
    for raw, sel in zip(trials, selected):
        dropped = [lab for lab in sel.labels if lab not in shared]
        again = raw.select(tuple(shared), label_map)
        notes = sel.notices + [f"{raw.source}: marker {lab} is left out: another trial lacks it" for lab in dropped]
        out.append(MarkerData(again.labels, again.rate_hz, again.points, again.source, again.first_frame,
                              dict(again.meta) | {"notices": notes}))  # fmt: skip
    return out
