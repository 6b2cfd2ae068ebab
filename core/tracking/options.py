"""Tracker settings with documented defaults (all units in names)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

SCHEMES = ("cascade", "full")
PROCESS_MODELS = ("random_walk", "constant_velocity")
MISSING_MODES = ("drop", "extrapolate")


@dataclass(frozen=True)
class TrackerOptions:
    """How the EKF runs.

    scheme : ``cascade`` (the paper: root -> index-middle-wrist -> thumb, ring-little) or ``full``
        (one 29-state filter).
    process : ``random_walk`` (the paper's static model; ``*_velocity_sd`` are the paper's sigma_R)
        or ``constant_velocity`` (states and rates; ``*_accel_sd`` drive it).
    missing : ``drop`` (missing markers contribute no rows) or ``extrapolate`` (the paper: a
        sub-filter with a missing marker continues its last change, x_k = 2 x_{k-1} - x_{k-2}).
    marker_sd_mm : measurement noise per axis (marker noise, placement error).
    skin_slide_sd_mm : extra noise of a joint marker along its arc: the skin-stretch model
        alpha = theta / 2 is approximate, and without it a hidden fingertip marker would leave the
        last joint's angle to be read from the joint marker's sub-millimetre slide.
    gate : innovation gate on each marker's squared Mahalanobis distance (0 disables); the default
        is the chi-square(3) 0.9999 quantile, so a genuine sample is rejected about once in 10^4.
    coupling : while a fingertip marker is hidden, tie the last joint (DIP; thumb IP) to the one
        before it (PIP; thumb MCP) by a line learned online from this trial's fully visible frames
        (the interphalangeal coupling of real hands), starting from the anatomical prior
        DIP ~ 2/3 PIP worth half a second of frames; the line's scatter is its uncertainty.
    lost_after_frames : a digit with half or more of its present markers (2 or more) failing the gate
        this many frames in a row is re-initialised by frame-wise least squares (its prediction, not its markers, is wrong:
        a ghost sample fails alone). 0 disables.
    joint_limits : keep angles within the physiological ranges of ``core.model.limits``.
    reinit_after_s : a sub-chain whose markers were all missing this long is re-initialised by
        frame-wise least squares when they return.
    """

    scheme: str = "cascade"
    process: str = "random_walk"
    missing: str = "drop"
    marker_sd_mm: float = 0.6
    skin_slide_sd_mm: float = 2.0
    coupling: bool = True
    coupling_memory_s: float = 2.0  # time constant of the online regression (the current task's synergy)
    coupling_min_sd_deg: float = 2.0
    gate: float = 21.1
    lost_after_frames: int = 3
    joint_limits: bool = True
    reinit_after_s: float = 0.25
    root_translation_velocity_sd: float = 150.0  # mm/s
    root_rotation_velocity_sd: float = 90.0  # deg/s
    wrist_velocity_sd: float = 120.0  # deg/s
    finger_velocity_sd: float = 250.0  # deg/s
    thumb_velocity_sd: float = 250.0  # deg/s
    root_translation_accel_sd: float = 3000.0  # mm/s^2 (constant-velocity model)
    root_rotation_accel_sd: float = 1500.0  # deg/s^2
    wrist_accel_sd: float = 2500.0  # deg/s^2
    finger_accel_sd: float = 6000.0  # deg/s^2
    thumb_accel_sd: float = 6000.0  # deg/s^2

    def __post_init__(self) -> None:
        for name, allowed in (("scheme", SCHEMES), ("process", PROCESS_MODELS), ("missing", MISSING_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, not {getattr(self, name)!r}")
        for name, value in asdict(self).items():
            if isinstance(value, float) and (value < 0 or value != value):
                raise ValueError(f"{name} must be a non-negative number, not {value!r}")
        if self.marker_sd_mm <= 0:
            raise ValueError("marker_sd_mm must be positive")
