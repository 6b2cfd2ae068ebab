"""Trial file IO: every reader returns a :class:`MarkerData`."""

from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.trial import read_trial, write_trial

__all__ = ["MarkerData", "TrialFormatError", "read_trial", "write_trial"]
