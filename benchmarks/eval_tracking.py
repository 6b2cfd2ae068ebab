"""Tracking accuracy against the simulator's truth, for the tracking issue's acceptance figures.

Run: .venv/bin/python benchmarks/eval_tracking.py [SEEDS...]      (default seeds 41 42 44)
Conditions: 0.4 mm marker noise, ~3 % occlusion bursts, no placement offsets (pass --offsets
to add the simulator's default 0.3 mm). Prints, per seed and trial: fingertip-centre RMSE per
digit, PIP/DIP/IP flexion RMSE, pinch contact |De - Da|, the tip error while any of a digit's
markers is missing over the error while all are visible, forward vs smoothed, EKF vs
frame-wise least squares.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from handtrack.calibration.calibrate import calibrate  # noqa: E402
from handtrack.calibration.subject import Subject  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.io.results import read_angles_csv, read_positions_csv  # noqa: E402
from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.model.layout import MARKER_INDEX, POSITION_POINTS, STATE_INDEX, digit_marker_labels  # noqa: E402
from handtrack.model.limits import state_bounds  # noqa: E402
from handtrack.simulate.session import read_contacts, simulate_session  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402
from handtrack.tracking.baseline import FramewiseSolver  # noqa: E402

TIPS = [POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
FLEX = [f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")] + ["T_IP_flex"]


def fmt(values) -> str:
    return " ".join(f"{v:5.2f}" for v in values)


def main(seeds: list[int], offsets: bool) -> None:
    print("digits T I M R L; flexion I/M/R/L PIP DIP, T IP")
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            simulate_session(out, seed, offset_mm=0.3 if offsets else 0.0)
            model = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()]).model
            for trial in ("pinch", "grasp"):
                data = read_trial(out / f"{trial}.c3d").select()
                pos = read_positions_csv(out / "truth" / f"{trial}_positions.csv")
                ang = read_angles_csv(out / "truth" / f"{trial}_angles.csv")[:, 2:-1]
                fwd, sm = track(model, data), track(model, data, smooth=True)
                rows = {}
                for name, res in (("forward", fwd), ("smoothed", sm)):
                    est = res.positions(model)
                    err = np.linalg.norm(est[:, TIPS] - pos[:, TIPS], axis=2)
                    flex = [
                        np.sqrt(np.mean((np.degrees(res.states[:, STATE_INDEX[n]]) - ang[:, STATE_INDEX[n]]) ** 2))
                        for n in FLEX
                    ]
                    rows[name] = (np.sqrt(np.mean(err**2, axis=0)), flex, err, est)
                print(
                    f"seed {seed} {trial}: {data.n_frames} frames, {100 * (1 - data.visible()[:, 4:].mean()):.1f} % digit samples missing"
                )
                for name in ("forward", "smoothed"):
                    tips, flex, _, _ = rows[name]
                    print(f"  {name:9s} tip RMSE mm {fmt(tips)} | flexion RMSE deg {fmt(flex)}")
                vis = data.visible()
                for name in ("forward", "smoothed"):
                    err = rows[name][2]
                    hidden, seen = [], []
                    for k, d in enumerate("TIMRL"):
                        miss = ~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]].all(axis=1)
                        hidden.append(np.sqrt(np.mean(err[miss, k] ** 2)))
                        seen.append(np.sqrt(np.mean(err[~miss, k] ** 2)))
                    ratios = np.array(hidden) / np.array(seen)
                    print(f"  {name:9s} tip error with some marker of the digit missing / all visible: {fmt(ratios)}")
                    print(
                        f"  {name:9s}   tip RMSE mm while some marker is missing {fmt(hidden)}, all visible {fmt(seen)}"
                    )
                if trial == "pinch":
                    est = rows["forward"][3]
                    contact = []
                    for d in "IMRL":
                        e = [
                            np.mean(
                                np.abs(
                                    np.linalg.norm(
                                        est[c.start_frame : c.end_frame, TIPS[0]]
                                        - est[c.start_frame : c.end_frame, POSITION_POINTS.index(f"{d}_tip")],
                                        axis=1,
                                    )
                                    - c.distance_mm
                                )
                            )
                            for c in read_contacts(out / "truth" / "pinch_contacts.csv")
                            if c.digit == d
                        ]
                        contact.append(np.mean(e))
                    print(f"  contact |De - Da| mean mm (I M R L): {fmt(contact)}")
                    kin = HandKinematics(model)
                    lsq = FramewiseSolver(kin, *state_bounds()).solve_trial(data.points, fwd.states[fwd.init_frame])
                    lerr = np.linalg.norm(kin.points_many(lsq)[:, 24:][:, TIPS] - pos[:, TIPS], axis=2)
                    print(f"  frame-wise least squares tip RMSE mm {fmt(np.sqrt(np.mean(lerr**2, axis=0)))}")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main([int(a) for a in args] or [41, 42, 44], "--offsets" in sys.argv)
