"""Wall time of `handtrack calibrate` on the 30 s sample calibration trial (median of 5 runs).

Run: .venv/bin/python benchmarks/bench_calibrate.py
Each run is a fresh process, so the figure includes start-up (imports, cached JIT load) and IO.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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
        subprocess.run(cmd, check=True, capture_output=True)  # warm the JIT cache
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    print(
        f"handtrack calibrate, 30 s sample trial: median {statistics.median(times):.2f} s wall "
        f"(min {min(times):.2f}, max {max(times):.2f}; {runs} runs, including start-up)"
    )


if __name__ == "__main__":
    main()
