"""Which channels of a marker stream hold which marker coordinate (pure parsing, no LSL).

A MoCap stream has three float channels per marker. Its description names them in one of the
usual ways: a ``marker`` and a ``type`` (``PositionX``) per channel (XDF), or a ``label`` such
as ``R_TIP_X``, ``R_TIP.x``, ``R_TIP X``, ``R_TIP:X`` or ``R_TIPx``. Labels may carry a Vicon-style
``Subject:`` prefix. ``unit`` is honoured (millimetres or metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from handtrack.io.columns import split_axis
from handtrack.io.markerdata import TrialFormatError
from handtrack.model.layout import ROLES

_AXIS_TYPES = {"positionx": 0, "positiony": 1, "positionz": 2}
_UNITS = {
    "mm": 1.0,
    "millimeter": 1.0,
    "millimeters": 1.0,
    "millimetre": 1.0,
    "millimetres": 1.0,
    "m": 1000.0,
    "meter": 1000.0,
    "meters": 1000.0,
    "metre": 1000.0,
    "metres": 1000.0,
    "cm": 10.0,
    "centimeters": 10.0,
    "centimetres": 10.0,
}


@dataclass(frozen=True)
class ChannelDesc:
    """What a stream's description says about one channel (empty strings where it says nothing)."""

    label: str = ""
    marker: str = ""
    type: str = ""
    unit: str = ""


@dataclass(frozen=True)
class MarkerLayout:
    """Marker labels of a stream and, per marker, the channel index of its x, y and z."""

    labels: tuple[str, ...]
    index: np.ndarray  # (markers, 3) int channel indices
    scale_to_mm: float
    n_channels: int

    def to_points(self, samples: np.ndarray) -> np.ndarray:
        """(k, channels) stream samples -> (k, markers, 3) in mm."""
        return np.asarray(samples, dtype=float)[:, self.index] * self.scale_to_mm


def _axis_of(ch: ChannelDesc) -> tuple[str, int] | None:
    t = ch.type.strip().lower()
    if ch.marker.strip() and t in _AXIS_TYPES:
        return ch.marker.strip(), _AXIS_TYPES[t]
    return split_axis(ch.label)


def parse_layout(channels: list[ChannelDesc], n_channels: int, source: str) -> MarkerLayout:
    """Build the marker layout of a stream, or raise :class:`TrialFormatError` naming the fault."""
    if n_channels <= 0 or n_channels % 3:
        raise TrialFormatError(f"{source}: {n_channels} channels is not three per marker (x, y, z)")
    if not channels:
        raise TrialFormatError(
            f"{source}: the stream describes no channels (desc/channels/channel), so its markers cannot be named"
        )
    if len(channels) != n_channels:
        raise TrialFormatError(
            f"{source}: the description lists {len(channels)} channels but the stream has {n_channels}"
        )
    order: list[str] = []
    axes: dict[str, list[int]] = {}
    units: set[str] = set()
    for i, ch in enumerate(channels):
        parsed = _axis_of(ch)
        if parsed is None:
            what = f"label {ch.label!r}" if ch.label else "no label"
            raise TrialFormatError(
                f"{source}: channel {i + 1} has {what}; expected a marker coordinate such as 'R_TIP_X' "
                "or a marker with type PositionX/Y/Z"
            )
        name, axis = parsed
        if name not in axes:
            axes[name] = [-1, -1, -1]
            order.append(name)
        if axes[name][axis] >= 0:
            raise TrialFormatError(f"{source}: marker {name!r} has two {'XYZ'[axis]} channels")
        axes[name][axis] = i
        if ch.unit.strip():
            units.add(ch.unit.strip().lower())
    incomplete = [n for n in order if min(axes[n]) < 0]
    if incomplete:
        raise TrialFormatError(f"{source}: marker(s) without all of X, Y and Z: {', '.join(incomplete)}")
    if len(units) > 1:
        raise TrialFormatError(f"{source}: channels use different units ({', '.join(sorted(units))})")
    unit = units.pop() if units else "millimeters"
    if unit not in _UNITS:
        raise TrialFormatError(f"{source}: unknown unit {unit!r} (expected millimeters or meters)")
    return MarkerLayout(tuple(order), np.array([axes[n] for n in order], dtype=np.intp), _UNITS[unit], n_channels)


def protocol_index(
    labels: tuple[str, ...], wanted: tuple[str, ...], label_map: dict[str, str], source: str
) -> np.ndarray:
    """Index into ``labels`` of each of ``wanted`` after the label map (and a ``Subject:`` prefix strip)."""
    label_map = {k: (k if v in ROLES else v) for k, v in label_map.items()}  # role markers keep their label
    ours: dict[str, int] = {}
    for i, lab in enumerate(labels):
        target = label_map.get(lab, lab)
        if target not in wanted and ":" in lab:  # Vicon-style "Subject:Marker"
            short = lab.rsplit(":", 1)[1]
            target = label_map.get(short, short)
        if target in ours and target in wanted:
            raise TrialFormatError(f"{source}: markers {labels[ours[target]]!r} and {lab!r} both map to {target!r}")
        ours[target] = i
    missing = [w for w in wanted if w not in ours]
    if missing:
        raise TrialFormatError(
            f"{source}: the stream lacks protocol marker(s) {', '.join(missing)} "
            f"(it has {', '.join(labels[:8])}{', ...' if len(labels) > 8 else ''}; a label map can rename them)"
        )
    return np.array([ours[w] for w in wanted], dtype=np.intp)
