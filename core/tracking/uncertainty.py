"""From the filter's covariance to an SD that means what it says: calibrated per joint group.

The EKF's covariance is only as honest as its noise model. Two things it leaves out or overstates:
the calibration's own error of the geometry (an MCP centre a millimetre off biases the MCP flexion
for the whole trial, and no measurement noise model covers a constant bias), and the skin-slide
noise, which is set wide on purpose so that a hidden tip does not pin the last joint on sub-mm
slides (so the PIP/DIP SD is larger than their actual error). Reported per joint group ``g``:

    sd = sqrt((k_g * sd_filter)^2 + c_g^2)

``c_g`` (deg) stands for the calibration error, constant over a trial; ``k_g`` rescales the
filter's own part. A frame on which the joint's digit has a marker hidden gets a ``k_g'`` of its own
(the same ``c_g``: the calibration's bias does not change with the gap): while a fingertip is lost
the joint runs on the coupling and its error grows faster than the filter's covariance, more so in
the long gaps of real grasping (the thumb tip lost for 20-70 frames), and one ``k`` cannot cover both
(fitted for both the thumb IP covered 97.9 % of all frames and 92.2 % of its hidden ones). A frame on which two
or more of the digit's markers are hidden gets a third, ``k_g''``: with only its knuckle marker seen a finger
coasts through whatever it does meanwhile, and one ``k_g'`` fitted on all hidden frames (most of them one marker
short) covered 86-93 % of these for the PIP and the thumb IP on the evaluation population (seeds 0-9, even and
tips-first occlusions, random walk), the thumb IP 71 % with three hidden (42 frames). It covers these frames as a
group, not every gap: with the random walk a ring finger whose PIP, DIP and tip markers were hidden for 17 frames
of a 160 deg/s flexion (seed 28 right, pinch) read about 2 deg of SD on an MCP 12 deg off (the filter's own SD,
4.8 deg, was closer; the constant-velocity model, which keeps the finger's rate, follows it). The factors are fitted per scheme and motion
model, forward and smoothed apart, on a
*training* population of simulated subjects (``benchmarks/fit_uncertainty.py``: seeds 100-119,
both hands, each with evenly spread and with tips-first occlusions) so that the true angle lies
within +-1.96 SD on 95 % of the frames its digit is seen whole and of those it has a marker hidden;
the acceptance figures are measured on other subjects (``benchmarks/eval_population.py``: seeds
0-19). Joints outside these groups keep the filter's SD (k = 1, c = 0).

The training population's markers carry 0.4 mm of noise (SD per axis). A lab whose markers are noisier
gets errors that grow with it while the filter's covariance barely moves (its measurement noise is at least
``marker_sd_mm``, 0.6 mm): at 0.6 mm the same factors covered 80-82 % of the frames. The calibration's error
grows with it too (one subject's middle fingertip, 1.0 mm off on average at 0.4 mm of noise, 1.6 mm at 0.6). So
the whole SD is multiplied by :func:`noise_scale`, the calibration trial's own noise (``MarkerData.noise_sd_mm``,
stored in the model) over the training population's, never below 1: ``k``, ``k hidden``, ``k many`` and ``c`` alike.

The training population is captured at 120 Hz (``RATE_REF_HZ``). A slower camera sees each motion in fewer,
farther-apart samples: at 60 Hz the angle errors grew 1.2-1.35x and the reported SDs only 1.05-1.2x (much of
them is the constant ``c``), so the same factors covered 85.7-93.1 % of the frames. Below the reference rate the
whole SD is also multiplied by :func:`rate_scale`, ``(RATE_REF_HZ / rate) ** p`` per group, ``p`` fitted on the training population tracked at half its rate
(``benchmarks/fit_uncertainty.py 20 --rate-step 2``); at or above the reference it is 1 (never narrowed: the
real Qualisys trials, at 150 Hz, are no quieter for it).

The training population's markers sit fixed on their segments. A real hand's skin slides over its joints: the
real Qualisys markers, whose exports carry 0.005 mm of noise, miss their own calibrated model by 0.3-0.8 mm RMS
(calibration residual, median by joint). On simulated hands whose markers slide that much
(``core.simulate.population.soft_tissue_shift``) the angle errors grew 2-4x and the filter's covariance did not:
the same factors covered 41-77 % of the frames (training population, slide 1). The residual shows it where noise
does not explain it: each digit's SD is also multiplied by :func:`misfit_scale`, ``1 + gain * misfit``, the
misfit (``params.misfit_mm``) being the digit's calibration residual beyond what the trial's noise leaves on the
training population, the gain fitted per group on it with the skin sliding (``MISFIT_GAIN_PER_MM``). A hand
whose markers stay put reads about 0 and keeps its SDs.
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.model.layout import ARCH_STATE, DIGITS, N_STATES, STATE_INDEX, STATE_NAMES
from handtrack.model.params import NOISE_KEY, NOISE_REF_MM, RATE_REF_HZ, misfit_mm

GROUPS: dict[str, tuple[str, ...]] = {
    "finger MCP": tuple(f"{d}_MCP_flex" for d in "IMRL"),
    "finger PIP": tuple(f"{d}_PIP_flex" for d in "IMRL"),
    "finger DIP": tuple(f"{d}_DIP_flex" for d in "IMRL"),
    "thumb MCP": ("T_MCP_flex",),
    "thumb IP": ("T_IP_flex",),
}

# (k, c_deg, k_hidden, k_many) per scheme, motion model (TrackerOptions.process), pass and group: printed by
# benchmarks/fit_uncertainty.py 20 --occlusions both [--scheme cascade] [--process constant_velocity], fitted on
# seeds 100-119, both hands, each with even and with tips-first occlusions (80 simulated sessions), pinch and grasp,
# with the fingers' skin slide off (TrackerOptions). Each motion model has its own: the filters' raw SDs differ with
# it. The constant-velocity tables (finger and thumb accelerations 600 deg/s^2) were fitted when those accelerations
# were set; before, that model was reported with the random walk's factors, fitted for another filter. Their
# smoothed k_hidden and k_many are wider than the forward pass's (0.85-1.45 against 0.6-1.15 for the DIP and thumb
# IP): over a gap the smoother's covariance narrows more than its error does. The cascade's raw SDs cover its finger
# MCP 84-86 % there (the full filter's 100 %), whose error is mostly a per-trial bias.
# The random walk's: the cascade's were refitted with the knuckle marker's own noise (knuckle_sd_mm 1.8), which left
# the full filter's within target (92.0-97.7 %) but took the cascade's finger MCP to 84 %: its errors grew there,
# its SDs did not (the cascade fixes the wrist from the palm, index and middle markers alone, which may be why; not
# measured). Both refitted with k_many (two or more of the digit's markers hidden: 0.4 % of the finger frames, 0.7 %
# of the thumb's): the cascade's (k, c, k_hidden) came out as they were; the full filter's, last fitted before the
# knuckle marker's own noise, moved (forward finger MCP k_hidden 0.4 -> 0.35, PIP (0.45, 0.5) -> (0.5, 0.3), thumb
# MCP c 0.1 -> 0; smoothed finger MCP (0.55, 0.0, 0.55) -> (0.3, 0.3, 0.35), PIP (0.35, 0.5, 0.4) -> (0.4, 0.4,
# 0.45)); their RATE_EXPONENT and MISFIT_GAIN_PER_MM below were fitted with the table before that.
CALIBRATION: dict[str, dict[str, dict[str, dict[str, tuple[float, float, float, float]]]]] = {
    "full": {
        "constant_velocity": {
            "forward": {
                "finger MCP": (0.4, 0.3, 0.45, 0.55),
                "finger PIP": (0.55, 0.3, 0.55, 0.75),
                "finger DIP": (0.4, 0.9, 0.6, 1.05),
                "thumb MCP": (0.6, 0.0, 0.6, 0.85),
                "thumb IP": (0.55, 0.4, 0.95, 1.15),
            },
            "smoothed": {
                "finger MCP": (0.5, 0.1, 0.5, 0.65),
                "finger PIP": (0.45, 0.3, 0.5, 0.8),
                "finger DIP": (0.55, 0.2, 0.85, 1.4),
                "thumb MCP": (0.45, 0.3, 0.55, 1.0),
                "thumb IP": (0.5, 0.3, 1.0, 1.45),
            },
        },
        "random_walk": {  # refitted with the knuckle's noise and the thumb's slide by their misfit (filters.py)
            "forward": {
                "finger MCP": (0.3, 0.4, 0.35, 0.45),
                "finger PIP": (0.4, 0.6, 0.45, 0.6),
                "finger DIP": (0.5, 0.4, 0.65, 0.9),
                "thumb MCP": (0.45, 0.5, 0.5, 0.7),
                "thumb IP": (0.4, 0.7, 0.7, 0.95),
            },
            "smoothed": {
                "finger MCP": (0.55, 0.0, 0.55, 0.55),
                "finger PIP": (0.45, 0.3, 0.45, 0.55),
                "finger DIP": (0.35, 0.6, 0.5, 0.8),
                "thumb MCP": (0.35, 0.5, 0.4, 0.55),
                "thumb IP": (0.5, 0.0, 0.65, 0.75),
            },
        },
    },
    "cascade": {
        "constant_velocity": {
            "forward": {
                "finger MCP": (0.3, 1.0, 0.4, 0.6),
                "finger PIP": (0.35, 1.0, 0.5, 0.8),
                "finger DIP": (0.6, 0.3, 0.85, 1.25),
                "thumb MCP": (0.4, 0.7, 0.5, 0.9),
                "thumb IP": (0.25, 1.0, 0.8, 1.1),
            },
            "smoothed": {
                "finger MCP": (0.6, 0.5, 0.6, 0.7),
                "finger PIP": (0.65, 0.2, 0.7, 0.95),
                "finger DIP": (0.6, 0.0, 0.95, 1.4),
                "thumb MCP": (0.4, 0.4, 0.55, 1.1),
                "thumb IP": (0.6, 0.0, 1.05, 1.55),
            },
        },
        "random_walk": {
            "forward": {
                "finger MCP": (0.45, 0.8, 0.45, 0.5),
                "finger PIP": (0.5, 0.6, 0.55, 0.85),
                "finger DIP": (0.4, 0.8, 0.6, 0.95),
                "thumb MCP": (0.25, 0.8, 0.4, 0.65),
                "thumb IP": (0.3, 0.9, 0.7, 0.95),
            },
            "smoothed": {
                "finger MCP": (0.5, 0.6, 0.45, 0.45),
                "finger PIP": (0.25, 0.7, 0.4, 0.55),
                "finger DIP": (0.5, 0.1, 0.65, 0.95),
                "thumb MCP": (0.45, 0.4, 0.5, 0.65),
                "thumb IP": (0.5, 0.2, 0.7, 0.9),
            },
        },
    },
}


# p of rate_scale per scheme, motion model, pass and group: printed by benchmarks/fit_uncertainty.py 20 --rate-step 2
# [--scheme cascade] [--process constant_velocity] (seeds 100-119, both hands, both occlusions, every 2nd frame:
# 60 Hz) with CALIBRATION above and the knuckle marker's own noise (0 where 60 Hz is covered already: the full
# filter's smoothed finger MCP, 97.2 % with the random walk, 95.2 % with constant velocity)
RATE_EXPONENT: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "full": {
        "constant_velocity": {
            "forward": {
                "finger MCP": 0.12,
                "finger PIP": 0.06,
                "finger DIP": 0.19,
                "thumb MCP": 0.04,
                "thumb IP": 0.07,
            },
            "smoothed": {
                "finger MCP": 0.0,
                "finger PIP": 0.12,
                "finger DIP": 0.04,
                "thumb MCP": 0.12,
                "thumb IP": 0.07,
            },
        },
        "random_walk": {
            "forward": {
                "finger MCP": 0.19,
                "finger PIP": 0.14,
                "finger DIP": 0.16,
                "thumb MCP": 0.12,
                "thumb IP": 0.27,
            },
            "smoothed": {"finger MCP": 0.0, "finger PIP": 0.25, "finger DIP": 0.3, "thumb MCP": 0.41, "thumb IP": 0.13},
        },
    },
    "cascade": {
        "constant_velocity": {
            "forward": {
                "finger MCP": 0.36,
                "finger PIP": 0.25,
                "finger DIP": 0.07,
                "thumb MCP": 0.19,
                "thumb IP": 0.25,
            },
            "smoothed": {"finger MCP": 0.35, "finger PIP": 0.08, "finger DIP": 0.01, "thumb MCP": 0.2, "thumb IP": 0.0},
        },
        "random_walk": {
            "forward": {
                "finger MCP": 0.38,
                "finger PIP": 0.22,
                "finger DIP": 0.26,
                "thumb MCP": 0.32,
                "thumb IP": 0.31,
            },
            "smoothed": {
                "finger MCP": 0.43,
                "finger PIP": 0.41,
                "finger DIP": 0.13,
                "thumb MCP": 0.24,
                "thumb IP": 0.15,
            },
        },
    },
}


# The SD's widening per mm of misfit (``misfit_scale``), per scheme, motion model, pass and group: on the training
# population (both hands) with its markers sliding on the skin (``core.simulate.population.soft_tissue_shift`` at 0,
# 0.5 and 1: misfit medians 0, 0.44, 0.91 mm), the smallest gain that covers 95 % at both sliding levels
# (``benchmarks/fit_misfit_gain.py 20 [--process constant_velocity]``, seeds 100-119; the cascade's ``10 --scheme
# cascade``, seeds 100-109; at 0 the gain hardly matters, the misfit reading 0-0.07 mm).
MISFIT_GAIN_PER_MM: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "full": {
        "constant_velocity": {
            "forward": {"finger MCP": 2.7, "finger PIP": 2.3, "finger DIP": 1.5, "thumb MCP": 2.3, "thumb IP": 1.1},
            "smoothed": {"finger MCP": 4.9, "finger PIP": 4.7, "finger DIP": 3.2, "thumb MCP": 5.3, "thumb IP": 2.5},
        },
        "random_walk": {  # refitted with the wrist's two axes (calibrate.wrist_phase; README); the others were not
            "forward": {"finger MCP": 1.9, "finger PIP": 2.0, "finger DIP": 1.8, "thumb MCP": 2.8, "thumb IP": 1.5},
            "smoothed": {"finger MCP": 2.6, "finger PIP": 2.8, "finger DIP": 2.8, "thumb MCP": 4.1, "thumb IP": 2.4},
        },
    },
    "cascade": {
        "constant_velocity": {
            "forward": {"finger MCP": 1.0, "finger PIP": 1.6, "finger DIP": 1.5, "thumb MCP": 2.7, "thumb IP": 1.2},
            "smoothed": {"finger MCP": 2.1, "finger PIP": 3.9, "finger DIP": 3.3, "thumb MCP": 5.5, "thumb IP": 2.6},
        },
        "random_walk": {
            "forward": {"finger MCP": 1.2, "finger PIP": 1.9, "finger DIP": 1.7, "thumb MCP": 2.8, "thumb IP": 1.3},
            "smoothed": {"finger MCP": 1.6, "finger PIP": 2.7, "finger DIP": 2.5, "thumb MCP": 3.8, "thumb IP": 1.9},
        },
    },
}


def rate_scale(rate_hz: float, *, scheme: str, process: str, smoothed: bool = False) -> np.ndarray:
    """(29,) per state: ``(RATE_REF_HZ / rate_hz) ** p`` of its group (``RATE_EXPONENT``) below the reference rate,
    1 at or above it and for the states outside the groups."""
    if not np.isfinite(rate_hz) or rate_hz <= 0 or rate_hz >= RATE_REF_HZ:
        return np.ones(N_STATES)
    return (RATE_REF_HZ / rate_hz) ** per_state(RATE_EXPONENT[scheme][process]["smoothed" if smoothed else "forward"])


def per_state(values: dict[str, float], outside: float = 0.0) -> np.ndarray:
    """(29,) each state's value of its joint group (``values``: group name -> value), ``outside`` for the states
    outside the groups."""
    out = np.full(N_STATES, outside)
    for g, v in values.items():
        for name in GROUPS[g]:
            out[STATE_INDEX[name]] = v
    return out


def sd_scale(model, rate_hz: float, *, scheme: str, process: str, smoothed: bool = False) -> np.ndarray:
    """(29,) what the calibrated SD is multiplied by for this model and capture rate: :func:`noise_scale` times
    :func:`rate_scale` times :func:`misfit_scale` (the ``noise`` of :func:`factors` and :func:`calibrated_sd`)."""
    return (
        noise_scale(model)
        * rate_scale(rate_hz, scheme=scheme, process=process, smoothed=smoothed)
        * misfit_scale(model, scheme=scheme, process=process, smoothed=smoothed)
    )


def misfit_scale(model, *, scheme: str, process: str, smoothed: bool = False) -> np.ndarray:
    """(29,) per state: ``1 + MISFIT_GAIN_PER_MM * misfit`` of its digit (:func:`misfit_mm`), per group, scheme,
    motion model and pass; 1 for the states outside the groups."""
    gain = per_state(MISFIT_GAIN_PER_MM[scheme][process]["smoothed" if smoothed else "forward"])  # 0 outside the groups
    return 1.0 + gain * misfit_mm(model)[np.maximum(STATE_DIGIT, 0)]


def noise_scale(model) -> float:
    """How much noisier the model's calibration trial was than the training population's (``NOISE_REF_MM``), at
    least 1; 1 for a model calibrated before the noise was stored. Not below 1: a quieter trial does not make the
    error smaller where it is the model's misfit and the skin's slide, which no noise figure sees (the real
    Qualisys exports read 0.005 mm, their markers sit 0.3-2.4 mm RMS from the model)."""
    meta = getattr(model, "meta", None)
    noise = meta.get(NOISE_KEY) if isinstance(meta, dict) else None
    if not isinstance(noise, (int, float)) or not np.isfinite(noise):
        return 1.0
    return max(1.0, float(noise) / NOISE_REF_MM)


def _factors(scheme: str, process: str, smoothed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(k, c, k hidden, k many) per state, internal units."""
    k, c, kh, km = np.ones(N_STATES), np.zeros(N_STATES), np.ones(N_STATES), np.ones(N_STATES)
    for g, (kg, cg, khg, kmg) in CALIBRATION[scheme][process]["smoothed" if smoothed else "forward"].items():
        for name in GROUPS[g]:
            i = STATE_INDEX[name]
            k[i], c[i], kh[i], km[i] = kg, np.radians(cg), khg, kmg
    return k, c, kh, km


