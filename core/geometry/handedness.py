"""Calibration errors and the hand check shared by calibration and tracking (no SciPy: tracking imports it)."""

from __future__ import annotations

import numpy as np

from handtrack.model.layout import DIGIT_MARKER_LABELS, FINGERS

DIGIT_INDEX = {lab: i for i, lab in enumerate(DIGIT_MARKER_LABELS)}


class CalibrationError(ValueError):
    """The trial(s) cannot give a model; the message says what is wrong and what to do."""


def check_handedness(can: np.ndarray, hand: str) -> None:
    """Fingers flex palmar: in canonical coordinates their tips go to -z of their MCP markers.

    ``can`` holds the 20 digit markers (T, 20, 3). The bracelet labels (or, for other forearm
    markers, the index and little-finger labels) fix radial and ulnar for either hand, so a wrong
    ``hand`` shows up as the dorsal and palmar sides swapped: flexed fingertips on the dorsal side.
    """
    rel = np.concatenate([can[:, DIGIT_INDEX[f"{d}_TIP"], 2] - can[:, DIGIT_INDEX[f"{d}_MCP"], 2] for d in FINGERS])
    rel = rel[np.isfinite(rel)]
    if len(rel) == 0:
        raise CalibrationError("no frame shows a fingertip and its MCP marker together")
    lo, hi = np.percentile(rel, [5, 95])
    if -lo < hi:
        other = "left" if hand == "right" else "right"
        raise CalibrationError(
            f"the markers look like a {other} hand, but the subject file says {hand}: "
            "correct 'hand' in the subject file, or check the bracelet labels WR1-WR4 (or the index/little labels)"
        )
