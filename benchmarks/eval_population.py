"""Accuracy over a population of simulated subjects (core.simulate.population), both hands: the worst subject
and the spread, never one seed.

Run: .venv/bin/python benchmarks/eval_population.py [N_SUBJECTS] [--no-limits] [--arch] [--scheme S] [--tips-first]
[--family sample] [--noise MM] [--rate-step K] [--soft-tissue S] [--along-mm A] [--first-seed S] [--workers K] [--set NAME=VALUE ...] [--trials T ...] (default 20 subjects, seeds 0-19,
markers with 0.4 mm of noise; ``--rate-step K``: every Kth frame of every trial, the calibration's too, as a camera at 120 / K Hz;
``--scheme cascade``: the paper's four filters instead of the default one; ``--tips-first``: occlusions as a
real grasping recording loses markers, mostly fingertips in longer gaps, instead of evenly over the digit markers;
``core.simulate.trials.occlusion_shares``; ``--soft-tissue S``: the digit markers slide on the skin,
``core.simulate.population.soft_tissue_shift`` at S times its table, 1 leaving the real hands' misfit;
``--along-mm A``: the joint markers placed off their joints along the digit, A mm SD,
``core.simulate.population.along_offsets``, which the model cannot represent).
``--arch``: subjects whose palm arches (issue 15); without it, how many rigid palms calibration gave an arch.
``--set NAME=VALUE``: a tracker option other than its default (a ``TrackerOptions`` field, as ``eval_realdata.py``'s).
``--trials pinch grasp flexion``: which trials to track (default pinch and grasp); ``flexion`` is each finger flexed
in turn at the speed of the real Qualisys flexion trials (``core.simulate.trials.flexion_trajectory``).
Each subject (seeds S..S+N-1, right and left) is calibrated by the library from its own 30 s trial, then its
trials (pinch and grasp, or ``--trials``) are tracked forward and smoothed. Printed per figure: the worst subject (seed and
hand), then min / median / 90th percentile / max over subjects:

- fingertip-centre RMSE per digit (the worst digit of each subject-trial), forward and smoothed;
- PIP/DIP (thumb IP) flexion RMSE, worst joint;
- pinch contact error |De - Da|, mean per finger, worst finger;
- fingertip RMSE while some marker of that digit is hidden, worst digit; smoothed / forward of the same: per
  subject-digit (with its floor, seen-frame over hidden-frame tip error), of the worst subject's per digit, pooled;
- frames with a NaN state after tracking started;
- +-1.96 SD coverage of the true angle per joint group: on all frames, on those its digit has a marker hidden, and
  on those it has two or more hidden.
"""

from __future__ import annotations

import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

