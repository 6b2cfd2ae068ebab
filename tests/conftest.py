from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
REALDATA = ROOT.parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def sim_session(tmp_path_factory) -> Path:
    """One full simulated session (seed 3) shared by the tests that only read it."""
    from handtrack.simulate.session import simulate_session

    out = tmp_path_factory.mktemp("sim3")
    simulate_session(out, seed=3)
    return out


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def small_disk(tmp_path):
    """A 600 kB tmpfs (root only): about a second of recording at 480 Hz."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a size-limited tmpfs needs root and mount(8); this machine has neither")
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=600k", "tmpfs", str(mnt)], capture_output=True)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.fixture(scope="session")
def looping_head(tmp_path_factory):
    """The first 4 s of the sample pinch trial, and that as a C3D (what the kill tests' looping stream sends)."""
    from handtrack.io import read_trial
    from handtrack.io.c3d import write_c3d
    from handtrack.io.markerdata import MarkerData

    data = read_trial(SAMPLE / "pinch.c3d")
    head = MarkerData(data.labels, data.rate_hz, data.points[:480], "pinch-head")
    path = tmp_path_factory.mktemp("head") / "head.c3d"
    write_c3d(head, path)
    return head, path
