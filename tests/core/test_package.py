"""HandTrack as a library: installed under its own name, and the README's example runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_package_folder_is_installed_under_the_projects_name():
    """pyproject lists one package per folder with an __init__.py: none forgotten, none stale."""
    block = re.search(r"^packages = \[(.*?)\]", (ROOT / "pyproject.toml").read_text(), re.S | re.M).group(1)
    listed = set(re.findall(r'"([\w.]+)"', block))
    found = set()
    for folder, name in (("core", "handtrack"), ("app", "handtrack_app")):
        for init in (ROOT / folder).rglob("__init__.py"):
            found.add(".".join((name, *init.parent.relative_to(ROOT / folder).parts)))
    assert listed == found


def test_the_readme_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## As a library") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert "import handtrack as ht" in code and len(code.strip().splitlines()) <= 12
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "frames 4956" in res.stdout and "index PIP" in res.stdout
    lo, hi = map(int, re.search(r"index PIP (-?\d+)\.\.(-?\d+) deg", res.stdout).groups())
    assert -10 < lo < hi < 120 and hi - lo > 20  # the pinch trial bends the index finger
