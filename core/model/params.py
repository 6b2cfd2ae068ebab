"""Hand-model parameters: what a subject's calibration produces and the tracker needs.

Frames (right hand; a left hand is the mirror image, see ``kinematics``):

* **root** — rigid on the bracelet (or on the model's forearm markers), origin at the wrist
  centre of rotation; ``x`` along the bracelet's long side (pointing ulnar), ``y`` distal,
  ``z`` dorsal. For forearm markers other than the bracelet the same axes come from the hand
  (``core.geometry.rootframe``).
* **palm** — the root frame turned by wrist flexion (about root ``-x``) then radial
  deviation (about the flexed ``+z``; through a point ``wrist_dev_offset_mm`` distal of the
  wrist centre where the model has the wrist's two axes). At zero wrist angles it equals the root frame.
* **digit rest frame** — for each digit, a rotation of the palm frame placed at the MCP
  (thumb: TM) centre: ``y`` along the proximal segment, ``z`` dorsal, ``x`` the flexion axis
  direction (flexion turns about ``-x``). The digit plane is its ``y-z`` plane.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.disk.jsonfile import read_json
from handtrack.model.layout import BRACELET_LABELS, DIGITS, DigitMarker, MarkerSet

MODEL_SCHEMA = "handtrack.model/1"
PROTOCOL = "fu-santello-24"  # the 24-marker protocol of interfaces.md
# In a model's meta: the calibration trials' marker noise, SD per axis in mm (MarkerData.noise_sd_mm), which the
# tracker's reported SDs scale with (core.tracking.uncertainty.noise_scale)
NOISE_KEY = "marker_noise_mm"
# ... and the noise the SD factors were fitted at: the training population's, simulate_session's default, which
# MarkerData.noise_sd_mm reads as 0.397-0.401 mm on its trials
NOISE_REF_MM = 0.4
# ... and the capture rate they were fitted at (the simulator's, core.simulate.trials.RATE_HZ); below it the reported
# SDs widen (core.tracking.uncertainty.rate_scale)
RATE_REF_HZ = 120.0
# ... and the calibration residual per mm of that noise (RMS over a digit's markers, in the model's meta): what
# noise alone leaves on the training population (seeds 100-119, both hands, markers fixed on their segments): its
# 95th percentile over subject-hands is 1.59-1.65 per digit (median 1.49-1.58); a digit over it misfits (misfit_mm)
RESIDUAL_PER_NOISE = 1.6
# A digit whose markers miss the model by this much beyond their noise (misfit_mm) misfits: the calibration report
# notes it, its placement offsets are held harder (calibrate.misfit_weight), and a thumb's joint markers carry their
# skin-slide noise and a finger's knuckle marker its own noise in proportion up to it (tracking.filters.misfit_share)
MISFIT_NOTE_MM = 0.2


@dataclass(frozen=True)
class DigitGeometry:
    """Geometry of one digit in the palm frame.

    Attributes
    ----------
    base_mm : MCP centre (thumb: TM centre) in the palm frame, mm.
    base_rotvec : rotation vector (rad) of the digit rest frame in the palm frame.
    lengths_mm : three link lengths: base->next joint->next joint->fingertip centre, mm.
    """

    base_mm: tuple[float, float, float]
    base_rotvec: tuple[float, float, float]
    lengths_mm: tuple[float, float, float]


@dataclass(frozen=True)
class PalmArch:
    """The palm's arch: flexion of the 4th and 5th carpometacarpal (CMC) joints, one coordinate.

    The state ``L_CMC_flex`` turns the 5th metacarpal (carrying the little finger) about ``axis``
    through ``centre_mm["L"]``; the 4th (the ring finger) turns about the same axis direction through
    ``centre_mm["R"]`` by ``ratio`` times that angle. Both in the palm frame (right-hand canonical);
    flexion turns about ``-axis``, as a finger's flexion turns about its rest frame's ``-x``, so positive
    flexion folds the ulnar palm palmar (cupping). One coordinate, not two: CMC4 and CMC5 move together
    (CMC5 about twice CMC4), and a calibration trial cannot separate two coordinates that move the same
    two markers (R_MCP, L_MCP) in nearly the same direction.
    """

    centre_mm: dict[str, tuple[float, float, float]]  # keys R, L
    axis: tuple[float, float, float]  # unit, palm frame
    ratio: float = 0.5  # CMC4 flexion / CMC5 flexion
    # The ring and little fingers' bases and rest frames are where CMC5 flexion ``offset_rad`` puts them: the
    # angle's zero is the flattest palm of the calibration trial, not the posture the geometry was fitted at.
    offset_rad: float = 0.0


@dataclass(frozen=True)
class HandModel:
    """A subject-specific hand model (lengths mm): the paper's 29 DoF, and optionally the palm's arch."""

    hand: str
    bracelet_length_mm: float
    bracelet_width_mm: float
    bracelet_centre_mm: tuple[float, float, float]  # rectangle centre in the root frame
    digits: dict[str, DigitGeometry]  # keys T I M R L
    thickness_mm: dict[str, float]  # caliper thickness per digit marker label
    marker_height_mm: float = 0.0
    subject: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    # Forearm markers other than the bracelet: label -> position in canonical coordinates
    # relative to ``bracelet_centre_mm`` (which is then the origin of the learned template).
    root_markers_mm: dict[str, tuple[float, float, float]] | None = None
    # Markers rigid on the palm: label -> position in the (canonical) palm frame.
    palm_markers_mm: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    # Each digit's markers when they are not the protocol's four (MarkerSet.digits); empty: the protocol.
    digit_markers: tuple[tuple[DigitMarker, ...], ...] = ()
    # Each digit marker's placement across its digit: the offset (mm) along its segment's flexion axis
    # (the frame's x), off the dorsal midline. Calibration fits it; missing labels sit on the midline.
    marker_lateral_mm: dict[str, float] = field(default_factory=dict)
    # Each digit marker's depth correction (mm, dorsal positive): how much farther its centre sits from its joint
    # (or fingertip) centre than half the caliper thickness plus the marker height. Calibration fits one per digit
    # where the trial's joint motion shows it; missing labels: none.
    marker_depth_mm: dict[str, float] = field(default_factory=dict)
    # Each joint (skin-stretch) marker's placement along its digit (mm, distal positive): how far off its joint
    # line it sits, on the skin of the segment distal of the joint, so that offset turns with that segment while
    # the marker's height over the joint turns at half the joint's angle. Calibration fits it; missing labels: over
    # the joint.
    marker_along_mm: dict[str, float] = field(default_factory=dict)
    # The palm's arch (4th/5th CMC flexion), where calibration found the trial needs it; None: a rigid palm.
    arch: PalmArch | None = None
    # The wrist's radio-ulnar deviation axis this far (mm) distal of its flexion axis, on the line from the wrist
    # centre to the middle finger's MCP centre (both axes as the palm frame has them); 0: the paper's one wrist
    # centre. Calibration tries it only where the trial turns the wrist through both with the fingers still, and keeps
    # it from 1 mm (calibrate.WRIST_OFFSET_MIN_MM).
    wrist_dev_offset_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.hand not in ("right", "left"):
            raise ValueError(f"hand must be 'right' or 'left', not {self.hand!r}")
        missing = [d for d in DIGITS if d not in self.digits]
        if missing:
            raise ValueError(f"model lacks digits {missing}")
        if not np.isfinite(self.wrist_dev_offset_mm):
            raise ValueError(
                f"wrist deviation-axis offset must be a finite number of mm, not {self.wrist_dev_offset_mm}"
            )

    def marker_radius_mm(self, label: str) -> float:
        """Distance of a digit marker's centre from its joint (or fingertip) centre."""
        return (
            0.5 * float(self.thickness_mm[label])
            + float(self.marker_height_mm)
            + float(self.marker_depth_mm.get(label, 0.0))
        )

    def tip_radius_mm(self, digit: str) -> float:
        """Radius of the fingertip sphere (half the tip thickness)."""
        return 0.5 * float(self.thickness_mm[f"{digit}_TIP"])

    @property
    def arch_ratio(self) -> float | None:
        """CMC4 / CMC5 flexion of the palm arch; None for a rigid palm (the outputs' switch for its columns)."""
        return None if self.arch is None else float(self.arch.ratio)

    @property
    def marker_set(self) -> MarkerSet:
        root = tuple(self.root_markers_mm) if self.root_markers_mm else BRACELET_LABELS
        return MarkerSet(root, tuple(self.palm_markers_mm), self.digit_markers)

    def root_template_mm(self) -> np.ndarray:
        """Root marker positions (K, 3) in the (right-hand canonical) root frame, in marker-set order."""
        if self.root_markers_mm:
            local = np.array([self.root_markers_mm[lab] for lab in self.marker_set.root], float)
        else:
            half_l, half_w = 0.5 * self.bracelet_length_mm, 0.5 * self.bracelet_width_mm
            local = np.array(
                [[-half_l, half_w, 0.0], [half_l, half_w, 0.0], [half_l, -half_w, 0.0], [-half_l, -half_w, 0.0]]
            )
        return local + np.asarray(self.bracelet_centre_mm)

    # -- serialisation ---------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not self.digit_markers:
            del d["digit_markers"]  # the protocol's: files stay as they were
        if not self.marker_lateral_mm:
            del d["marker_lateral_mm"]  # every marker on the midline: files stay as they were
        if not self.marker_depth_mm:
            del d["marker_depth_mm"]  # every marker at its caliper depth: files stay as they were
        if not self.marker_along_mm:
            del d["marker_along_mm"]  # every joint marker over its joint: files stay as they were
        if self.arch is None:
            del d["arch"]  # a rigid palm: files stay as they were
        if self.wrist_dev_offset_mm == 0.0:
            del d["wrist_dev_offset_mm"]  # one wrist centre: files stay as they were
        d["schema"] = MODEL_SCHEMA
        d["protocol"] = PROTOCOL
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "model") -> HandModel:
        if d.get("schema") != MODEL_SCHEMA:
            raise ValueError(f"{source}: not a HandTrack model (schema {d.get('schema')!r}, expected {MODEL_SCHEMA!r})")
        if d.get("protocol", PROTOCOL) != PROTOCOL:
            raise ValueError(f"{source}: model is for marker protocol {d.get('protocol')!r}, not {PROTOCOL!r}")
        try:
            digits = {
                k: DigitGeometry(
                    base_mm=tuple(map(float, v["base_mm"])),
                    base_rotvec=tuple(map(float, v["base_rotvec"])),
                    lengths_mm=tuple(map(float, v["lengths_mm"])),
                )
                for k, v in d["digits"].items()
            }
            root = d.get("root_markers_mm")
            arch = d.get("arch")
            if arch is not None:
                arch = PalmArch(
                    centre_mm={k: tuple(map(float, v)) for k, v in arch["centre_mm"].items()},
                    axis=tuple(map(float, arch["axis"])),
                    ratio=float(arch["ratio"]),
                    offset_rad=float(arch.get("offset_rad", 0.0)),
                )
                if set(arch.centre_mm) != {"R", "L"} or len(arch.axis) != 3:
                    raise ValueError("the palm arch needs centres R and L and a 3-vector axis")
            return cls(
                hand=d["hand"],
                bracelet_length_mm=float(d["bracelet_length_mm"] if root is None else d.get("bracelet_length_mm", 0)),
                bracelet_width_mm=float(d["bracelet_width_mm"] if root is None else d.get("bracelet_width_mm", 0)),
                bracelet_centre_mm=tuple(map(float, d["bracelet_centre_mm"])),
                digits=digits,
                thickness_mm={k: float(v) for k, v in d["thickness_mm"].items()},
                marker_height_mm=float(d.get("marker_height_mm", 0.0)),
                subject=str(d.get("subject", "")),
                meta=dict(d.get("meta", {})),
                root_markers_mm=None if root is None else {k: tuple(map(float, v)) for k, v in root.items()},
                palm_markers_mm={k: tuple(map(float, v)) for k, v in d.get("palm_markers_mm", {}).items()},
                digit_markers=tuple(tuple(DigitMarker(**m) for m in dm) for dm in d.get("digit_markers", ())),
                marker_lateral_mm={k: float(v) for k, v in d.get("marker_lateral_mm", {}).items()},
                marker_depth_mm={k: float(v) for k, v in d.get("marker_depth_mm", {}).items()},
                marker_along_mm={k: float(v) for k, v in d.get("marker_along_mm", {}).items()},
                arch=arch,
                wrist_dev_offset_mm=float(d.get("wrist_dev_offset_mm", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: malformed model file ({exc})") from exc

    def save(self, path: str | Path) -> None:
        """Write atomically (temp file then rename), so no half-written model is left."""
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | Path) -> HandModel:
        path = Path(path)
        return cls.from_dict(read_json(path, "model file"), source=str(path))


def finger_rest_rotation(base_mm: np.ndarray, abduction_axis: np.ndarray) -> np.ndarray:
    """The rest frame of a finger in the palm frame, by the zero-angle convention.

    ``y`` (zero abduction, zero flexion) points along the line from the wrist centre to the MCP
    centre; ``z`` is the MCP abduction axis (dorsal) made normal to it; ``x = y x z``. So a finger
    in line with the wrist-MCP line has zero MCP flexion and abduction whatever its abduction axis:
    that axis's tilt about ``x`` (which a trial flexing the finger alone cannot show) does not move
    the zero. Returns a rotation matrix (3, 3).
    """
    y = np.asarray(base_mm, float)
    y = y / np.linalg.norm(y)
    z = np.asarray(abduction_axis, float)
    z = z - np.dot(z, y) * y
    z = z / np.linalg.norm(z)
    (y0, y1, y2), (z0, z1, z2) = y, z  # y x z by hand: np.cross on two 3-vectors costs ten times more
    x = np.array([y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0])
    return np.column_stack([x, y, z])


def misfit_mm(model, unknown: float = 0.0) -> np.ndarray:
    """(5,) per digit of DIGITS: how far its markers missed the calibrated model beyond what their noise explains
    (mm), from the model's meta (:func:`digit_misfit_mm`); ``unknown`` for every digit of a model calibrated before
    both were stored."""
    meta = getattr(model, "meta", None)
    resid = meta.get("marker_residual_mm") if isinstance(meta, dict) else None
    noise = meta.get(NOISE_KEY) if isinstance(meta, dict) else None
    if not isinstance(resid, dict) or not isinstance(noise, (int, float)) or not np.isfinite(noise):
        return np.full(len(DIGITS), float(unknown))
    return digit_misfit_mm(resid, float(noise), model.marker_set)


def digit_misfit_mm(residual_mm: dict[str, float], noise_mm: float, marker_set: MarkerSet) -> np.ndarray:
    """(5,) per digit: ``sqrt(max(0, r^2 - (RESIDUAL_PER_NOISE * noise_mm)^2))``, ``r`` the RMS over the digit's
    markers of the calibration's residual (``residual_mm`` per label)."""
    out = np.zeros(len(DIGITS))
    for k, d in enumerate(DIGITS):
        r = [float(residual_mm[m.label]) for m in marker_set.digit_markers(d) if m.label in residual_mm]
        if r:
            out[k] = np.sqrt(max(0.0, float(np.mean(np.square(r))) - (RESIDUAL_PER_NOISE * noise_mm) ** 2))
    return out
