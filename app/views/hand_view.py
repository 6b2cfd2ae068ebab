"""VTK 3-D view of a hand: measured markers, the model's joint centres and links, digit planes."""

from __future__ import annotations

import numpy as np
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL backend)
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersCore import vtkGlyph3D
from vtkmodules.vtkFiltersSources import vtkSphereSource
from vtkmodules.vtkRenderingCore import vtkActor, vtkPolyDataMapper, vtkRenderer

from core.model.layout import DIGITS, POSITION_POINTS

CHAINS = [
    [0]
    + [
        POSITION_POINTS.index(f"{d}_{j}")
        for j in (("TM", "MCP", "IP", "tip") if d == "T" else ("MCP", "PIP", "DIP", "tip"))
    ]
    for d in DIGITS
]


def _polydata(points: np.ndarray) -> vtkPolyData:
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(np.nan_to_num(points), dtype=np.float64), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(pts)
    return poly


class HandViewWidget(QVTKRenderWindowInteractor):
    """Call :meth:`show_frame` with markers (24, 3) and model points (21, 3) (NaN allowed)."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.renderer = vtkRenderer()
        self.renderer.SetBackground(0.97, 0.97, 0.98)
        self.GetRenderWindow().AddRenderer(self.renderer)
        self.GetRenderWindow().SetMultiSamples(0)  # software OpenGL in labs without a GPU: keep it light
        self._markers = self._glyphs((0.15, 0.4, 0.85), 3.0)
        self._joints = self._glyphs((0.85, 0.2, 0.2), 2.2)
        self._links_poly = vtkPolyData()
        mapper = vtkPolyDataMapper()
        mapper.SetInputData(self._links_poly)
        self._links = vtkActor()
        self._links.SetMapper(mapper)
        self._links.GetProperty().SetColor(0.3, 0.3, 0.3)
        self._links.GetProperty().SetLineWidth(3)
        self._planes_poly = vtkPolyData()
        pmapper = vtkPolyDataMapper()
        pmapper.SetInputData(self._planes_poly)
        self._planes = vtkActor()
        self._planes.SetMapper(pmapper)
        self._planes.GetProperty().SetColor(0.95, 0.75, 0.2)
        self._planes.GetProperty().SetOpacity(0.35)
        for actor in (self._markers[0], self._joints[0], self._links, self._planes):
            self.renderer.AddActor(actor)
        self._framed = False

    def showEvent(self, event) -> None:  # noqa: N802 (Qt API)
        """The first OpenGL render (context, shaders) takes ~0.2 s: pay it when the view appears."""
        super().showEvent(event)
        if not getattr(self, "_warmed", False):
            self._warmed = True
            self.GetRenderWindow().Render()

    def _glyphs(self, colour, radius):
        sphere = vtkSphereSource()
        sphere.SetRadius(radius)
        sphere.SetThetaResolution(8)
        sphere.SetPhiResolution(6)
        glyph = vtkGlyph3D()
        glyph.SetSourceConnection(sphere.GetOutputPort())
        poly = vtkPolyData()
        glyph.SetInputData(poly)
        mapper = vtkPolyDataMapper()
        mapper.SetInputConnection(glyph.GetOutputPort())
        actor = vtkActor()
        actor.SetMapper(mapper)
        actor.GetProperty().SetColor(*colour)
        return actor, glyph, poly

    def show_frame(self, markers: np.ndarray, joints: np.ndarray | None = None) -> None:
        seen = markers[np.isfinite(markers).all(axis=1)]
        _, glyph, _ = self._markers
        glyph.SetInputData(_polydata(seen))
        if joints is not None and np.isfinite(joints).all():
            _, jglyph, _ = self._joints
            jglyph.SetInputData(_polydata(joints))
            poly = _polydata(joints)
            lines = vtkCellArray()
            for chain in CHAINS:
                for a, b in zip(chain, chain[1:]):
                    lines.InsertNextCell(2)
                    lines.InsertCellPoint(a)
                    lines.InsertCellPoint(b)
            poly.SetLines(lines)
            self._links_poly.ShallowCopy(poly)
            self._planes_poly.ShallowCopy(self._digit_planes(joints))
        have_joints = joints is not None and np.isfinite(joints).all()
        if len(seen) and (not self._framed or (have_joints and self._framed != "joints")):
            # frame the hand: its joint centres once known (once more when they first come), so
            # markers far up the forearm (epicondyles, 25 cm away) do not shrink the hand to a speck
            focus = joints if have_joints else seen
            lo, hi = focus.min(axis=0) - 30.0, focus.max(axis=0) + 30.0
            self.renderer.ResetCamera(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
            self._framed = "joints" if have_joints else "markers"
        self.GetRenderWindow().Render()

    @staticmethod
    def _digit_planes(joints: np.ndarray) -> vtkPolyData:
        """A semi-transparent quad per finger spanning its joint centres (the fitted digit plane)."""
        quads = []
        for chain in CHAINS[1:]:
            c = joints[chain[1:]]
            centre = c.mean(axis=0)
            _, _, vt = np.linalg.svd(c - centre)
            along, across = vt[0], vt[1]
            half_l = 0.6 * np.linalg.norm(c[-1] - c[0])
            quads.append(
                [centre + sa * half_l * along + sb * 8.0 * across for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            )
        poly = _polydata(np.array(quads).reshape(-1, 3))
        cells = vtkCellArray()
        for k in range(len(quads)):
            cells.InsertNextCell(4)
            for j in range(4):
                cells.InsertCellPoint(4 * k + j)
        poly.SetPolys(cells)
        return poly
