"""A digit marker lost for a whole trial (fallen off, say): how well its digit is tracked on its other three markers.

Run: .venv/bin/python benchmarks/lost_marker.py [N_SUBJECTS] [--first-seed S] [--trial grasp|pinch] [--family sample]
(default 6 subjects, seeds 0-5, both hands, the grasp, the population simulator; ``--family sample``: the bundled
sample's simulator, whose markers sit 0.3 mm off in all three axes). Each population subject is calibrated from its own trial
with every marker; then the trial is tracked forward once whole and once with each of the 20 digit markers removed
from every frame. Printed per marker position (a finger's MCP, PIP, DIP, TIP marker; the thumb's TM, MCP, IP,
TIP), over every subject-hand and digit: that digit's fingertip RMSE (mm) and its worst flexion RMSE (deg), the
worst case and the median, against the same digit with the marker kept; and how often the true flexion lies
within +-1.96 of the reported SD on that digit's joints (all frames pooled; 95 % is honest).
"""

from __future__ import annotations

import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def evaluate(seed: int, hand: str, trial: str, family: str = "population") -> list[tuple]:
    """Rows (digit, position, tip RMSE, worst flexion RMSE, inside 1.96 SD, frames) for the whole trial (position
    -1) and each marker removed."""
    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.markerdata import MarkerData
    from handtrack.io.results import read_angles_csv, read_positions_csv
    from handtrack.model.layout import DIGITS, MARKER_INDEX, POSITION_POINTS, STATE_INDEX, digit_marker_labels
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session
    from handtrack.tracking.api import track

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if family == "sample":
            simulate_session(out, seed, hand=hand)
        else:
            simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
        model = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()]).model
        data = read_trial(out / f"{trial}.c3d").select()
        pos = read_positions_csv(out / "truth" / f"{trial}_positions.csv")
        ang = read_angles_csv(out / "truth" / f"{trial}_angles.csv")[:, 2:-1]
        cases = [(None, -1)] + [(d, k) for d in DIGITS for k in range(4)]
        for d_lost, k in cases:
            pts = data.points.copy()
            if d_lost is not None:
                pts[:, MARKER_INDEX[digit_marker_labels(d_lost)[k]]] = np.nan
            res = track(model, MarkerData(data.labels, data.rate_hz, pts, data.source))
            est = res.positions(model)
            for d in DIGITS if d_lost is None else (d_lost,):
                tip = POSITION_POINTS.index(f"{d}_tip")
                err = np.linalg.norm(est[:, tip] - pos[:, tip], axis=1)
                joints = (
                    [f"T_{j}_flex" for j in ("MCP", "IP")]
                    if d == "T"
                    else [f"{d}_{j}_flex" for j in ("MCP", "PIP", "DIP")]
                )
                flex, inside, n = [], 0, 0
                for j in joints:
                    i = STATE_INDEX[j]
                    e = np.degrees(res.states[:, i]) - ang[:, i]
                    sd = np.degrees(res.sd[:, i])
                    ok = np.isfinite(e) & np.isfinite(sd)
                    flex.append(float(np.sqrt(np.mean(e[ok] ** 2))))
                    inside += int((np.abs(e[ok]) <= 1.96 * sd[ok]).sum())
                    n += int(ok.sum())
                rows.append((d, k, float(np.sqrt(np.nanmean(err**2))), max(flex), inside, n))
    return rows


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=6)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--trial", default="grasp", choices=("grasp", "pinch"))
    ap.add_argument("--family", default="population", choices=("population", "sample"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    jobs = [
        (s, h, args.trial, args.family)
        for s in range(args.first_seed, args.first_seed + args.n_subjects)
        for h in ("right", "left")
    ]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = [r for rs in pool.map(evaluate, *zip(*jobs)) for r in rs]
    from handtrack.model.layout import FINGER_JOINTS, THUMB_JOINTS

    print(
        f"{len(jobs)} subject-hands ({args.family} simulator), {args.trial}, forward; per marker lost for the whole trial, over digits and subjects:"
    )
    for thumb in (False, True):
        whole = [r for r in rows if r[1] == -1 and (r[0] == "T") == thumb]
        for k in [-1, 0, 1, 2, 3]:
            sel = whole if k == -1 else [r for r in rows if r[1] == k and (r[0] == "T") == thumb]
            tip, flex = np.array([r[2] for r in sel]), np.array([r[3] for r in sel])
            cover = sum(r[4] for r in sel) / max(sum(r[5] for r in sel), 1)
            label = (
                "none lost"
                if k == -1
                else f"{'T' if thumb else 'finger'} {(THUMB_JOINTS if thumb else FINGER_JOINTS)[k]} lost"
            )
            print(
                f"  {'thumb' if thumb else 'fingers':7s} {label:16s} tip worst {tip.max():5.2f} median {np.median(tip):5.2f} mm | "
                f"flexion worst {flex.max():5.2f} median {np.median(flex):5.2f} deg | within 1.96 SD {100 * cover:5.1f} %"
            )


if __name__ == "__main__":
    main()
