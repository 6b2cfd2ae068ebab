"""Fit the per-group SD calibration of core/tracking/uncertainty.py on a training population.

Run: .venv/bin/python benchmarks/fit_uncertainty.py [N] [--first-seed 100] [--scheme full|cascade]   (default 20 from seed 100)
Each subject (both hands) is simulated by the population simulator, calibrated from its own trial, and
its pinch and grasp tracked forward and smoothed with the filter's raw SDs (``--raw-sd``). Per joint group
and pass, ``(k, c)`` of ``sd = sqrt((k sd_filter)^2 + c^2)`` are chosen on a grid so that the true angle
lies within +-1.96 SD on as close to 95 % as possible of all frames and of the frames the digit has a
marker hidden (the larger miss of the two is minimised). Prints the CALIBRATION table to paste; the
acceptance figures are then measured on other seeds by benchmarks/eval_population.py.
"""

from __future__ import annotations

import os
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET = 0.95


def collect(seed: int, hand: str, scheme: str = "full") -> dict:
    """{(pass, group): (abs error deg, raw SD deg, hidden)} over pinch and grasp of one subject-hand."""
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
        simulate_session(folder, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
        model = calibrate(
            Subject.load(folder / "subject.json"), [read_trial(folder / "calibration.c3d").select()]
        ).model
        for trial in ("pinch", "grasp"):
            data = read_trial(folder / f"{trial}.c3d").select()
            truth = read_angles_csv(folder / "truth" / f"{trial}_angles.csv")[:, 2:-1]
            vis = data.visible()
            for name, smooth in (("forward", False), ("smoothed", True)):
                res = track(model, data, TrackerOptions(sd_calibration=False, scheme=scheme), smooth=smooth)
                for group, joints in GROUPS.items():
                    for j in joints:
                        i = STATE_INDEX[j]
                        hidden = ~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(j[0])]].all(axis=1)
                        ok = np.isfinite(res.states[:, i]) & np.isfinite(res.sd[:, i])
                        err = np.abs(np.degrees(res.states[:, i]) - truth[:, i])[ok]
                        parts = out.setdefault((name, group), ([], [], []))
                        parts[0].append(err)
                        parts[1].append(np.degrees(res.sd[:, i])[ok])
                        parts[2].append(hidden[ok])
    return {key: tuple(np.concatenate(v) for v in parts) for key, parts in out.items()}


def fit(err: np.ndarray, sd: np.ndarray, hidden: np.ndarray) -> tuple[float, float, float, float]:
    """(k, c, coverage all, coverage hidden) closest to TARGET on both."""
    best = None
    for k in np.arange(0.2, 3.01, 0.05):
        for c in np.arange(0.0, 6.01, 0.1):
            inside = err <= 1.96 * np.sqrt((k * sd) ** 2 + c**2)
            cov, cov_h = inside.mean(), inside[hidden].mean()
            miss = max(abs(cov - TARGET), abs(cov_h - TARGET))
            if best is None or miss < best[0] - 1e-12:
                best = (miss, float(k), float(c), float(cov), float(cov_h))
    return best[1:]


def main(n: int, first: int, scheme: str = "full") -> None:
    jobs = [(s, h, scheme) for s in range(first, first + n) for h in ("right", "left")]
    with ProcessPoolExecutor(os.cpu_count() or 1) as pool:
        rows = list(pool.map(collect, *zip(*jobs)))
    print(f"{scheme} filter, fitted on seeds {first}-{first + n - 1}, both hands ({len(rows)} subject-hands), "
          "pinch and grasp")  # fmt: skip
    table: dict[str, dict[str, tuple[float, float]]] = {}
    for key in rows[0]:
        err, sd, hidden = (np.concatenate([r[key][i] for r in rows]) for i in range(3))
        k, c, cov, cov_h = fit(err, sd, hidden)
        raw = (err <= 1.96 * sd).mean()
        print(f"  {key[0]:8s} {key[1]:10s} raw {100 * raw:5.1f} % -> k {k:.2f}, c {c:.1f} deg: {100 * cov:5.1f} % all, "
              f"{100 * cov_h:5.1f} % hidden")  # fmt: skip
        table.setdefault(key[0], {})[key[1]] = (round(k, 2), round(c, 1))
    print(f"CALIBRATION[{scheme!r}] = " + repr(table))


if __name__ == "__main__":
    import argparse

    from handtrack.tracking.options import SCHEMES, TrackerOptions

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--scheme", default=TrackerOptions().scheme, choices=SCHEMES)
    a = ap.parse_args()
    main(a.n_subjects, a.first_seed, a.scheme)