_FACTORS = {
    (scheme, process, smoothed): _factors(scheme, process, smoothed)
    for scheme in CALIBRATION
    for process in CALIBRATION[scheme]
    for smoothed in (False, True)
}

# each state's digit (its index in DIGITS), -1 for the root, the wrist and the palm arch
STATE_DIGIT = np.array(
    [DIGITS.index(n[0]) if n[1] == "_" and n[0] in DIGITS and n != ARCH_STATE else -1 for n in STATE_NAMES]
)


def calibrated_sd(
    sd_rad: np.ndarray,
    *,
    scheme: str,
    process: str,
    smoothed: bool = False,
    hidden: np.ndarray | None = None,
    noise: float | np.ndarray = 1.0,
) -> np.ndarray:
    """The reported SD (same shape, mm and rad) from the filter's or the smoother's (``sd_rad``: (..., 29)) of a
    ``scheme`` and motion model (``process``: TrackerOptions.scheme and .process, whose defaults are stated there
    only). ``hidden`` (..., 5), per digit of
    DIGITS: how many of its markers are hidden on that frame (True counts as one; None: every digit seen).
    ``noise``: :func:`sd_scale` (or :func:`noise_scale`), a scalar or per state."""
    k, c, kh, km = (noise * f for f in _FACTORS[scheme, process, smoothed])
    if hidden is not None:
        n = np.take(np.asarray(hidden, np.int64), np.maximum(STATE_DIGIT, 0), axis=-1) * (STATE_DIGIT >= 0)
        k = np.where(n >= 2, km, np.where(n >= 1, kh, k))
    return np.sqrt((k * sd_rad) ** 2 + c**2)