# The pool's processes share the cores: one BLAS thread each, set before numpy loads (two threads per process
# on a 2-core machine spend the time contending).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TIPS_NAMES = [f"{d}_tip" for d in "TIMRL"]
COVERAGE_GROUPS = {
    "finger MCP": [f"{d}_MCP_flex" for d in "IMRL"],
    "finger PIP": [f"{d}_PIP_flex" for d in "IMRL"],
    "finger DIP": [f"{d}_DIP_flex" for d in "IMRL"],
    "thumb MCP": ["T_MCP_flex"],
    "thumb IP": ["T_IP_flex"],
}
FLEX = [f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")] + ["T_IP_flex"]


def evaluate(
    seed: int,
    hand: str,
    limits: bool,
    arch: bool = False,
    scheme: str = "full",
    tips_first: bool = False,
    noise_mm: float = 0.4,
    step: int = 1,
    soft_tissue: float = 0.0,
    along_mm: float = 0.0,
    overrides: tuple = (),
    trials: tuple = ("pinch", "grasp"),
    family: str = "population",
) -> dict:
    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.results import read_angles_csv, read_arch_angles, read_positions_csv
    from handtrack.model.layout import MARKER_INDEX, POSITION_POINTS, STATE_INDEX, digit_marker_labels
    from handtrack.model.params import misfit_mm
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import read_contacts, simulate_session
    from handtrack.tracking.api import track
    from handtrack.tracking.options import TrackerOptions

    tips = [POSITION_POINTS.index(n) for n in TIPS_NAMES]
    out_row: dict = {"seed": seed, "hand": hand}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if family == "sample":  # the bundled sample's narrower simulator: 0.3 mm offsets in all three axes
            simulate_session(
                out, seed, hand=hand, tips_first=tips_first, noise_mm=noise_mm, flexion="flexion" in trials
            )
        else:
            simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True, arch=arch, tips_first=tips_first,
                             noise_mm=noise_mm, soft_tissue=soft_tissue, along_mm=along_mm,
                             flexion="flexion" in trials)  # fmt: skip
        cal = calibrate(
            Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select().decimated(step)]
        )
        model, opts = cal.model, TrackerOptions(**{"joint_limits": limits, "scheme": scheme, **dict(overrides)})
        out_row["verdict"] = cal.report.verdict
        out_row["misfit"] = misfit_mm(model)
        out_row["arch_fitted"] = model.arch is not None
        out_row["arch_cal_range"] = float(np.ptp(np.percentile(np.degrees(cal.angles_rad[:, -1]), [2, 98]))) if (
            model.arch is not None) else 0.0  # fmt: skip
        for trial in trials:
            data = read_trial(out / f"{trial}.c3d").select().decimated(step)
            pos = read_positions_csv(out / "truth" / f"{trial}_positions.csv")[::step]
            ang = read_angles_csv(out / "truth" / f"{trial}_angles.csv")[::step, 2:-1]
            vis = data.visible()
            for name, smooth in (("fwd", False), ("sm", True)):
                res = track(model, data, opts, smooth=smooth)
                started = np.arange(len(res.states)) >= res.init_frame
                out_row[f"{trial}_{name}_nan_rows"] = int((~np.isfinite(res.states[started]).all(axis=1)).sum())
                est = res.positions(model)
                err = np.linalg.norm(est[:, tips] - pos[:, tips], axis=2)
                out_row[f"{trial}_{name}_tip"] = np.sqrt(np.nanmean(err**2, axis=0))
                flex = [np.sqrt(np.nanmean((np.degrees(res.states[:, STATE_INDEX[n]]) - ang[:, STATE_INDEX[n]]) ** 2))
                        for n in FLEX]  # fmt: skip
                out_row[f"{trial}_{name}_flex"] = np.array(flex)
                true_arch = read_arch_angles(out / "truth" / f"{trial}_angles.csv")
                if true_arch is not None:  # CMC4 and CMC5 flexion RMSE (deg): a rigid model's is the truth's RMS
                    true_arch = true_arch[::step]
                    est_arch = (np.degrees(res.states[:, STATE_INDEX["L_CMC_flex"]])[:, None]
                                * np.array([model.arch.ratio, 1.0]) if model.arch is not None else 0.0)  # fmt: skip
                    out_row[f"{trial}_{name}_arch"] = np.sqrt(np.nanmean((est_arch - true_arch) ** 2, axis=0))
                hidden, seen, sse, n_hidden = [], [], [], []
                for k, d in enumerate("TIMRL"):
                    miss = ~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]].all(axis=1)
                    hidden.append(np.sqrt(np.nanmean(err[miss, k] ** 2)) if miss.any() else np.nan)
                    seen.append(np.sqrt(np.nanmean(err[~miss, k] ** 2)))  # before the start: NaN, left out
                    sse.append(np.nansum(err[miss, k] ** 2))
                    n_hidden.append(int(np.isfinite(err[miss, k]).sum()))
                out_row[f"{trial}_{name}_hidden"] = np.array(hidden)
                out_row[f"{trial}_{name}_seen"] = np.array(seen)  # the same digit's tip with every marker seen
                out_row[f"{trial}_{name}_hidden_sse"] = (np.array(sse), np.array(n_hidden))
                for group, joints in COVERAGE_GROUPS.items():  # how honest the SD is: truth within +-1.96 SD
                    inside, inside_hidden, sd_seen, sd_hidden, inside_many = [], [], [], [], []
                    for j in joints:
                        i, d = STATE_INDEX[j], j[0]
                        n_miss = (~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]]).sum(axis=1)
                        miss = n_miss > 0
                        ok = np.isfinite(res.states[:, i]) & np.isfinite(res.sd[:, i])
                        err = np.abs(np.degrees(res.states[:, i]) - ang[:, i])
                        sd = np.degrees(res.sd[:, i])
                        inside.append((err <= 1.96 * sd)[ok])
                        inside_hidden.append((err <= 1.96 * sd)[ok & miss])
                        inside_many.append((err <= 1.96 * sd)[ok & (n_miss >= 2)])
                        sd_seen.append(sd[ok & ~miss])
                        sd_hidden.append(sd[ok & miss])
                    out_row[f"{trial}_{name}_cov_{group}"] = (
                        np.concatenate(inside),
                        np.concatenate(inside_hidden),
                        np.concatenate(sd_seen),
                        np.concatenate(sd_hidden),
                        np.concatenate(inside_many),
                    )
                if trial == "pinch" and name == "fwd":
                    contact = []
                    for d in "IMRL":
                        e = []
                        for c in read_contacts(out / "truth" / "pinch_contacts.csv"):
                            if c.digit == d:  # the frames of the contact that a slower camera kept
                                a, b = -(-c.start_frame // step), -(-c.end_frame // step)
                                gap = np.linalg.norm(est[a:b, tips[0]] - est[a:b, tips["TIMRL".index(d)]], axis=1)
                                e.append(np.nanmean(np.abs(gap - c.distance_mm)))
                        contact.append(np.mean(e))
                    out_row["contact"] = np.array(contact)
    return out_row


def spread(values: list[float], rows: list[dict]) -> str:
    v = np.array(values)
    worst = int(np.nanargmax(v))
    q = np.nanpercentile(v, [0, 50, 90, 100])
    return (
        f"worst {v[worst]:6.2f} (seed {rows[worst]['seed']} {rows[worst]['hand']:5s}) | "
        f"min {q[0]:5.2f} median {q[1]:5.2f} p90 {q[2]:5.2f} max {q[3]:5.2f}"
    )


def main(
    n: int,
    limits: bool,
    workers: int,
    arch: bool = False,
    scheme: str = "full",
    tips_first: bool = False,
    noise_mm: float = 0.4,
    first_seed: int = 0,
    step: int = 1,
    soft_tissue: float = 0.0,
    along_mm: float = 0.0,
    overrides: tuple = (),
    trials: tuple = ("pinch", "grasp"),
    family: str = "population",
) -> None:
    seeds = range(first_seed, first_seed + n)
    jobs = [
        (s, h, limits, arch, scheme, tips_first, noise_mm, step, soft_tissue, along_mm, overrides, trials, family)
        for s in seeds
        for h in ("right", "left")
    ]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(evaluate, *zip(*jobs)))
    print(f"{len(rows)} subject-hands (seeds {seeds[0]}-{seeds[-1]}, right and left, the {family} simulator), joint limits "
          f"{'on' if limits else 'off'}, palm {'arching' if arch else 'rigid'}, filter layout {scheme}, "
          f"occlusions {'tips first' if tips_first else 'even'}, marker noise {noise_mm:g} mm, "
          f"capture {120 / step:g} Hz, soft tissue {soft_tissue:g}, joint markers off their joints {along_mm:g} mm SD"
          + "".join(f", {k}={v}" for k, v in overrides))  # fmt: skip
    verdicts = [r["verdict"] for r in rows]
    print("calibration verdicts: " + ", ".join(f"{v} {verdicts.count(v)}" for v in ("pass", "warn", "fail")))
    misfit = np.array([r["misfit"] for r in rows])
    print("calibration misfit mm (params.misfit_mm), min / median / max per digit T I M R L: "
          + "  ".join(f"{lo:.2f}/{med:.2f}/{hi:.2f}" for lo, med, hi in zip(misfit.min(0), np.median(misfit, 0),
                                                                           misfit.max(0))))  # fmt: skip
    fitted = [r for r in rows if r["arch_fitted"]]
    print(
        f"palm arch fitted on {len(fitted)} of {len(rows)}"
        + (
            f"; its calibration range (2-98th pct) {spread([r['arch_cal_range'] for r in fitted], fitted)}"
            if fitted
            else ""
        )
    )
    if arch:
        for trial in trials:
            for name in ("fwd", "sm"):
                for k, j in enumerate(("CMC4", "CMC5")):
                    print(
                        f"{trial} {name} {j} flexion RMSE deg {spread([r[f'{trial}_{name}_arch'][k] for r in rows], rows)}"
                    )
    for trial in trials:
        for name, label in (("fwd", "forward"), ("sm", "smoothed")):
            print(f"{trial} {label}:")
            print(f"  fingertip RMSE mm, worst digit  {spread([r[f'{trial}_{name}_tip'].max() for r in rows], rows)}")
            per_digit = np.array([r[f"{trial}_{name}_tip"] for r in rows])
            print("  worst subject per digit T I M R L: " + " ".join(f"{v:5.2f}" for v in per_digit.max(axis=0)))
            print(f"  PIP/DIP/IP RMSE deg, worst joint {spread([r[f'{trial}_{name}_flex'].max() for r in rows], rows)}")
            print(
                f"  hidden-tip RMSE mm, worst digit {spread([np.nanmax(r[f'{trial}_{name}_hidden']) for r in rows], rows)}"
            )
            print(f"  NaN rows after start: {sum(r[f'{trial}_{name}_nan_rows'] for r in rows)}")
        ratio = [np.nanmax(r[f"{trial}_sm_hidden"] / r[f"{trial}_fwd_hidden"]) for r in rows]
        print(f"{trial}: smoothed / forward hidden-tip RMSE, worst digit {spread(ratio, rows)}")
        # What smoothing can remove is the error hiding added: a subject-digit's ratio cannot go much below its
        # seen-frame tip error over its hidden-frame one (a calibration bias stays), so that floor is printed too.
        floor = [np.nanmax(r[f"{trial}_fwd_seen"] / r[f"{trial}_fwd_hidden"]) for r in rows]
        print(f"  floor seen / hidden (forward), worst digit {spread(floor, rows)}")
        fwd, sm = (np.array([r[f"{trial}_{n}_hidden"] for r in rows]) for n in ("fwd", "sm"))
        print("  worst subject per digit T I M R L, forward:  " + " ".join(f"{v:5.2f}" for v in np.nanmax(fwd, axis=0)))
        print("  worst subject per digit T I M R L, smoothed: " + " ".join(f"{v:5.2f}" for v in np.nanmax(sm, axis=0))
              + "   ratio " + " ".join(f"{v:4.2f}" for v in np.nanmax(sm, axis=0) / np.nanmax(fwd, axis=0)))  # fmt: skip
        pooled = {n: np.sqrt(sum(r[f"{trial}_{n}_hidden_sse"][0] for r in rows)
                             / sum(r[f"{trial}_{n}_hidden_sse"][1] for r in rows)) for n in ("fwd", "sm")}  # fmt: skip
        print("  all subjects' hidden frames pooled T I M R L, smoothed / forward: "
              + " ".join(f"{v:4.2f}" for v in pooled["sm"] / pooled["fwd"]))  # fmt: skip
    print(
        "+-1.96 SD coverage of the true angle (all frames / frames the digit has a marker hidden / two or more, of so "
        "many frames); mean SD seen / hidden:"
    )
    for name, label in (("fwd", "forward"), ("sm", "smoothed")):
        for group in COVERAGE_GROUPS:
            parts = [r[f"{t}_{name}_cov_{group}"] for r in rows for t in trials]
            inside = np.concatenate([q[0] for q in parts])
            hidden = np.concatenate([q[1] for q in parts])
            sd_seen = np.concatenate([q[2] for q in parts])
            sd_hidden = np.concatenate([q[3] for q in parts])
            many = np.concatenate([q[4] for q in parts])
            per_subject = [q[0].mean() for q in parts]
            worst = int(np.argmin(per_subject))
            who = rows[worst // len(trials)]
            print(
                f"  {label:8s} {group:10s} {100 * inside.mean():5.1f} % / {100 * hidden.mean():5.1f} % / "
                f"{100 * many.mean():5.1f} % of {len(many):5d} "
                f"(worst subject-trial {100 * per_subject[worst]:5.1f} %, seed {who['seed']} {who['hand']} "
                f"{trials[worst % len(trials)]}); SD {sd_seen.mean():4.2f} / {sd_hidden.mean():4.2f} deg"
            )
    if "pinch" not in trials:
        return
    print(f"pinch contact |De - Da| mean mm, worst finger {spread([r['contact'].max() for r in rows], rows)}")
    print(
        "  worst subject per finger I M R L: "
        + " ".join(f"{v:5.2f}" for v in np.array([r["contact"] for r in rows]).max(axis=0))
    )


if __name__ == "__main__":
    import argparse

    from handtrack.tracking.options import SCHEMES, TrackerOptions

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=20)
    ap.add_argument("--no-limits", action="store_true")
    ap.add_argument("--arch", action="store_true")
    ap.add_argument("--scheme", default=TrackerOptions().scheme, choices=SCHEMES)
    ap.add_argument("--tips-first", action="store_true")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--noise", type=float, default=0.4, help="marker noise, SD per axis (mm); the training's 0.4")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds FIRST..FIRST+N-1")
    ap.add_argument("--rate-step", type=int, default=1, help="every Nth frame: a camera at 120 / N Hz")
    ap.add_argument(
        "--soft-tissue",
        type=float,
        default=0.0,
        help="skin slide of the digit markers, x population.STA_MM_PER_RAD (1: the real hands' misfit)",
    )
    ap.add_argument(
        "--along-mm",
        type=float,
        default=0.0,
        help="joint markers placed off their joints along the digit, SD (mm); the model has no such offset",
    )
    ap.add_argument(
        "--trials",
        nargs="+",
        default=["pinch", "grasp"],
        choices=["pinch", "grasp", "flexion"],
        help="which trials to track; flexion: each finger flexed in turn at the real flexion trials' speed",
    )
    ap.add_argument(
        "--family",
        default="population",
        choices=["population", "sample"],
        help="the subjects' simulator: the population's (default), or the bundled sample's narrower one",
    )
    from eval_realdata import add_set_argument, option_overrides

    add_set_argument(ap)
    a = ap.parse_args()

    main(
        a.n_subjects,
        not a.no_limits,
        a.workers,
        a.arch,
        a.scheme,
        a.tips_first,
        a.noise,
        a.first_seed,
        a.rate_step,
        a.soft_tissue,
        a.along_mm,
        tuple(option_overrides(a.set).items()),
        tuple(a.trials),
        a.family,
    )
