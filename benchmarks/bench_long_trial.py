"""A 1-hour trial at 120 Hz (432,000 frames): `handtrack track` wall time and peak memory.

Run: .venv/bin/python benchmarks/bench_long_trial.py
The trial is the sample pinch trial tiled forwards and backwards (continuous at the joins).
Peak memory is the maximum resident set size of the `handtrack track` process itself, as
`/usr/bin/time -v` reports it: the command is started by a small launcher process, which forks
and execs it and reads its rusage with wait4. (Reading RUSAGE_CHILDREN here would count this
process's own pages, which a child holds between fork and exec: 3 GB instead of 0.2 GB.)
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handtrack.calibration.calibrate import calibrate  # noqa: E402
from handtrack.calibration.subject import Subject  # noqa: E402
from handtrack.io import read_trial, write_trial  # noqa: E402
from handtrack.io.markerdata import MarkerData  # noqa: E402

FRAMES = 432_000
# fork, exec the command, wait4 for it: its own peak RSS (kB on Linux), like /usr/bin/time -v
LAUNCHER = """
import json, os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
print(json.dumps({"status": os.waitstatus_to_exitcode(status), "maxrss_kb": usage.ru_maxrss}), file=sys.stderr)
"""


def main() -> None:
    pinch = read_trial(ROOT / "sample_data/pinch.c3d")
    reps = -(-FRAMES // pinch.n_frames)
    pts = np.concatenate([pinch.points if k % 2 == 0 else pinch.points[::-1] for k in range(reps)])[:FRAMES]
    exe = Path(sys.executable).with_name("handtrack")
    with tempfile.TemporaryDirectory() as tmp:
        trial = Path(tmp) / "hour.c3d"
        write_trial(MarkerData(pinch.labels, pinch.rate_hz, pts, "hour"), trial)
        del pts
        size_mb = trial.stat().st_size / 1e6
        subject = Subject.load(ROOT / "sample_data/subject.json")  # in-process: the only child is `track`
        calibrate(subject, [read_trial(ROOT / "sample_data/calibration.c3d").select()]).model.save(
            Path(tmp) / "MODEL.json"
        )
        t0 = time.perf_counter()
        cmd = [str(exe), "track", str(Path(tmp) / "MODEL.json"), str(trial), "-o", str(Path(tmp) / "a.csv")]
        res = subprocess.run([sys.executable, "-c", LAUNCHER, *cmd], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        usage = json.loads(res.stderr.strip().splitlines()[-1])
        if usage["status"] != 0:
            raise SystemExit(f"handtrack track failed: {res.stderr}")
        peak_mb = usage["maxrss_kb"] / 1024
        rows = sum(1 for _ in (Path(tmp) / "a.csv").open()) - 1
    print(
        f"1-hour trial: {FRAMES} frames, C3D {size_mb:.0f} MB; handtrack track: {wall:.1f} s wall, "
        f"peak RSS {peak_mb:.0f} MB, {rows} rows written"
    )
    print("  " + res.stdout.strip())


if __name__ == "__main__":
    main()
