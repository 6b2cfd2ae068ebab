"""HandTrack: whole-hand kinematics from 24 surface markers with an extended Kalman filter.

A plain numerical library (never Qt, VTK or pyqtgraph: ``tests/core/test_no_gui_imports.py``).
The names below are the public API; everything else is reachable through the subpackages
(``handtrack.io``, ``handtrack.model``, ``handtrack.calibration``, ``handtrack.tracking``, ...)::

    import handtrack as ht

    subject = ht.load_subject("sample_data/subject.json")  # caliper thicknesses, hand
    calibration = ht.read_trial("sample_data/calibration.c3d").select()  # the 24 protocol markers
    model = ht.calibrate(subject, [calibration]).model
    result = ht.track(model, ht.read_trial("sample_data/pinch.c3d").select())
    angles_deg = np.degrees(result.states[:, 6:29])  # (frames, 23) joint angles; [:, 29]: the palm arch, if any
"""

from __future__ import annotations

__version__ = "0.1.0"

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.subject import Subject
from handtrack.io import MarkerData, TrialFormatError, read_trial, write_trial
from handtrack.model.params import HandModel
from handtrack.tracking.api import TrackingResult, track
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.tracker import Tracker


def load_model(path) -> HandModel:
    """A calibrated hand model from its JSON file (what ``handtrack calibrate`` writes)."""
    return HandModel.load(path)


def load_subject(path) -> Subject:
    """A subject file: hand, caliper thicknesses (mm)."""
    return Subject.load(path)


__all__ = [
    "HandModel",
    "MarkerData",
    "Subject",
    "Tracker",
    "TrackerOptions",
    "TrackingResult",
    "TrialFormatError",
    "calibrate",
    "load_model",
    "load_subject",
    "read_trial",
    "track",
    "write_trial",
]
