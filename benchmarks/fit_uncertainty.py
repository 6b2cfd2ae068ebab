"""Fit the per-group SD calibration of core/tracking/uncertainty.py on a training population.

Run: .venv/bin/python benchmarks/fit_uncertainty.py [N] [--first-seed 100] [--scheme full|cascade]
         [--process constant_velocity|random_walk] [--occlusions even|tips|both] [--cache FILE]
         (default 20 subjects from seed 100, both occlusions, the default scheme and motion model)
The table in uncertainty.py comes from the defaults: each subject (both hands) is simulated by the
population simulator with its occlusions spread evenly and again lost tips first, calibrated from its own trial,
and its pinch and grasp tracked forward and smoothed with the filter's raw SDs (``--raw-sd``). Per joint group
and pass, ``(k, c)`` of ``sd = sqrt((k sd_filter)^2 + c^2)`` are chosen on a grid on the frames the digit is
seen whole, ``k hidden`` (the same ``c``) on those it has a marker hidden and ``k many`` on those it has two or
more hidden, each so that the true angle lies within +-1.96 SD on 95 % of them with the smallest SD that does
(``fit``). Prints the CALIBRATION table to
paste; the acceptance figures are then measured on other seeds by benchmarks/eval_population.py.
"""

from __future__ import annotations

import os
import pickle
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

# The pool's processes share the cores: one BLAS thread each, set before numpy loads (two threads per process
# on a 2-core machine spend the time contending).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET = 0.95


def collect(seed: int, hand: str, scheme: str, process: str, tips_first: bool = False, step: int = 1) -> dict:
    """{(pass, group): (abs error deg, raw SD deg, markers of the digit hidden)} over pinch and grasp of one
    subject-hand, its
    occlusions spread evenly over the digit markers or lost tips first (``simulate_session``'s ``tips_first``);
    every ``step``-th frame of its trials (the capture rate divided by ``step``), the calibration's too."""
    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.results import read_angles_csv
    from handtrack.model.layout import MARKER_INDEX, STATE_INDEX, digit_marker_labels
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session
    from handtrack.tracking.api import track
    from handtrack.tracking.options import TrackerOptions
    from handtrack.tracking.uncertainty import GROUPS

    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        simulate_session(folder, seed, hand=hand, offset_mm=OFFSET_MM, population=True, tips_first=tips_first)
        model = calibrate(
            Subject.load(folder / "subject.json"), [read_trial(folder / "calibration.c3d").select().decimated(step)]
        ).model
        for trial in ("pinch", "grasp"):
            data = read_trial(folder / f"{trial}.c3d").select().decimated(step)
            truth = read_angles_csv(folder / "truth" / f"{trial}_angles.csv")[::step, 2:-1]
            vis = data.visible()
            for name, smooth in (("forward", False), ("smoothed", True)):
                opts = TrackerOptions(sd_calibration=False, scheme=scheme, process=process)
                res = track(model, data, opts, smooth=smooth)
                for group, joints in GROUPS.items():
                    for j in joints:
                        i = STATE_INDEX[j]
                        hidden = (~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(j[0])]]).sum(axis=1)
                        ok = np.isfinite(res.states[:, i]) & np.isfinite(res.sd[:, i])
                        err = np.abs(np.degrees(res.states[:, i]) - truth[:, i])[ok]
                        parts = out.setdefault((name, group), ([], [], []))
                        parts[0].append(err)
                        parts[1].append(np.degrees(res.sd[:, i])[ok])
                        parts[2].append(hidden[ok])
    return {key: tuple(np.concatenate(v) for v in parts) for key, parts in out.items()}


def fit(err: np.ndarray, sd: np.ndarray, hidden: np.ndarray) -> tuple[float, ...]:
    """(k, c, k hidden, k many, coverage seen, coverage hidden, coverage many); ``hidden`` counts the digit's
    markers hidden on each frame. (k, c) on the frames the digit is seen whole: of the grid points whose coverage
    is within half a percent of TARGET, the one with the smallest mean SD (the sharpest honest SD), else the
    closest. c stands for the calibration's bias, the same whether a marker is hidden or not, so on the hidden
    frames only k is refitted, the same way: k hidden on every frame with a marker hidden, k many on those with two
    or more (a few percent of them, where one k hidden covered 85-98 % on the evaluation seeds, the thumb IP 71 %
    with three hidden)."""

    def best(e, s_, ks, cs):
        rows = []
        for k in ks:
            for c in cs:
                width = np.sqrt((k * s_) ** 2 + c**2)
                rows.append((abs((e <= 1.96 * width).mean() - TARGET), float(width.mean()), float(k), float(c)))
        near = [r for r in rows if r[0] <= 0.005]
        _, _, k, c = min(near, key=lambda r: r[1]) if near else min(rows)
        return k, c

    ks = np.arange(0.2, 3.01, 0.05)
    seen, many = hidden == 0, hidden >= 2
    hidden = hidden >= 1
    k, c = best(err[seen], sd[seen], ks, np.arange(0.0, 6.01, 0.1))
    kh, _ = best(err[hidden], sd[hidden], ks, [c])
    km, _ = best(err[many], sd[many], ks, [c]) if many.any() else (kh, c)
    cov = (err[seen] <= 1.96 * np.sqrt((k * sd[seen]) ** 2 + c**2)).mean()
    cov_h = (err[hidden] <= 1.96 * np.sqrt((np.where(many[hidden], km, kh) * sd[hidden]) ** 2 + c**2)).mean()
    cov_m = (err[many] <= 1.96 * np.sqrt((km * sd[many]) ** 2 + c**2)).mean() if many.any() else np.nan
    return k, c, kh, km, float(cov), float(cov_h), float(cov_m)


