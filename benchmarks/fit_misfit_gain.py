"""Fit the misfit gains of core/tracking/uncertainty.py (``MISFIT_GAIN_PER_MM``) on a training population whose
markers slide on the skin.

Run: .venv/bin/python benchmarks/fit_misfit_gain.py [N] [--first-seed 100] [--scheme full|cascade]
         [--process constant_velocity|random_walk] [--levels 0,0.5,1] [--cache FILE]                 (default 10 subjects from seed 100, both hands;
         the full filter's table: 20)
Each subject-hand is simulated by the population simulator at each skin-slide level (``simulate_session``'s
``soft_tissue``: 0, 0.5 and 1 times ``core.simulate.population.STA_MM_PER_RAD``), calibrated from its own trial,
and its pinch and grasp tracked forward and smoothed with the reported SDs *before* the misfit scale (the
reported ones divided by the table's ``misfit_scale``). Per pass and joint group it prints the gain ``g`` of
``sd x (1 + g x misfit)``, the digit's misfit read by calibration (``handtrack.model.params.misfit_mm``), that is
the smallest on a grid for which the true angle lies within +-1.96 SD on 95 % of the frames at every level above 0
(at 0 the misfit reads 0-0.07 mm and the gain hardly matters); then the coverage at each level before and after, and the misfit read per level.
Also printed: the training population's calibration residual per mm of noise at level 0 (``RESIDUAL_PER_NOISE``).
The acceptance figures are measured on other seeds: ``benchmarks/eval_population.py 8 --first-seed 20
--soft-tissue S``.
"""

from __future__ import annotations

import os
import pickle
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one BLAS thread per pool process

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET = 0.95
GAINS = np.round(np.arange(0.0, 12.01, 0.1), 1)


def collect(seed: int, hand: str, level: float, scheme: str, process: str) -> dict:
    """One subject-hand at one skin-slide level: its digits' residual and noise, and per (pass, group) the
    (digit, |error| deg, SD deg without the misfit scale) of every tracked frame."""
    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.results import read_angles_csv
    from handtrack.model.layout import DIGITS, STATE_INDEX
    from handtrack.model.params import NOISE_KEY, misfit_mm
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session
    from handtrack.tracking import uncertainty
    from handtrack.tracking.api import track
    from handtrack.tracking.options import TrackerOptions

    out: dict = {"level": level, "rows": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        simulate_session(folder, seed, hand=hand, offset_mm=OFFSET_MM, population=True, soft_tissue=level)
        model = calibrate(
            Subject.load(folder / "subject.json"), [read_trial(folder / "calibration.c3d").select()]
        ).model
        resid = model.meta["marker_residual_mm"]
        out["noise"] = float(model.meta[NOISE_KEY])
        out["resid"] = [
            float(np.sqrt(np.mean([resid[m.label] ** 2 for m in model.marker_set.digit_markers(d)]))) for d in DIGITS
        ]
        out["misfit"] = misfit_mm(model)
        for trial in ("pinch", "grasp"):
            data = read_trial(folder / f"{trial}.c3d").select()
            truth = read_angles_csv(folder / "truth" / f"{trial}_angles.csv")[:, 2:-1]
            for name, smooth in (("forward", False), ("smoothed", True)):
                res = track(model, data, TrackerOptions(scheme=scheme, process=process), smooth=smooth)
                before = uncertainty.misfit_scale(model, scheme=scheme, process=process, smoothed=smooth)
                unscaled = res.sd / before  # before it
                for group, joints in uncertainty.GROUPS.items():
                    for j in joints:
                        i = STATE_INDEX[j]
                        ok = np.isfinite(res.states[:, i]) & np.isfinite(res.sd[:, i])
                        err = np.abs(np.degrees(res.states[:, i]) - truth[:, i])[ok]
                        rows = out["rows"].setdefault((name, group), [])
                        rows.append((DIGITS.index(j[0]), err, np.degrees(unscaled[:, i])[ok]))
    return out


def fit(runs: list[dict], key: tuple[str, str]) -> tuple[float, dict[float, tuple[float, float]]]:
    """(gain, {level: (coverage before, after)}) of one pass and group."""
    levels = sorted({r["level"] for r in runs})
    cov = {}
    for level in levels:
        err, sd, mis = [], [], []
        for r in runs:
            if r["level"] == level:
                for d, e, s in r["rows"][key]:
                    err.append(e)
                    sd.append(s)
                    mis.append(np.full(len(e), r["misfit"][d]))
        e, s, m = np.concatenate(err), np.concatenate(sd), np.concatenate(mis)
        cov[level] = np.array([np.mean(e <= 1.96 * s * (1.0 + g * m)) for g in GAINS])
    ok = np.all([cov[lv] >= TARGET for lv in levels if lv > 0], axis=0)
    gi = int(np.argmax(ok)) if ok.any() else len(GAINS) - 1
    return float(GAINS[gi]), {lv: (float(cov[lv][0]), float(cov[lv][gi])) for lv in levels}


def main(n: int, first: int, scheme: str, process: str, levels: list[float], cache: str) -> None:
    if cache and Path(cache).exists():
        runs = pickle.loads(Path(cache).read_bytes())
    else:
        jobs = [
            (s, h, lv, scheme, process) for lv in levels for s in range(first, first + n) for h in ("right", "left")
        ]
        with ProcessPoolExecutor(os.cpu_count() or 1) as pool:
            runs = list(pool.map(collect, *zip(*jobs)))
        if cache:
            Path(cache).write_bytes(pickle.dumps(runs))
    print(
        f"{len(runs)} runs (seeds {first}-{first + n - 1}, both hands, skin-slide levels {levels}), {scheme}, {process}"
    )
    base = np.array([np.array(r["resid"]) / r["noise"] for r in runs if r["level"] == 0])
    if len(base):
        print("calibration residual per mm of noise, no slide, per digit T I M R L: median "
              + " ".join(f"{v:.2f}" for v in np.median(base, axis=0)) + ", 95th percentile "
              + " ".join(f"{v:.2f}" for v in np.percentile(base, 95, axis=0)))  # fmt: skip
    for lv in sorted({r["level"] for r in runs}):
        m = np.concatenate([r["misfit"] for r in runs if r["level"] == lv])
        print(f"level {lv:g}: misfit read median {np.median(m):.2f} mm, 10-90th percentile "
              f"{np.percentile(m, 10):.2f}-{np.percentile(m, 90):.2f}")  # fmt: skip
    table: dict = {}
    for key in sorted(runs[0]["rows"]):
        gain, cov = fit(runs, key)
        table.setdefault(key[0], {})[key[1]] = gain
        print(f"{key[0]:8s} {key[1]:10s} gain {gain:4.1f} per mm | "
              + " | ".join(f"level {lv:g}: {100 * b:.1f} -> {100 * a:.1f} %" for lv, (b, a) in cov.items()))  # fmt: skip
    print(f'MISFIT_GAIN_PER_MM["{scheme}"]["{process}"] = {table}')


if __name__ == "__main__":
    import argparse

    from handtrack.tracking.options import PROCESS_MODELS, TrackerOptions

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scheme", default="full", choices=("full", "cascade"))
    ap.add_argument("--process", default=TrackerOptions().process, choices=PROCESS_MODELS)
    ap.add_argument("--levels", default="0,0.5,1", help="skin-slide levels, comma-separated")
    ap.add_argument("--cache", default="", help="pickle of the collected runs: read if present, else written")
    a = ap.parse_args()
    main(a.n_subjects, a.first_seed, a.scheme, a.process, [float(v) for v in a.levels.split(",")], a.cache)
