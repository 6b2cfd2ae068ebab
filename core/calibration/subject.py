"""The subject file of interfaces.md: what the operator measures before calibration."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from handtrack.disk.atomic import atomic_path
from handtrack.disk.jsonfile import read_json
from handtrack.model.layout import THICKNESS_LABELS

THICKNESS_RANGE_MM = (3.0, 60.0)
BRACELET_RANGE_MM = (10.0, 200.0)
MARKER_HEIGHT_RANGE_MM = (0.0, 30.0)


class SubjectError(ValueError):
    """A subject file or entry that cannot be used; the message names the field."""


def _number(value: Any, name: str, lo: float, hi: float, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SubjectError(f"{name}: {value!r} is not a number")
    v = float(value)
    if not math.isfinite(v) or (v <= 0 and not (allow_zero and v == 0)):
        raise SubjectError(f"{name}: {value!r} must be a positive number of mm")
    if not lo <= v <= hi:
        raise SubjectError(f"{name}: {v:g} mm is implausible (expected {lo:g}-{hi:g} mm)")
    return v


@dataclass(frozen=True)
class Subject:
    """Caliper measurements of one subject's hand (mm)."""

    subject: str
    hand: str
    bracelet_length_mm: float | None  # None: no bracelet (the root frame comes from other forearm markers)
    bracelet_width_mm: float | None
    thickness_mm: dict[str, float]
    marker_height_mm: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Any) -> Subject:
        """Validate every field; the first bad one is named in the :class:`SubjectError`."""
        if not isinstance(d, dict):
            raise SubjectError("subject file must hold a JSON object")
        sid = d.get("subject")
        if not isinstance(sid, str) or not sid.strip():
            raise SubjectError("subject: missing or empty subject ID")
        hand = d.get("hand")
        if hand not in ("right", "left"):
            raise SubjectError(f"hand: {hand!r} must be 'right' or 'left'")
        br = d.get("bracelet_mm")
        if br is None:  # allowed: a marker set with other forearm markers needs no bracelet
            length = width = None
        elif not isinstance(br, dict):
            raise SubjectError("bracelet_mm: must hold length and width")
        else:
            length = _number(br.get("length"), "bracelet_mm.length", *BRACELET_RANGE_MM)
            width = _number(br.get("width"), "bracelet_mm.width", *BRACELET_RANGE_MM)
        height = _number(d.get("marker_height_mm", 0.0), "marker_height_mm", *MARKER_HEIGHT_RANGE_MM, allow_zero=True)
        th = d.get("thickness_mm")
        if not isinstance(th, dict):
            raise SubjectError("thickness_mm: missing")
        thickness = {}
        for lab in THICKNESS_LABELS:
            if lab not in th:
                raise SubjectError(f"thickness_mm.{lab}: missing")
            thickness[lab] = _number(th[lab], f"thickness_mm.{lab}", *THICKNESS_RANGE_MM)
        unknown = sorted(set(th) - set(THICKNESS_LABELS))
        if unknown:
            raise SubjectError(f"thickness_mm: unknown label(s) {', '.join(unknown)}")
        known = {"subject", "hand", "bracelet_mm", "marker_height_mm", "thickness_mm"}
        return cls(sid.strip(), hand, length, width, thickness, height, {k: v for k, v in d.items() if k not in known})

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"subject": self.subject, "hand": self.hand}
        if self.bracelet_length_mm is not None:
            out["bracelet_mm"] = {"length": self.bracelet_length_mm, "width": self.bracelet_width_mm}
        return out | {"marker_height_mm": self.marker_height_mm, "thickness_mm": dict(self.thickness_mm), **self.extra}

    @classmethod
    def load(cls, path: str | Path) -> Subject:
        path = Path(path)
        d = read_json(path, "subject file", SubjectError)
        try:
            return cls.from_dict(d)
        except SubjectError as exc:
            raise SubjectError(f"{path}: {exc}") from None

    def save(self, path: str | Path) -> None:
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
