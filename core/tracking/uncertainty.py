"""From the filter's covariance to an SD that means what it says: calibrated per joint group.

The EKF's covariance is only as honest as its noise model. Two things it leaves out or overstates:
the calibration's own error of the geometry (an MCP centre a millimetre off biases the MCP flexion
for the whole trial, and no measurement noise model covers a constant bias), and the skin-slide
noise, which is set wide on purpose so that a hidden tip does not pin the last joint on sub-mm
slides (so the PIP/DIP SD is larger than their actual error). Reported per joint group ``g``:

    sd = sqrt((k_g * sd_filter)^2 + c_g^2)

``c_g`` (deg) stands for the calibration error, constant over a trial; ``k_g`` rescales the
filter's own part. Both are fitted, forward and smoothed apart, on a *training* population of
simulated subjects (``benchmarks/fit_uncertainty.py``: seeds 100-119, both hands) so that the true
angle lies within +-1.96 SD on 95 % of all frames and of the frames the digit has a marker hidden;
the acceptance figures are measured on other subjects (``benchmarks/eval_population.py``: seeds
0-19). Joints outside these groups keep the filter's SD (k = 1, c = 0).
"""

from __future__ import annotations

import numba
import numpy as np

from handtrack.model.layout import N_STATES, STATE_INDEX

GROUPS: dict[str, tuple[str, ...]] = {
    "finger MCP": tuple(f"{d}_MCP_flex" for d in "IMRL"),
    "finger PIP": tuple(f"{d}_PIP_flex" for d in "IMRL"),
    "finger DIP": tuple(f"{d}_DIP_flex" for d in "IMRL"),
    "thumb MCP": ("T_MCP_flex",),
    "thumb IP": ("T_IP_flex",),
}

# (k, c_deg) per scheme, pass and group: printed by benchmarks/fit_uncertainty.py [--scheme cascade], fitted on
# seeds 100-119, both hands, pinch and grasp (40 subject-hands). The two filters' raw SDs differ: the full filter's
# cover 99.7-100 % in every group; the cascade's 95 % for MCP (whose error there is mostly a per-trial bias) and
# 99.6-99.9 % for the others (before the calibration fitted the markers' offsets across the digit, the cascade's MCP
# was 80 %, c 1.5 deg), so each scheme has its own factors.
CALIBRATION: dict[str, dict[str, dict[str, tuple[float, float]]]] = {
    "full": {
        "forward": {
            "finger MCP": (0.45, 0.3),
            "finger PIP": (0.5, 0.4),
            "finger DIP": (0.5, 0.7),
            "thumb MCP": (0.55, 0.2),
            "thumb IP": (0.55, 0.6),
        },
        "smoothed": {
            "finger MCP": (0.55, 0.0),
            "finger PIP": (0.5, 0.1),
            "finger DIP": (0.45, 0.7),
            "thumb MCP": (0.55, 0.0),
            "thumb IP": (0.6, 0.3),
        },
    },
    "cascade": {
        "forward": {
            "finger MCP": (0.5, 0.6),
            "finger PIP": (0.6, 0.0),
            "finger DIP": (0.55, 0.7),
            "thumb MCP": (0.6, 0.2),
            "thumb IP": (0.65, 0.1),
        },
        "smoothed": {
            "finger MCP": (0.55, 0.5),
            "finger PIP": (0.55, 0.0),
            "finger DIP": (0.55, 0.6),
            "thumb MCP": (0.55, 0.3),
            "thumb IP": (0.65, 0.2),
        },
    },
}


def _factors(scheme: str, smoothed: bool) -> tuple[np.ndarray, np.ndarray]:
    k = np.ones(N_STATES)
    c = np.zeros(N_STATES)
    for g, (kg, cg) in CALIBRATION[scheme]["smoothed" if smoothed else "forward"].items():
        for name in GROUPS[g]:
            k[STATE_INDEX[name]] = kg
            c[STATE_INDEX[name]] = np.radians(cg)
    return k, c


_FACTORS = {(scheme, smoothed): _factors(scheme, smoothed) for scheme in CALIBRATION for smoothed in (False, True)}


def calibrated_sd(sd_rad: np.ndarray, *, scheme: str, smoothed: bool = False) -> np.ndarray:
    """The reported SD (same shape, mm and rad) from the filter's or the smoother's (``sd_rad``: (..., 29)) of a
    ``scheme`` (TrackerOptions.scheme, whose default is stated there only)."""
    k, c = _FACTORS[scheme, smoothed]
    return np.sqrt((k * sd_rad) ** 2 + c**2)


def factors(*, scheme: str, smoothed: bool = False, calibrated: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(k, c in internal units) per state for a ``scheme``; the identity when not ``calibrated``."""
    if not calibrated:
        return np.ones(N_STATES), np.zeros(N_STATES)
    return _FACTORS[scheme, smoothed]


@numba.njit(cache=True, nogil=True)
def sd_from_covariance(p3, sd_filter, sd_row, k, c, degrees_from, out) -> None:
    """``out`` (29,) = sqrt((k sqrt(P_ii))^2 + c^2) per state from the filters' covariances; states from
    ``degrees_from`` on are converted to degrees (the CSVs' units; a value past the end converts none)."""
    for s in range(out.shape[0]):
        v = p3[sd_filter[s], sd_row[s], sd_row[s]]
        x = np.sqrt(k[s] * k[s] * v + c[s] * c[s])
        out[s] = x * 57.29577951308232 if s >= degrees_from else x
