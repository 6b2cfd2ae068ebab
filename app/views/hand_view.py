"""VTK 3-D view of a hand: segments as shaded tubes and joints as spheres sized to the subject, the digit
planes as translucent ribbons from the joint centres to the markers, markers coloured by how far the model
puts them from where they were measured, labels on a toggle, and dorsal / radial / palmar camera presets.

:class:`HandViewWidget` is the render window; :class:`HandViewPanel` adds the presets and the label toggle.
"""

from __future__ import annotations

import numpy as np
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (text for the marker labels)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL backend)
from PySide6.QtWidgets import QCheckBox, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonCore import vtkLookupTable, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersCore import vtkGlyph3D, vtkTubeFilter
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkBillboardTextActor3D, vtkPolyDataMapper, vtkRenderer

from handtrack.model.layout import DIGITS, POSITION_POINTS

CHAINS = [
    [0]
    + [
        POSITION_POINTS.index(f"{d}_{j}")
        for j in (("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip"))
    ]
    for d in DIGITS
]
# with the palm arch the model's points are 23: the 4th and 5th CMC centres follow, and the ring and little
# fingers' chains run wrist - CMC - MCP (the metacarpal that folds)
ARCH_CHAINS = [
    c if d not in "RL" else [0, len(POSITION_POINTS) + "RL".index(d)] + c[1:] for d, c in zip(DIGITS, CHAINS)
]
FIT_RANGE_MM = (0.0, 4.0)  # marker colour: green at 0 mm from the model, amber at 2, red from 4
PRESETS = ("dorsal", "radial", "palmar")


def _polydata(points: np.ndarray, scalars: np.ndarray | None = None) -> vtkPolyData:
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(np.nan_to_num(points), dtype=np.float64), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(pts)
    if scalars is not None:
        arr = numpy_to_vtk(np.ascontiguousarray(scalars, dtype=np.float64), deep=True)
        arr.SetName("s")
        poly.GetPointData().SetScalars(arr)
    return poly


def joint_radii(model) -> np.ndarray:
    """(21,) the segment's radius at each point of the positions CSV: half the caliper thickness there (mm)."""
    out = np.full(len(POSITION_POINTS), 8.0)  # the wrist
    for k, name in enumerate(POSITION_POINTS[1:], start=1):
        d, j = name.split("_")
        label = f"{d}_TIP" if j == "tip" else f"{d}_{j}"
        out[k] = 0.5 * float(model.thickness_mm.get(label, 14.0))
    return out


