"""Trial file IO: every reader returns a :class:`MarkerData`."""

from core.io.markerdata import MarkerData, TrialFormatError
from core.io.trial import read_trial, write_trial

__all__ = ["MarkerData", "TrialFormatError", "read_trial", "write_trial"]
