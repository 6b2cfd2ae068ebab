"""Wall time of `handtrack calibrate` on the 30 s sample calibration trial (median of 5 runs).

Run: .venv/bin/python benchmarks/bench_calibrate.py
Each run is a fresh process, so the figure includes start-up (imports, cached JIT load) and IO.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

from _timing import median_wall_s  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(runs: int = 5) -> None:
    exe = Path(sys.executable).with_name("handtrack")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            str(exe),
            "calibrate",
            str(ROOT / "sample_data/subject.json"),
            str(ROOT / "sample_data/calibration.c3d"),
            "-o",
            str(Path(tmp) / "MODEL.json"),
        ]
        med, lo, hi = median_wall_s(cmd, runs)
    print(
        f"handtrack calibrate, 30 s sample trial: median {med:.2f} s wall "
        f"(min {lo:.2f}, max {hi:.2f}; {runs} runs, including start-up)"
    )


if __name__ == "__main__":
    main()