def factors(
    *, scheme: str, process: str, smoothed: bool = False, calibrated: bool = True, noise: float | np.ndarray = 1.0
) -> tuple[np.ndarray, ...]:
    """(k, c in internal units, k hidden, k many) per state for a ``scheme`` and motion model (``process``), each
    times ``noise`` (:func:`sd_scale`, a scalar or per state); the identity when not ``calibrated``."""
    if not calibrated:
        return np.ones(N_STATES), np.zeros(N_STATES), np.ones(N_STATES), np.ones(N_STATES)
    return tuple(noise * f for f in _FACTORS[scheme, process, smoothed])


@numba.njit(cache=True, nogil=True)
def sd_from_covariance(p3, sd_filter, sd_row, k, c, kh, km, state_digit, digit_rows, valid, degrees_from, out) -> None:
    """``out`` (29,) = sqrt((k sqrt(P_ii))^2 + c^2) per state from the filters' covariances, with ``kh`` for ``k``
    where the state's digit (``state_digit``; rows ``digit_rows`` (D, K), -1 padded) has a marker not ``valid``
    this frame, ``km`` where it has two or more; states from ``degrees_from`` on are converted to degrees (the
    CSVs' units; a value past the end converts none)."""
    for s in range(out.shape[0]):
        v = p3[sd_filter[s], sd_row[s], sd_row[s]]
        ks = k[s]
        d = state_digit[s]
        if d >= 0:
            n = 0
            for j in range(digit_rows.shape[1]):
                r = digit_rows[d, j]
                if r >= 0 and not valid[r]:
                    n += 1
            if n >= 2:
                ks = km[s]
            elif n == 1:
                ks = kh[s]
        x = np.sqrt(ks * ks * v + c[s] * c[s])
        out[s] = x * 57.29577951308232 if s >= degrees_from else x