def k_of(hidden: np.ndarray, kchm: tuple) -> np.ndarray:
    """Per frame the table's factor (``kchm`` = (k, c, k hidden, k many)) for its count of hidden markers."""
    k, _, kh, km = kchm
    return np.where(hidden >= 2, km, np.where(hidden >= 1, kh, k))


OCCLUSIONS = {"even": (False,), "tips": (True,), "both": (False, True)}


def rate_exponent(
    err: np.ndarray, sd: np.ndarray, hidden: np.ndarray, kch: tuple, step: int
) -> tuple[float, float, float]:
    """(p, coverage with p = 0, coverage with p): the exponent of ``uncertainty.rate_scale`` that brings the
    table's SD (``kch`` = (k, c, k hidden, k many), fitted at the simulator's rate) back to TARGET coverage over all frames
    ``step`` times slower, on a grid of 0.01; never below 0 (a slower camera does not make the angles surer)."""
    width = np.sqrt((k_of(hidden, kch) * sd) ** 2 + kch[1] ** 2)
    ps = np.arange(0.0, 1.51, 0.01)
    cov = np.array([(err <= 1.96 * step**p * width).mean() for p in ps])
    i = int(np.argmax(cov >= TARGET)) if (cov >= TARGET).any() else len(ps) - 1
    return float(ps[i]), float(cov[0]), float(cov[i])


def main(n: int, first: int, scheme: str, process: str, occlusions: str = "both", cache: str = "", step: int = 1):
    jobs = [
        (s, h, scheme, process, t, step)
        for s in range(first, first + n)
        for h in ("right", "left")
        for t in OCCLUSIONS[occlusions]
    ]
    if cache and Path(cache).exists():
        with open(cache, "rb") as f:
            cached_jobs, rows = pickle.load(f)
        if cached_jobs != jobs:
            raise SystemExit(f"{cache} holds other subjects, scheme, motion model or occlusions than asked: remove it")
    else:
        with ProcessPoolExecutor(os.cpu_count() or 1) as pool:
            rows = list(pool.map(collect, *zip(*jobs)))
        if cache:
            with open(cache, "wb") as f:
                pickle.dump((jobs, rows), f)
    print(f"{scheme} filter, {process}, fitted on seeds {first}-{first + n - 1}, both hands, occlusions {occlusions} "
          f"({len(rows)} simulated sessions), pinch and grasp")  # fmt: skip
    if step > 1:  # the rate exponents of the table fitted at the simulator's rate
        from handtrack.tracking.uncertainty import CALIBRATION

        print(f"  every {step}th frame (the simulator's rate / {step}), with CALIBRATION[{scheme!r}][{process!r}]:")
        exps: dict[str, dict[str, float]] = {}
        for key in rows[0]:
            err, sd, hidden = (np.concatenate([r[key][i] for r in rows]) for i in range(3))
            p, before, cov = rate_exponent(err, sd, hidden, CALIBRATION[scheme][process][key[0]][key[1]], step)
            print(
                f"  {key[0]:8s} {key[1]:10s} {100 * before:5.1f} % -> p {p:.2f} (x {step**p:.2f}): {100 * cov:5.1f} %"
            )
            exps.setdefault(key[0], {})[key[1]] = round(p, 2)
        print(f"RATE_EXPONENT[{scheme!r}][{process!r}] = " + repr(exps))
        return
    table: dict[str, dict[str, tuple[float, float, float, float]]] = {}
    for key in rows[0]:
        err, sd, hidden = (np.concatenate([r[key][i] for r in rows]) for i in range(3))
        k, c, kh, km, cov, cov_h, cov_m = fit(err, sd, hidden)
        raw = (err <= 1.96 * sd).mean()
        print(f"  {key[0]:8s} {key[1]:10s} raw {100 * raw:5.1f} % -> k {k:.2f}, c {c:.1f} deg: {100 * cov:5.1f} % seen; "
              f"k hidden {kh:.2f}: {100 * cov_h:5.1f} % of {100 * (hidden >= 1).mean():4.1f} % frames hidden; "
              f"k many {km:.2f}: {100 * cov_m:5.1f} % of {100 * (hidden >= 2).mean():4.2f} % with 2+")  # fmt: skip
        table.setdefault(key[0], {})[key[1]] = (round(k, 2), round(c, 1), round(kh, 2), round(km, 2))
    print(f"CALIBRATION[{scheme!r}][{process!r}] = " + repr(table))


if __name__ == "__main__":
    import argparse

    from handtrack.tracking.options import PROCESS_MODELS, SCHEMES, TrackerOptions

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scheme", default=TrackerOptions().scheme, choices=SCHEMES)
    ap.add_argument("--process", default=TrackerOptions().process, choices=PROCESS_MODELS)
    ap.add_argument(
        "--occlusions", default="both", choices=list(OCCLUSIONS), help="spread evenly, tips first, or each subject both"
    )
    ap.add_argument("--cache", default="", help="keep the tracked errors in this file and reuse them (refits only)")
    ap.add_argument(
        "--rate-step", type=int, default=1, help="track every Nth frame and fit the rate exponents (RATE_EXPONENT)"
    )
    a = ap.parse_args()
    main(a.n_subjects, a.first_seed, a.scheme, a.process, a.occlusions, a.cache, a.rate_step)
