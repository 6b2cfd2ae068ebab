"""Column and channel names of marker coordinates, as capture systems write them.

``R_TIP_X``, ``R_TIP.x``, ``R_TIP X``, ``R_TIP:X``, ``R_TIPx`` (Qualisys, Motive, Nexus, PhaseSpace
and LSL apps each use one of these) all name the x coordinate of marker ``R_TIP``.
"""

from __future__ import annotations

import re

_AXIS_NAME = re.compile(r"^(?P<marker>.+?)[ _.:\-]?(?P<axis>[XYZxyz])$")
FRAME_NAMES = ("frame", "frames", "frame#", "frame number", "frame_number")
TIME_NAMES = ("time", "time_s", "time (s)", "time(s)", "t", "seconds", "timestamp")


def split_axis(name: str) -> tuple[str, int] | None:
    """('R_TIP', 0) for 'R_TIP_X'; None when the name is not a marker coordinate."""
    m = _AXIS_NAME.match(name.strip())
    if m is None or not m.group("marker").strip():
        return None
    return m.group("marker").strip(), "xyz".index(m.group("axis").lower())
