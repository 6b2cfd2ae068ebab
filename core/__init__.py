"""HandTrack core: a plain numerical library for whole-hand kinematics.

Never imports Qt, VTK or pyqtgraph (enforced by ``tests/core/test_no_gui_imports.py``).
"""

from __future__ import annotations

__version__ = "0.1.0"
