"""core/ (installed as ``handtrack``) is a plain numerical library in layers.

Importing all of it must load no Qt, VTK or pyqtgraph; and its packages import one way only:
disk <- model <- geometry, io <- calibration, tracking <- streaming, session, cli — no package
imports one that imports it back, and tracking never reaches into calibration.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "core"


def _module(p: Path) -> str:
    parts = ("handtrack",) + p.relative_to(CORE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package_imports() -> dict[str, set[str]]:
    """For each package of handtrack (``handtrack.io``, ...), the other packages it imports."""
    out: dict[str, set[str]] = {}
    for p in CORE.rglob("*.py"):
        mine = ".".join(_module(p).split(".")[:2])
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name.startswith("handtrack.") and ".".join(name.split(".")[:2]) != mine:
                    out.setdefault(mine, set()).add(".".join(name.split(".")[:2]))
    return out


def test_core_imports_no_gui_modules():
    modules = sorted(_module(p) for p in CORE.rglob("*.py") if p.name != "__main__.py")
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('PySide6', 'PyQt5', 'PyQt6', 'vtk', 'vtkmodules', 'pyqtgraph', 'handtrack_app'))\n"
        "print(len(sys.modules)); assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert len(modules) > 15


def test_packages_import_one_way():
    deps = _package_imports()
    assert deps["handtrack.tracking"], "the scan found no imports: it is not looking at the code"
    cycles = sorted((a, b) for a, bs in deps.items() for b in bs if a in deps.get(b, set()))
    assert not cycles, f"packages importing each other: {cycles}"
    assert "handtrack.calibration" not in deps["handtrack.tracking"]
    for low in ("handtrack.disk", "handtrack.model"):
        assert not deps.get(low, set()) - {"handtrack.disk"}, (low, deps.get(low))
