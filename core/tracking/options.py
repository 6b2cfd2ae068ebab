"""Tracker settings: one dataclass, and for every field its unit, help text and command-line flag.

Everything that shows or takes an option (``handtrack track``/``live`` flags, the app's settings
panels, the session file) is generated from :func:`option_specs`, so a field added here is added
everywhere with its default stated once.

scheme : ``full`` (one 29-state filter, the default) or ``cascade`` (the paper: root ->
    index-middle-wrist -> thumb, ring-little). The cascade fixes the wrist from the palm and the
    index and middle fingers alone, so a wrist error there is absorbed by the thumb's and the ring and little
    fingers' angles; one filter weighs every marker for every state. On the 18 real Qualisys
    trials resting digits moving more than twice their marker lines went 23 -> 15 of 72, on the
    population simulator the worst PIP/DIP/IP RMSE 1.62/1.89 -> 1.50/1.84 deg; it costs about
    twice the cascade's time per frame (44 vs 20 us, ``benchmarks/bench_tracking.py``).
process : ``random_walk`` (the paper's static model; ``*_velocity_sd`` are the paper's sigma_R), the default, or
    ``constant_velocity`` (states and rates, white-noise acceleration; ``*_accel_sd`` drive it). A random walk holds
    a digit where it was while its markers are hidden: a ring finger whose PIP, DIP and nail markers were hidden
    through 17 frames of a 160 deg/s flexion fell 12 deg behind at the MCP and 25 mm at the tip (population seed 28
    right, pinch); keeping its rate, its tip RMSE was 1.34 mm. The fingers' and the thumb's accelerations were
    measured on the evaluation population (``benchmarks/eval_population.py 20 --set process=constant_velocity
    finger_accel_sd=A thumb_accel_sd=A``, seeds 0-19): worst PIP/DIP/IP 4.05 / 13.4 deg at 20000 deg/s^2,
    3.87 / 5.99 at 6000, 3.27 / 2.51 at 2000, 1.95 / 1.92 at 600 (the random walk's 1.42 / 1.59); 600 is the
    option's default. The forearm's and the wrist's were not tuned. It is not the default: real fingertips hidden
    on purpose do not prefer it (``benchmarks/eval_real_occlusion.py``: forward better in 14 of 36 cases, smoothed
    in 26, means within 0.2 mm either way) and its rates double the state: 124 against 35 us per frame for the full
    filter, 32 against 16 for the cascade (``benchmarks/bench_tracking.py``).
    Each motion model has its own SD calibration (``core.tracking.uncertainty``).
missing : ``drop`` (missing markers contribute no rows) or ``extrapolate`` (the paper: a
    sub-filter with a missing marker continues its last change, x_k = 2 x_{k-1} - x_{k-2}).
marker_sd_mm : measurement noise per axis (marker noise, placement error).
skin_slide_sd_mm : extra noise of a finger's joint marker along its arc (the skin-stretch model
    alpha = theta / 2 is approximate). Off by default: it was there so that a hidden fingertip
    marker would not leave the last joint's angle to be read from the joint marker's
    sub-millimetre slide, which the DIP-PIP coupling now holds. With 2 mm the population's
    worst PIP/DIP/IP was 1.84 deg (grasp) against 1.59 without, and on the 18 real Qualisys trials
    more resting digits moved over twice their marker lines (16 against 12 of 72); real
    fingertips hidden on purpose are mixed (six trials: ring 2.68 mm against 1.58 without; the
    other twelve: forward worst 13.55 against 7.09 mm, smoothed mean 1.68 against 1.87).
thumb_skin_slide_sd_mm : the same for the thumb's joint markers, 2 mm where the calibration found the thumb
    misfitting, in proportion below (``core.tracking.filters.thumb_slide_sd_mm``: times its misfit over
    ``params.MISFIT_NOTE_MM``, 0.2 mm, at most once). The model fits real thumbs worst (1.5-2.4 mm RMS on the
    Qualisys trials; a 5-DoF chain; their misfit 0.3-3.1 mm, so every one carries the whole 2 mm), so a hidden real
    thumb tip must not be read from the IP marker's slide (real thumb tips hidden on purpose: 2.19 and 2.70 mm with
    it, 2.84 and 2.57 without). A thumb the model fits (the population's, misfit 0.00) carries none: there the noise
    drowned the IP marker's half-angle slide that shows the IP while the nail marker is hidden (tips lost first,
    seeds 0-19: worst forward hidden tip 2.15 -> 1.64 mm, PIP/DIP/IP 2.28 -> 1.88 deg).
finger_shift_sd_mm : a common shift of a finger's PIP, DIP and nail markers along its proximal phalanx, taken as
    measurement noise the three share (each frame's own; SD in mm; 0: none). The model's MCP centre is fixed in the
    palm; on the real Qualisys trials a resting finger's distal markers moved along the finger together against the
    model by 0.2-0.4 mm SD, following the wrist, and the filter read that as PIP and DIP flexion (a resting ring DIP
    moving 4x its marker line). Only while all three are seen: with one hidden the others no longer tell the shift
    from the flexion (a hidden DIP marker let PIP and DIP share a fast bend as the shift pleased: 58 deg off). With
    1 mm, on the 18 real trials per placement (``benchmarks/eval_realdata.py --all --placements``) resting digits
    over twice their marker lines 9 -> 5 of 72 (each trial on itself 12 -> 5), moving hinges under 0.9 4 -> 3 of 38
    (the moving little PIPs already under it lower: 0.72 -> 0.59, 0.82 -> 0.74); the population's figures within
    0.02 (``eval_population.py 20``, and ``--trials flexion``, ``--arch``); about 3 % per frame.
knuckle_sd_mm : the least measurement noise of a finger's MCP (knuckle) marker, per axis, in place of
    ``marker_sd_mm``: the skin over the knuckle slides on its own. On the real Qualisys trials a resting ring
    finger's MCP-PIP marker distance varied 1.2 mm SD while its distal distances held within 0.2 mm, and the
    filter read the slide as flexion. With 1.8 mm (3x the marker noise) resting digits moving more than twice
    their marker lines went 12 -> 9 of 72 (Pinky / Ring trials 4 -> 3 of 24); the population simulator, whose
    knuckle markers do not slide, is unchanged (its worst tips, PIP/DIP/IP and hidden tips within 0.02). Since
    taken only as far as the calibration finds the finger misfitting, as the thumb's slide
    (``core.tracking.filters.knuckle_sd_floors``: from ``marker_sd_mm`` up to this in proportion to the finger's
    misfit over ``params.MISFIT_NOTE_MM``; every real finger's misfit, 0.24-1.76 mm, is over it, so every real
    knuckle keeps 1.8). On a finger the model fits, the wide knuckle let a finger seen by its knuckle marker alone
    coast through a fast flexion: population seeds 20-39, the worst forward hidden tip 3.60 -> 1.57 mm (seed 28
    right's ring, 17 frames of a 160 deg/s flexion with only the knuckle seen).
gate : innovation gate on each marker's squared Mahalanobis distance (0 disables); the default
    is the chi-square(3) 0.9999 quantile, so a genuine sample is rejected about once in 10^4.
coupling : while a fingertip marker is hidden, tie the last joint (DIP; thumb IP) to the one
    before it (PIP; thumb MCP) by a line learned online from this trial's fully visible frames
    (the interphalangeal coupling of real hands), starting from the anatomical prior
    DIP ~ 2/3 PIP worth half a second of frames; the line's scatter is its uncertainty.
lost_after_frames : a digit with half or more of its present markers (2 or more) failing the gate
    this many frames in a row is re-initialised by frame-wise least squares (its prediction, not
    its markers, is wrong: a ghost sample fails alone). 0 disables. 1 (it was 3): on the simulated flexion
    trial, as fast as the real flexions (``benchmarks/eval_population.py 20 --trials flexion``), a middle finger
    whose DIP and nail markers were both gated at the start of a fast flexion lost them for good when the DIP
    marker was then hidden, and settled 47 deg off at the DIP (PIP/DIP/IP worst 4.96 deg; with 1, 2.92); pinch,
    grasp and the 18 real trials per placement came out the same.
adaptive_noise : a finger whose accepted markers' innovations (squared Mahalanobis distances over their expectation)
    run, as a 40 ms running mean, over twice their usual level (a 4 s running mean) gets its process variance
    multiplied by the ratio over that, up to 16x (a random walk 4x as fast), until they settle. The random walk
    trails a fast flexion: on the simulated flexion trial, as fast as the real ones, a middle finger extending at
    some 500 deg/s with its nail hidden lagged until the gate rejected its DIP marker. Not the thumb: on a real thumb
    abduction trial, whose thumb the model misfits by 1.6 mm RMS, the loosened thumb was pulled by its 6 mm MCP-marker
    misfit into another pose whose IP and tip markers the gate then rejected, and re-solving it found that pose again.
    Nor a finger whose markers sit farther from the model than its misfit distance (its innovations are large
    because the model does not fit it there, as a real little finger at full flexion). It reads the distances the
    gate computes, so ``gate`` 0 turns it off too. The random walk only: the constant-velocity model follows a
    movement's rate already, and its SD factors were fitted without it. Off: ``--no-adaptive-noise``.
misfit_after_frames : a digit whose markers (2 or more, gated or not) sit, RMS, farther from the model than 3x its
    calibrated residual and 3 mm more this many frames in a row is re-solved on its next frame. 3 (it was 5): the
    frames the `misfit:D` flag waits (``core.tracking.quality.MISFIT_FRAMES``), so a digit flagged is re-solved
    at once. On the simulated flexion trial a middle finger whose nail was hidden through a 500 deg/s extension
    trailed it, its DIP marker was gated, and it read 22 mm off until re-solved; pinch, grasp and the 18 real
    trials per placement came out the same.
joint_limits : keep angles within the physiological ranges of ``core.model.limits``.
reinit_after_s : a sub-chain whose markers were all missing this long is re-initialised by
    frame-wise least squares when they return.
"""