class HandViewWidget(QVTKRenderWindowInteractor):
    """Call :meth:`show_frame` with markers (M, 3), model points (21, 3) and, optionally, the model's
    predicted markers (M, 3) (NaN allowed) to colour each marker by its fit error."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.renderer = vtkRenderer()
        self.renderer.SetBackground(0.97, 0.97, 0.98)
        self.GetRenderWindow().AddRenderer(self.renderer)
        self.GetRenderWindow().SetMultiSamples(0)  # software OpenGL in labs without a GPU: keep it light
        self.radii = np.full(len(POSITION_POINTS), 5.0)
        self.labels: tuple[str, ...] = ()
        self.show_labels = False
        self._label_actors: list[vtkBillboardTextActor3D] = []
        self._markers, self._marker_glyph = self._glyph_actor(3.2, colour_by_scalar=True)
        self._joints, self._joint_glyph = self._glyph_actor(1.0, scale_by_scalar=True)
        self._joints.GetProperty().SetColor(0.86, 0.62, 0.52)
        self._tube = vtkTubeFilter()
        self._tube.SetNumberOfSides(12)
        self._tube.SetVaryRadiusToVaryRadiusByAbsoluteScalar()
        self._tube.SetInputData(vtkPolyData())
        self._links = self._actor(self._tube.GetOutputPort(), (0.93, 0.78, 0.68))
        self._planes_poly = vtkPolyData()
        pmapper = vtkPolyDataMapper()
        pmapper.SetInputData(self._planes_poly)
        self._planes = vtkActor()
        self._planes.SetMapper(pmapper)
        self._planes.GetProperty().SetColor(0.25, 0.55, 0.95)
        self._planes.GetProperty().SetOpacity(0.25)
        for actor in (self._markers, self._joints, self._links, self._planes):
            self.renderer.AddActor(actor)
        self._framed = False
        self._last: tuple | None = None
        self.preset = "dorsal"

    def showEvent(self, event) -> None:  # noqa: N802 (Qt API)
        """The first OpenGL render (context, shaders) takes ~0.2 s: pay it when the view appears."""
        super().showEvent(event)
        if not getattr(self, "_warmed", False):
            self._warmed = True
            self.GetRenderWindow().Render()

    @staticmethod
    def _actor(port, colour) -> vtkActor:
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(port)
        mapper.ScalarVisibilityOff()
        actor = vtkActor()
        actor.SetMapper(mapper)
        actor.GetProperty().SetColor(*colour)
        actor.GetProperty().SetSpecular(0.3)
        return actor

    def _glyph_actor(self, radius: float, colour_by_scalar: bool = False, scale_by_scalar: bool = False):
        sphere = vtkSphereSource()
        sphere.SetRadius(radius)
        sphere.SetThetaResolution(14)
        sphere.SetPhiResolution(10)
        glyph = vtkGlyph3D()
        glyph.SetSourceConnection(sphere.GetOutputPort())
        glyph.SetInputData(vtkPolyData())
        if scale_by_scalar:
            glyph.SetScaleModeToScaleByScalar()
            glyph.SetScaleFactor(1.0)
        else:
            glyph.SetScaleModeToDataScalingOff()
        glyph.SetColorModeToColorByScalar()
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(glyph.GetOutputPort())
        if colour_by_scalar:
            lut = vtkLookupTable()
            lut.SetTableRange(*FIT_RANGE_MM)
            lut.SetHueRange(0.33, 0.0)  # green -> red
            lut.SetSaturationRange(0.75, 0.85)
            lut.SetValueRange(0.75, 0.9)
            lut.Build()
            mapper.SetLookupTable(lut)
            mapper.SetScalarRange(*FIT_RANGE_MM)
            mapper.SetScalarModeToUsePointData()
        else:
            mapper.ScalarVisibilityOff()
        actor = vtkActor()
        actor.SetMapper(mapper)
        actor.GetProperty().SetSpecular(0.3)
        return actor, glyph

    def set_model(self, model, labels: tuple[str, ...] | None = None) -> None:
        """Size the joints to the subject (half the caliper thickness) and name the markers; the next frame shown
        frames the camera anew (another subject, or another session's hand elsewhere in the lab)."""
        self.radii = joint_radii(model)
        self.labels = tuple(labels or model.marker_set.labels)
        self.reframe()

    def reframe(self) -> None:
        """Frame the camera on the next frame shown (a new trial, which may lie anywhere in the lab's space); the
        camera the operator turned stays while frames of one trial are shown."""
        self._framed = False

    def show_nothing(self) -> None:
        """Show nothing (no trial loaded); the next frame shown frames the camera anew."""
        self._last = None
        for glyph in (self._marker_glyph, self._joint_glyph):
            glyph.SetInputData(vtkPolyData())
        self._tube.SetInputData(vtkPolyData())
        self._planes_poly.ShallowCopy(vtkPolyData())
        for a in self._label_actors:
            a.SetVisibility(False)
        self.reframe()
        self.GetRenderWindow().Render()

    def show_frame(self, markers: np.ndarray, joints: np.ndarray | None = None, predicted: np.ndarray | None = None):
        self._last = (markers, joints, predicted)
        seen = np.isfinite(markers).all(axis=1)
        err = np.full(len(markers), np.nan)
        if predicted is not None and len(predicted) == len(markers):
            err = np.linalg.norm(markers - predicted, axis=1)
        colour = np.where(np.isfinite(err), err, 0.0)[seen]
        mapper = self._markers.GetMapper()
        mapper.SetScalarVisibility(bool(np.isfinite(err[seen]).any()))
        if not np.isfinite(err[seen]).any():
            self._markers.GetProperty().SetColor(0.15, 0.4, 0.85)
        self._marker_glyph.SetInputData(_polydata(markers[seen], colour))
        have_joints = joints is not None and np.isfinite(joints).all()
        if have_joints:
            # spheres at half the joint's thickness radius, tubes thinner: the markers on the skin stay in sight
            radii = np.r_[self.radii, np.full(len(joints) - len(self.radii), 6.0)]  # the arch's CMC centres
            self._joint_glyph.SetInputData(_polydata(joints, 0.5 * radii))
            poly = _polydata(joints, 0.3 * radii)
            lines = vtkCellArray()
            for chain in CHAINS if len(joints) == len(POSITION_POINTS) else ARCH_CHAINS:
                for a, b in zip(chain, chain[1:]):
                    lines.InsertNextCell(2)
                    lines.InsertCellPoint(a)
                    lines.InsertCellPoint(b)
            poly.SetLines(lines)
            self._tube.SetInputData(poly)
            self._planes_poly.ShallowCopy(self._digit_planes(joints, markers))
        self._show_labels(markers, seen)
        if seen.any() and (not self._framed or (have_joints and self._framed != "joints")):
            self._frame(joints if have_joints else markers[seen], joints, markers)
            self._framed = "joints" if have_joints else "markers"
        self.GetRenderWindow().Render()

    # -- camera ------------------------------------------------------------------------------
    def _frame(self, focus: np.ndarray, joints: np.ndarray | None, markers: np.ndarray) -> None:
        """Look at ``focus`` from the preset's side so that the hand fills the view."""
        if joints is not None and np.isfinite(joints).all():  # the hand's markers too, not the far forearm ones
            near = markers[np.isfinite(markers).all(axis=1)]
            near = near[np.linalg.norm(near[:, None] - joints[None], axis=2).min(axis=1) < 40.0]
            focus = np.vstack([focus, near])
        centre = focus.mean(axis=0)
        size = float(np.linalg.norm(focus.max(axis=0) - focus.min(axis=0))) + 20.0
        view, up = self._axes(joints, markers)
        cam = self.renderer.GetActiveCamera()
        cam.SetFocalPoint(*centre)
        cam.SetPosition(*(centre + view * 3.0 * size))
        cam.SetViewUp(*up)
        self.renderer.ResetCamera(*np.ravel(np.column_stack([focus.min(axis=0) - 10, focus.max(axis=0) + 10])))

    def _axes(self, joints: np.ndarray | None, markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(direction from the hand to the camera, view up) for the preset, from the hand's own axes."""
        if joints is None or not np.isfinite(joints).all():
            return np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
        p = {n: joints[i] for i, n in enumerate(POSITION_POINTS)}
        distal = _unit(p["M_MCP"] - p["wrist"])
        radial = _unit(p["I_MCP"] - p["L_MCP"])
        dorsal = _unit(np.cross(radial, distal))
        digit_markers = markers[np.isfinite(markers).all(axis=1)]
        if len(digit_markers) and np.dot(digit_markers.mean(axis=0) - joints.mean(axis=0), dorsal) < 0:
            dorsal = -dorsal  # markers sit dorsal of the joints, whichever hand
        view = {"dorsal": dorsal, "palmar": -dorsal, "radial": _unit(radial - 0.15 * dorsal)}[self.preset]
        return view, distal

    def set_preset(self, preset: str) -> None:
        self.preset = preset
        if self._last is not None:
            markers, joints, _ = self._last
            seen = np.isfinite(markers).all(axis=1)
            have = joints is not None and np.isfinite(joints).all()
            self._frame(joints if have else markers[seen], joints, markers)
            self.GetRenderWindow().Render()

    # -- labels --------------------------------------------------------------------------------
    def set_labels_visible(self, on: bool) -> None:
        self.show_labels = on
        if self._last is not None:
            self.show_frame(*self._last)

    def _show_labels(self, markers: np.ndarray, seen: np.ndarray) -> None:
        labels = self.labels if len(self.labels) == len(markers) else tuple(f"m{k}" for k in range(len(markers)))
        while len(self._label_actors) < len(markers):
            a = vtkBillboardTextActor3D()
            a.GetTextProperty().SetFontSize(13)
            a.GetTextProperty().SetColor(0.1, 0.1, 0.1)
            self.renderer.AddActor(a)
            self._label_actors.append(a)
        for k, a in enumerate(self._label_actors):
            on = self.show_labels and k < len(markers) and bool(seen[k])
            a.SetVisibility(on)
            if on:
                a.SetInput(labels[k])
                a.SetPosition(*(markers[k] + 4.0))

    @staticmethod
    def _digit_planes(joints: np.ndarray, markers: np.ndarray) -> vtkPolyData:
        """Per finger, a translucent ribbon from its joint centres to the dorsal side (the fitted digit plane).

        The plane holds the joint centres and the markers (the paper's digit plane); its dorsal
        direction is taken from the markers, so it is seen face-on from the radial side.
        """
        quads = []
        seen = markers[np.isfinite(markers).all(axis=1)]
        for chain in CHAINS[1:]:
            c = joints[chain[1:]]
            along = _unit(c[-1] - c[0])
            nearest = (
                seen[np.argsort(np.linalg.norm(seen[:, None] - c[None], axis=2).min(axis=1))[:4]] if len(seen) else c
            )
            off = nearest.mean(axis=0) - c.mean(axis=0)
            up = _unit(off - np.dot(off, along) * along) if np.linalg.norm(off) > 1e-6 else np.array([0.0, 0.0, 1.0])
            h = 14.0
            for a, b in zip(c, c[1:]):
                quads.append([a, b, b + h * up, a + h * up])
        poly = _polydata(np.array(quads).reshape(-1, 3))
        cells = vtkCellArray()
        for k in range(len(quads)):
            cells.InsertNextCell(4)
            for j in range(4):
                cells.InsertCellPoint(4 * k + j)
        poly.SetPolys(cells)
        return poly


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else v


class HandViewPanel(QWidget):
    """The 3-D view with its camera presets and the marker-label toggle; :meth:`show_frame` as the view's."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        box = QVBoxLayout(self)
        box.setContentsMargins(0, 0, 0, 0)
        self.view = HandViewWidget(self)
        box.addWidget(self.view, 1)
        row = QHBoxLayout()
        row.addWidget(QLabel("View:"))
        self.preset_buttons = {}
        for name in PRESETS:
            b = QPushButton(name)
            b.setToolTip(f"Look at the hand from its {name} side")
            b.clicked.connect(lambda _checked=False, n=name: self.view.set_preset(n))
            row.addWidget(b)
            self.preset_buttons[name] = b
        self.labels = QCheckBox("names")
        self.labels.setToolTip("Show each marker's label")
        self.labels.toggled.connect(self.view.set_labels_visible)
        row.addWidget(self.labels)
        legend = QLabel(
            "<span style='color:#2e7d32'>●</span>0 <span style='color:#ef6c00'>●</span>2 "
            "<span style='color:#c62828'>●</span>4+ mm"
        )
        legend.setToolTip("Marker colour: how far the model puts the marker from where it was measured")
        row.addStretch(1)
        row.addWidget(legend)
        box.addLayout(row)

    def set_model(self, model, labels=None) -> None:
        self.view.set_model(model, labels)

    def reframe(self) -> None:
        self.view.reframe()

    def show_nothing(self) -> None:
        self.view.show_nothing()

    def show_frame(self, markers, joints=None, predicted=None) -> None:
        self.view.show_frame(markers, joints, predicted)
