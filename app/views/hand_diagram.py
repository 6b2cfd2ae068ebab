"""Where each caliper measurement is taken: a dorsal view of the hand with every point numbered in the order
the form asks for it, and a side view of a finger with the caliper's jaws across a joint. The point of the
field being edited is highlighted on both."""

from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QFont, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget

from handtrack.model.layout import DIGITS, digit_marker_labels

ORDER: tuple[str, ...] = tuple(lab for d in DIGITS for lab in digit_marker_labels(d))  # the form's order

# a right hand seen from the back, fingers up (unit: 1/100 of the dorsal panel's height); thumb to the left
_BASES = {"T": (33, 78), "I": (40, 45), "M": (50, 43), "R": (60, 45), "L": (69, 50)}
_DIRS = {"T": (-0.72, -0.69), "I": (-0.12, -1.0), "M": (0.0, -1.0), "R": (0.12, -1.0), "L": (0.25, -1.0)}
_SEGMENTS = {"T": (0, 13, 10, 8), "I": (0, 14, 8, 6), "M": (0, 16, 9, 6), "R": (0, 15, 8.5, 6), "L": (0, 11, 7, 5.5)}


def diagram_points() -> dict[str, tuple[float, float]]:
    """Dorsal-view position of every thickness label (units of 1/100 of the panel height)."""
    pts = {}
    for d in DIGITS:
        x, y = _BASES[d]
        dx, dy = _DIRS[d]
        norm = (dx * dx + dy * dy) ** 0.5
        dx, dy = dx / norm, dy / norm
        along = 0.0
        for lab, seg in zip(digit_marker_labels(d), _SEGMENTS[d]):
            along += seg
            pts[lab] = (x + dx * along, y + dy * along)
    return pts


class HandDiagramWidget(QWidget):
    """Call :meth:`highlight` with the label being edited (None: none)."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.current: str | None = None
        self.points = diagram_points()
        self.setMinimumSize(520, 300)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)
        self.setToolTip("Numbers: the order of the form. Measure each joint dorsal to palmar with the caliper.")

    def highlight(self, label: str | None) -> None:
        self.current = label if label in ORDER else None
        self.update()

    def number(self, label: str) -> int:
        return ORDER.index(label) + 1

    def paintEvent(self, _event) -> None:  # noqa: N802 (Qt API)
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        p.fillRect(self.rect(), QColor("#fafafa"))
        h = self.height()
        self._dorsal(p, QRectF(0, 0, min(self.width() * 0.6, h * 1.05), h))
        self._side(p, QRectF(min(self.width() * 0.6, h * 1.05), 0, self.width() - min(self.width() * 0.6, h * 1.05), h))
        p.end()

    def _dorsal(self, p: QPainter, r: QRectF) -> None:
        s = r.height() / 100.0

        def at(x: float, y: float) -> QPointF:
            return QPointF(r.left() + x * s, r.top() + y * s)

        p.setPen(QPen(QColor("#444"), 1))
        p.setFont(QFont("Sans", 9, QFont.Weight.Bold))
        p.drawText(at(3, 6), "Back of the hand (right)")
        palm = QPainterPath(at(36, 92))
        for x, y in ((35, 60), (38, 46), (72, 49), (72, 70), (66, 92)):
            palm.lineTo(at(x, y))
        palm.closeSubpath()
        p.setBrush(QColor("#f3d9c9"))
        p.drawPath(palm)
        for d in DIGITS:
            chain = [at(*_BASES[d])] + [at(*self.points[lab]) for lab in digit_marker_labels(d)]
            p.setPen(QPen(QColor("#e2b8a1"), 5.5 * s, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap))
            for a, b in zip(chain, chain[1:]):
                p.drawLine(a, b)
        p.setFont(QFont("Sans", max(7, int(2.6 * s))))
        for lab in ORDER:
            c = at(*self.points[lab])
            on = lab == self.current
            radius = (3.4 if on else 2.4) * s
            p.setPen(QPen(QColor("#b71c1c" if on else "#555"), 2 if on else 1))
            p.setBrush(QColor("#ffeb3b" if on else "#ffffff"))
            p.drawEllipse(c, radius, radius)
            p.drawText(QRectF(c.x() - radius, c.y() - radius, 2 * radius, 2 * radius), Qt.AlignmentFlag.AlignCenter,
                       str(self.number(lab)))  # fmt: skip

    def _side(self, p: QPainter, r: QRectF) -> None:
        """A finger from the radial side with the caliper across the highlighted joint (dorsal up)."""
        s = min(r.width() / 100.0, r.height() / 100.0)
        x0, y0 = r.left() + 5 * s, r.top() + 50 * s

        def at(x: float, y: float) -> QPointF:
            return QPointF(x0 + x * s, y0 + y * s)

        p.setPen(QPen(QColor("#444"), 1))
        p.setFont(QFont("Sans", 9, QFont.Weight.Bold))
        p.drawText(QPointF(r.left() + 5 * s, r.top() + 12 * s), "From the side: dorsal to palmar")
        joints = {"MCP": 10.0, "PIP": 42.0, "DIP": 64.0, "TIP": 82.0}
        thick = {"MCP": 21.0, "PIP": 17.0, "DIP": 14.0, "TIP": 12.0}
        finger = QPainterPath(at(0, -thick["MCP"] / 2))
        for j in ("PIP", "DIP", "TIP"):
            finger.lineTo(at(joints[j], -thick[j] / 2))
        finger.quadTo(at(92, 0), at(joints["TIP"], thick["TIP"] / 2))
        for j in ("DIP", "PIP", "MCP"):
            finger.lineTo(at(joints[j], thick[j] / 2))
        finger.lineTo(at(0, thick["MCP"] / 2))
        finger.closeSubpath()
        p.setBrush(QColor("#f3d9c9"))
        p.drawPath(finger)
        p.setFont(QFont("Sans", 8))
        p.drawText(at(0, -thick["MCP"] / 2 - 4), "dorsal (markers)")
        p.drawText(at(0, thick["MCP"] / 2 + 9), "palmar")
        joint = (self.current or "I_PIP").split("_")[1]
        joint = {"TM": "MCP", "IP": "DIP"}.get(joint, joint)
        x, t = joints[joint], thick[joint]
        p.setPen(QPen(QColor("#1565c0"), 2))
        p.setBrush(Qt.BrushStyle.NoBrush)
        for sign in (-1, 1):  # the caliper's jaws touch the dorsal and the palmar skin over the joint
            p.drawLine(at(x - 6, sign * (t / 2 + 1.5)), at(x + 6, sign * (t / 2 + 1.5)))
        p.drawLine(at(x + 6, -(t / 2 + 1.5)), at(x + 6, t / 2 + 1.5))
        p.setPen(QPen(QColor("#1565c0"), 1))
        text = f"{self.number(self.current)}: {self.current}" if self.current else "the joint being measured"
        p.drawText(at(x - 10, t / 2 + 20), text)
