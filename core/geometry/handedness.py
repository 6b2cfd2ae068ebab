"""Calibration errors and the hand check shared by calibration and tracking (no SciPy: tracking imports it)."""

from __future__ import annotations

import numpy as np

from handtrack.model.layout import DIGIT_MARKER_LABELS, FINGERS

DIGIT_INDEX = {lab: i for i, lab in enumerate(DIGIT_MARKER_LABELS)}


class CalibrationError(ValueError):
    """The trial(s) cannot give a model; the message says what is wrong and what to do."""


PROTOCOL_ENDS = [(DIGIT_INDEX[f"{d}_MCP"], DIGIT_INDEX[f"{d}_TIP"]) for d in FINGERS]


def check_handedness(can: np.ndarray, hand: str, ends: list[tuple[int, int]] | None = None) -> None:
    """Fingers flex palmar: in canonical coordinates their tips go to -z of their MCP markers.

    ``can`` holds the digit markers (T, 20, 3 for the protocol); ``ends`` each finger's most proximal
    and most distal marker in it (default: the protocol's MCP and TIP). The bracelet labels (or, for other forearm
    markers, the index and little-finger labels) fix radial and ulnar for either hand, so a wrong
    ``hand`` shows up as the dorsal and palmar sides swapped: flexed fingertips on the dorsal side.
    """
    rel = np.concatenate([can[:, tip, 2] - can[:, base, 2] for base, tip in (ends or PROTOCOL_ENDS)])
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
