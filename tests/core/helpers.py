"""Small simulated inputs for tests (only what a test needs, generated in well under a second)."""

from __future__ import annotations

import numpy as np

from handtrack.calibration.subject import Subject
from handtrack.io.markerdata import MarkerData
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import MARKER_LABELS
from handtrack.simulate.session import subject_of
from handtrack.simulate.subject import make_subject
from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe


def calibration_case(
    seed: int,
    hand: str = "right",
    freeze: tuple[int, ...] = (),
    duration_s: float = 30.0,
    noise_mm: float = 0.4,
    occlusion: float = 0.03,
    hold: dict[int, float] | None = None,
):
    """(subject, trial, true model, true states) for a simulated calibration trial.

    ``freeze`` lists state indices held at their first value (a joint that does not move); ``hold`` maps state
    indices to a value (rad) they are held at.
    """
    model = make_subject(seed, hand)
    kin = HandKinematics(model)
    rng = np.random.default_rng(seed + 77)
    q = calibration_trajectory(rng, duration_s)
    for i in freeze:
        q[:, i] = q[0, i]
    for i, value in (hold or {}).items():
        q[:, i] = value
    obs, _ = observe(kin, q, rng, noise_mm=noise_mm, occlusion=occlusion)
    subject: Subject = subject_of(model)
    return subject, MarkerData(MARKER_LABELS, RATE_HZ, obs, f"sim{seed}"), model, q
