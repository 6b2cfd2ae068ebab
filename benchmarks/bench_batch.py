"""Several trials at once: `handtrack track` of 8 sample trials, one by one and on a pool (2 cores).

Run: .venv/bin/python benchmarks/bench_batch.py
The 8 trials are the sample pinch and grasp trials, 4 copies each. Three ways, each the wall time
of the whole job, start-up included: 8 `handtrack track` commands one after another (what tracking
them one by one costs); one command for all 8 on 1 worker; one command on 2 workers. They run in 5
interleaved rounds so that a change in the shared machine's speed cannot fake or hide a ratio;
medians and ranges are printed. The pool's outputs are checked to be the one-by-one files.
Then the app's batch (``track_batch``, in this process, with a second thread alive as in a GUI, so
its workers come from the fork server): the first batch (which starts the server), then 1 against 2
workers in 5 interleaved rounds.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 5


def run(exe: Path, trials: list[Path], out: Path, jobs: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    subprocess.run(
        [
            str(exe),
            "track",
            str(ROOT / "sample_data/truth/model.json"),
            *map(str, trials),
            "-o",
            str(out),
            "-j",
            str(jobs),
        ],
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def one_by_one(exe: Path, trials: list[Path], out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    t0 = time.perf_counter()
    for t in trials:
        cmd = [
            str(exe),
            "track",
            str(ROOT / "sample_data/truth/model.json"),
            str(t),
            "-o",
            str(out / f"{t.stem}_angles.csv"),
        ]
        subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    exe = Path(sys.executable).with_name("handtrack")
    with tempfile.TemporaryDirectory() as tmp:
        trials = []
        for k in range(4):
            for name in ("pinch", "grasp"):
                trials.append(Path(tmp) / f"{name}{k}.c3d")
                shutil.copy(ROOT / "sample_data" / f"{name}.c3d", trials[-1])
        seq, one, two = [], [], []
        for _ in range(REPEATS):
            seq.append(one_by_one(exe, trials, Path(tmp) / "seq"))
            one.append(run(exe, trials, Path(tmp) / "one", 1))
            two.append(run(exe, trials, Path(tmp) / "two", 2))
        same = all(
            (Path(tmp) / d / p.name).read_bytes() == p.read_bytes()
            for p in (Path(tmp) / "seq").iterdir()
            for d in ("one", "two")
        )
    print(f"{len(trials)} sample trials, wall time with start-up, {REPEATS} interleaved rounds:")
    for name, times in (("8 commands, one by one", seq), ("1 command, 1 worker", one), ("1 command, 2 workers", two)):
        print(f"  {name:24s} median {statistics.median(times):.2f} s (min {min(times):.2f}, max {max(times):.2f})")
    for name, base in (("one by one", seq), ("1 worker", one)):
        r = sorted(a / b for a, b in zip(base, two))
        print(f"  2 workers against {name:10s}: median {statistics.median(r):.2f} x (min {r[0]:.2f}, max {r[-1]:.2f})")
    print(f"  outputs identical to one by one: {same}")
    app_batch()


def app_batch() -> None:
    from handtrack import load_model
    from handtrack.tracking.batch import track_batch

    model = load_model(ROOT / "sample_data/truth/model.json")
    alive = threading.Event()
    threading.Thread(target=alive.wait, daemon=True).start()  # a GUI has threads: the fork server is used
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k in range(4):
            for name in ("pinch", "grasp"):
                paths.append(str(Path(tmp) / f"{name}{k}.c3d"))
                shutil.copy(ROOT / "sample_data" / f"{name}.c3d", paths[-1])
        t0 = time.perf_counter()
        track_batch(model, paths, workers=2)
        first = time.perf_counter() - t0
        times: dict[int, list[float]] = {1: [], 2: []}
        for _ in range(REPEATS):
            for w in (1, 2):
                t0 = time.perf_counter()
                track_batch(model, paths, workers=w)
                times[w].append(time.perf_counter() - t0)
    alive.set()
    r = sorted(a / b for a, b in zip(times[1], times[2]))
    print(f"the app's batch of the same 8 (first batch, starting the fork server: {first:.2f} s):")
    for w in (1, 2):
        print(f"  {w} worker{'s' if w > 1 else ' '}  median {statistics.median(times[w]):.2f} s")
    print(f"  2 workers against 1: median {statistics.median(r):.2f} x (min {r[0]:.2f}, max {r[-1]:.2f})")


if __name__ == "__main__":
    main()
