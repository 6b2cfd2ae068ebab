from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data"
REALDATA = ROOT.parent / "shared" / "realdata"


@pytest.fixture(scope="session")
def sim_session(tmp_path_factory) -> Path:
    """One full simulated session (seed 3) shared by the tests that only read it."""
    from core.simulate.session import simulate_session

    out = tmp_path_factory.mktemp("sim3")
    simulate_session(out, seed=3)
    return out


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
