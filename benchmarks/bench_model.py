"""Median time of one forward-kinematics + full marker Jacobian evaluation (one frame).

Run: .venv/bin/python benchmarks/bench_model.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _timing import median_us  # noqa: E402

from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.simulate.session import read_contacts  # noqa: E402, F401  (keeps import cost out of timing)
from handtrack.simulate.subject import make_subject  # noqa: E402
from handtrack.simulate.trials import REST  # noqa: E402


def main() -> None:
    kin = HandKinematics(make_subject(1))
    q = REST.copy()
    q[:3] = (100.0, 300.0, 150.0)
    med, lo, hi = median_us(lambda: kin.markers_and_jacobian(q), inner=20000)
    print(
        f"FK + full Jacobian (24 markers x 29 states), one frame: median {med:.2f} us  (min {lo:.2f}, max {hi:.2f}; 7 x 20000 calls)"
    )
    qs = np.tile(q, (10000, 1))
    med, lo, hi = median_us(lambda: kin.points_many(qs), inner=5)
    print(f"FK of all 45 points, vectorised over 10000 frames: median {med / 10000:.3f} us per frame")


if __name__ == "__main__":
    main()
