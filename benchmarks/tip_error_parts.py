"""What a population subject's fingertip error is made of: a constant part (which no smoother removes) and the rest,
split along the true distal phalanx, across it (the palm's radial direction) and dorsal-palmar; and how the constant
part across the digit follows the calibration's error in the finger's roll (its flexion axes turned about the
finger's length) and the digit's markers' common placement offset across it.

Run: .venv/bin/python benchmarks/tip_error_parts.py [N] [--noise MM]   (seeds 0..N-1, right and left; default 10)

Each subject (``core.simulate.population``, 1 mm placement errors across the digit) is calibrated from its own
30 s trial and its grasp tracked forward with the default options. Per digit, over the subject-hands, printed:
the tip RMSE (mean and worst), the shares of the mean squared error that are the constant part (the mean over the
trial of the error, in the true distal phalanx's frame) and the varying part, per direction; the calibration's roll
error of the finger's rest frame (deg, SD over subjects); and the correlation of the constant error across the
digit with that roll error and with the mean of the digit's four markers' placement offsets across it (the one
part of the placement the trial cannot show: calibration holds it at zero). ``--noise 0`` simulates markers without
noise, to see how much of the roll error the markers' noise makes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the pool's processes share the cores

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DIRECTIONS = ("along", "across", "dorsal")


def evaluate(seed: int, hand: str, noise_mm: float) -> list[dict]:
    from scipy.spatial.transform import Rotation

    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.checks import reported_rolls
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.results import read_positions_csv
    from handtrack.model.layout import DIGIT_NAMES, POSITION_POINTS
    from handtrack.model.params import HandModel
    from handtrack.model.tree import rotvec_matrix
    from handtrack.simulate.population import OFFSET_MM, lateral_sizes, placement_rng
    from handtrack.simulate.session import simulate_session
    from handtrack.tracking.api import track

    common = lateral_sizes(placement_rng(seed), 20, OFFSET_MM).reshape(5, 4).mean(axis=1)  # as the simulator draws
    names = list(POSITION_POINTS)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True, noise_mm=noise_mm)
        cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
        model = cal.model
        reported = {n: c.value for n, c in reported_rolls(cal.report.checks).items()}  # the report's roll SDs
        true = HandModel.load(out / "truth" / "model.json")
        pos = read_positions_csv(out / "truth" / "grasp_positions.csv")
        est = track(model, read_trial(out / "grasp.c3d").select()).positions(model)
        radial = pos[:, names.index("I_MCP")] - pos[:, names.index("L_MCP")]
        for k, d in enumerate("TIMRL"):
            joint, tip = names.index("T_IP" if d == "T" else f"{d}_DIP"), names.index(f"{d}_tip")
            along = pos[:, tip] - pos[:, joint]
            along /= np.linalg.norm(along, axis=1, keepdims=True)
            across = radial - np.einsum("ti,ti->t", radial, along)[:, None] * along
            across /= np.linalg.norm(across, axis=1, keepdims=True)
            frame = np.stack([along, across, np.cross(along, across)], axis=1)  # (T, 3 directions, 3)
            err = np.einsum("tij,tj->ti", frame, est[:, tip] - pos[:, tip])
            err = err[np.isfinite(err).all(axis=1)]
            turn = rotvec_matrix(true.digits[d].base_rotvec).T @ rotvec_matrix(model.digits[d].base_rotvec)
            # read in a right hand's sense: the lab's radial direction and the simulator's placement offset (the
            # marker frame's x) are mirrored on a left hand; the roll, in the model's canonical frame, is flipped with
            # the across error so that their correlation is the canonical one
            side = 1.0 if hand == "right" else -1.0
            rows.append(
                {
                    "digit": d,
                    "mse": float(np.mean(np.sum(err**2, axis=1))),
                    "bias": err.mean(axis=0),
                    "var": err.var(axis=0),
                    "roll_deg": float(np.degrees(Rotation.from_matrix(turn).as_rotvec()[1])) * side,
                    "common_mm": float(common[k]),
                    "roll_sd_deg": reported.get(DIGIT_NAMES[d], np.nan),
                    "across_bias_mm": float(err[:, 1].mean()) * side,
                }
            )
    return rows


def _corr(a: np.ndarray, b: np.ndarray) -> str:
    return "-" if np.std(a) == 0 or np.std(b) == 0 else f"{np.corrcoef(a, b)[0, 1]:+.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n", nargs="?", type=int, default=10)
    ap.add_argument("--noise", type=float, default=0.4, help="marker noise, mm SD per axis")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    jobs = [(s, h, args.noise) for s in range(args.n) for h in ("right", "left")]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = [r for rs in pool.map(evaluate, *zip(*jobs)) for r in rs]
    print(f"{len(jobs)} subject-hands (seeds 0-{args.n - 1}), grasp, forward; marker noise {args.noise:g} mm")
    head = " ".join(f"{p} {d:6s}" for p in ("const", "vary") for d in DIRECTIONS)
    print(f"digit  tip RMSE mean / worst | share of MSE: {head} | roll error SD | corr(const across, roll / common)")
    for d in "TIMRL":
        sel = [r for r in rows if r["digit"] == d]
        mse = np.array([r["mse"] for r in sel])
        bias2 = np.array([r["bias"] ** 2 for r in sel]).mean(axis=0) / mse.mean()
        var = np.array([r["var"] for r in sel]).mean(axis=0) / mse.mean()
        roll = np.array([r["roll_deg"] for r in sel])
        across = np.array([r["across_bias_mm"] for r in sel])
        common = np.array([r["common_mm"] for r in sel])
        shares = " ".join(f"{v:12.2f}" for v in (*bias2, *var))
        print(f"{d}      {np.sqrt(mse).mean():.2f} / {np.sqrt(mse).max():.2f} mm    | {shares} | {roll.std():.2f} deg"
              f"      | {_corr(across, roll)} / {_corr(across, common)}")  # fmt: skip
    # whether the calibration report's roll SD is honest: the true roll error over it, per finger
    print("finger  reported roll SD median / max | true error / reported SD: RMS, share within 1 / 2 SD, worst")
    for d in "IMRL":
        sel = [r for r in rows if r["digit"] == d and np.isfinite(r["roll_sd_deg"])]
        if not sel:
            continue
        sd = np.array([r["roll_sd_deg"] for r in sel])
        z = np.abs(np.array([r["roll_deg"] for r in sel])) / sd
        print(
            f"{d}       {np.median(sd):.2f} / {sd.max():.2f} deg                 | {np.sqrt(np.mean(z**2)):.2f}, "
            f"{100 * np.mean(z <= 1):.0f} % / {100 * np.mean(z <= 2):.0f} %, {z.max():.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