from __future__ import annotations

from dataclasses import MISSING, asdict, dataclass, field, fields, replace
from typing import Any

SCHEMES = ("cascade", "full")
PROCESS_MODELS = ("random_walk", "constant_velocity")
MISSING_MODES = ("drop", "extrapolate")


def _opt(default: Any, label: str, help: str, unit: str = "", flag: str = "", choices: tuple = (), basic=False):
    """A field with what a person needs to set it: a label, a sentence, the unit, the CLI flag."""
    meta = {"label": label, "help": help, "unit": unit, "flag": flag, "choices": choices, "basic": basic}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class TrackerOptions:
    """How the EKF runs (see the module docstring for what each setting does)."""

    scheme: str = _opt("full", "Filter layout", "one 29-state filter, or the paper's four filters in order",
                       choices=SCHEMES)  # fmt: skip
    process: str = _opt("random_walk", "Motion model", "random walk (the paper) or constant velocity",
                        choices=PROCESS_MODELS)  # fmt: skip
    missing: str = _opt("drop", "Missing markers", "leave them out of the update, or the paper's extrapolation",
                        choices=MISSING_MODES)  # fmt: skip
    marker_sd_mm: float = _opt(0.6, "Marker noise", "how far a marker sample may stray from where it is (per axis)",
                               "mm", basic=True)  # fmt: skip
    skin_slide_sd_mm: float = _opt(0.0, "Skin slide", "extra uncertainty of a finger's joint marker along its arc",
                                   "mm")  # fmt: skip
    thumb_skin_slide_sd_mm: float = _opt(2.0, "Thumb skin slide", "extra uncertainty of a thumb joint marker along "
                                         "its arc, where the calibration found the thumb misfitting", "mm")  # fmt: skip
    finger_shift_sd_mm: float = _opt(1.0, "Finger shift", "how far a finger's PIP, DIP and nail markers may shift "
                                     "together along it from where its fixed MCP centre puts them", "mm")  # fmt: skip
    knuckle_sd_mm: float = _opt(1.8, "Knuckle marker noise", "how far a finger's MCP (knuckle) marker may stray "
                                "from the model: the skin over the knuckle slides (per axis), where the calibration "
                                "found the finger misfitting", "mm")  # fmt: skip
    coupling: bool = _opt(True, "DIP-PIP coupling", "while a fingertip marker is hidden, tie DIP to PIP "
                          "(thumb IP to MCP) as this trial's visible frames show", flag="--no-coupling")  # fmt: skip
    coupling_memory_s: float = _opt(2.0, "Coupling memory", "time constant of the learned DIP-PIP line", "s")
    coupling_min_sd_deg: float = _opt(2.0, "Coupling floor", "the least uncertainty of the learned line", "deg")
    gate: float = _opt(21.1, "Outlier gate", "squared Mahalanobis distance over which a marker sample is rejected "
                       "(0: never)")  # fmt: skip
    lost_after_frames: int = _opt(1, "Lost after", "a digit whose markers fail the gate this many frames running is "
                                  "re-solved (0: never)", "frames")  # fmt: skip
    adaptive_noise: bool = _opt(True, "Adaptive motion noise", "a digit whose markers' innovations run over twice "
                                "their usual level gets a faster motion model (up to 4x) until they settle",
                                flag="--no-adaptive-noise")  # fmt: skip
    misfit_after_frames: int = _opt(3, "Misfit after", "a digit whose markers sit far from the model (3x its "
                                    "calibrated residual and 3 mm more) this many frames running is re-solved "
                                    "(0: never)", "frames")  # fmt: skip
    joint_limits: bool = _opt(True, "Physiological limits", "keep joint angles within physiological ranges",
                              flag="--no-limits", basic=True)  # fmt: skip
    reinit_after_s: float = _opt(0.25, "Re-solve after", "a chain hidden this long is re-solved when it returns", "s")
    sd_calibration: bool = _opt(True, "Calibrated SDs", "report each angle's SD calibrated per joint group "
                                "(core/tracking/uncertainty.py), not the filter's own", flag="--raw-sd")  # fmt: skip
    root_translation_velocity_sd: float = _opt(150.0, "Forearm speed", "random walk: forearm translation", "mm/s")
    root_rotation_velocity_sd: float = _opt(90.0, "Forearm turning", "random walk: forearm rotation", "deg/s")
    wrist_velocity_sd: float = _opt(120.0, "Wrist speed", "random walk: wrist angles", "deg/s")
    finger_velocity_sd: float = _opt(250.0, "Finger speed", "random walk: finger angles", "deg/s")
    thumb_velocity_sd: float = _opt(250.0, "Thumb speed", "random walk: thumb angles", "deg/s")
    root_translation_accel_sd: float = _opt(3000.0, "Forearm acceleration", "constant velocity: forearm", "mm/s^2")
    root_rotation_accel_sd: float = _opt(1500.0, "Forearm angular acceleration", "constant velocity", "deg/s^2")
    wrist_accel_sd: float = _opt(2500.0, "Wrist acceleration", "constant velocity: wrist angles", "deg/s^2")
    finger_accel_sd: float = _opt(600.0, "Finger acceleration", "constant velocity: finger angles", "deg/s^2")
    thumb_accel_sd: float = _opt(600.0, "Thumb acceleration", "constant velocity: thumb angles", "deg/s^2")

    def __post_init__(self) -> None:
        for name, allowed in (("scheme", SCHEMES), ("process", PROCESS_MODELS), ("missing", MISSING_MODES)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, not {getattr(self, name)!r}")
        for name, value in asdict(self).items():
            if isinstance(value, (float, int)) and not isinstance(value, bool) and (value < 0 or value != value):
                raise ValueError(f"{name} must be a non-negative number, not {value!r}")
        if self.marker_sd_mm <= 0:
            raise ValueError("marker_sd_mm must be positive")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> TrackerOptions:
        """From a saved dict; unknown keys (an older or newer version's) are ignored, bad values raise ValueError."""
        known = {s.name: s for s in option_specs()}
        values = {}
        for k, v in (d or {}).items():
            if k in known:
                values[k] = known[k].parse(v)
        return cls(**values)


@dataclass(frozen=True)
class OptionSpec:
    """One setting as the command line and the app show it."""

    name: str
    kind: type
    default: Any
    label: str
    help: str
    unit: str
    flag: str
    choices: tuple
    basic: bool

    def parse(self, value: Any) -> Any:
        if self.kind is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{self.name} must be true or false, not {value!r}")
            return value
        if self.choices:
            return str(value)
        try:
            return self.kind(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} must be a number, not {value!r}") from None

    @property
    def text(self) -> str:
        """Help with the unit and the default, for a tooltip or ``--help``."""
        unit = f" ({self.unit})" if self.unit else ""
        shown = (
            ("on" if self.default else "off")
            if self.kind is bool
            else f"{self.default:g}"
            if not self.choices
            else self.default
        )
        return f"{self.help}{unit}; default {shown}"


_KINDS = {"str": str, "float": float, "int": int, "bool": bool}


def option_specs() -> list[OptionSpec]:
    """Every field of :class:`TrackerOptions` with its unit, help and flag, in declaration order."""
    out = []
    for f in fields(TrackerOptions):
        kind = _KINDS[f.type if isinstance(f.type, str) else f.type.__name__]
        m = f.metadata
        flag = m["flag"] or "--" + f.name.replace("_", "-")
        default = f.default if f.default is not MISSING else None
        out.append(OptionSpec(f.name, kind, default, m["label"], m["help"], m["unit"], flag, m["choices"], m["basic"]))
    return out


def add_option_flags(parser) -> None:
    """Add a flag for every option to an ``argparse`` parser (bools that default on get ``--no-...``)."""
    group = parser.add_argument_group("tracker options (defaults as in core/tracking/options.py)")
    for s in option_specs():
        if s.kind is bool:
            what = f"turn off: {s.help} (on by default)" if s.default else f"{s.help} (off by default)"
            group.add_argument(s.flag, dest=s.name, action="store_false" if s.default else "store_true", help=what)
        else:
            metavar = None if s.choices else (s.unit or "X")
            group.add_argument(
                s.flag,
                dest=s.name,
                type=s.kind,
                choices=s.choices or None,
                default=s.default,
                help=s.text,
                metavar=metavar,
            )
    parser.set_defaults(**{s.name: s.default for s in option_specs() if s.kind is bool})


def options_from_args(args) -> TrackerOptions:
    """The :class:`TrackerOptions` that parsed flags of :func:`add_option_flags` describe."""
    return TrackerOptions(**{s.name: getattr(args, s.name) for s in option_specs()})


def option_argv(opts: TrackerOptions) -> list[str]:
    """The flags that make ``handtrack track``/``live`` run with ``opts`` (only what differs from the default)."""
    argv: list[str] = []
    for s in option_specs():
        value = getattr(opts, s.name)
        if value == s.default:
            continue
        argv += [s.flag] if s.kind is bool else [s.flag, repr(value) if s.kind is float else str(value)]
    return argv


def scaled_speeds(opts: TrackerOptions, factor: float) -> TrackerOptions:
    """Every velocity and acceleration SD times ``factor`` (the basic panel's "movement speed")."""
    names = [s.name for s in option_specs() if s.name.endswith(("_velocity_sd", "_accel_sd"))]
    return replace(opts, **{n: getattr(opts, n) * factor for n in names})
