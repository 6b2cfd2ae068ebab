"""How much a calibration depends on which frames of its trial it used: the fit repeated on four subsets.

Run: .venv/bin/python benchmarks/calibration_repeatability.py [N_SUBJECTS] [--workers K]   (default 10, seeds 0..N-1)

The calibration fits the model over up to CALIBRATION_FRAMES (480) frames picked evenly from the trial's complete frames. Here each
population subject (both hands) is calibrated four times from the same trial, the picks shifted by 0, 1/4, 1/2
and 3/4 of their spacing, and each model tracks the subject's grasp. Printed per digit:

- the fingertip-centre RMSE (mm, against the simulator's truth) of the four models: worst subject's min-max and
  the median over subjects of (max - min);
- how far apart the four models put the tip centre on the calibration trial itself (RMS over frames, the widest
  pair): what a split-half check inside calibration could report without any truth.

The marker fits of the four models agree to a few hundredths of a millimetre; a spread in the tip centre is what
the trial does not pin down (for the thumb: a sideways turn about the TM taken up by the markers' offsets across
the digit).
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

SHIFTS = (0.0, 0.25, 0.5, 0.75)


def _shifted_picks(shift: float):
    def pick(ok: np.ndarray, n: int) -> np.ndarray:
        idx = np.flatnonzero(ok)
        if len(idx) <= n:
            return idx
        step = (len(idx) - 1) / (n - 1)
        return idx[np.clip(np.round(np.arange(n) * step + shift * step).astype(int), 0, len(idx) - 1)]

    return pick


def evaluate(seed: int, hand: str) -> dict:
    import handtrack.calibration.calibrate as cal_mod
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.results import read_positions_csv
    from handtrack.model.layout import POSITION_POINTS
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session
    from handtrack.tracking.api import track

    tips = [POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
    original = cal_mod._pick_frames
    errors, on_cal = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
        cal_trial = read_trial(out / "calibration.c3d").select()
        grasp = read_trial(out / "grasp.c3d").select()
        truth = read_positions_csv(out / "truth" / "grasp_positions.csv")
        try:
            for shift in SHIFTS:
                cal_mod._pick_frames = _shifted_picks(shift)
                model = cal_mod.calibrate(Subject.load(out / "subject.json"), [cal_trial]).model
                est = track(model, grasp).positions(model)[:, tips]
                errors.append(np.sqrt(np.nanmean(np.linalg.norm(est - truth[:, tips], axis=2) ** 2, axis=0)))
                on_cal.append(track(model, cal_trial).positions(model)[:, tips])
        finally:
            cal_mod._pick_frames = original
    spread = np.zeros(5)
    for a in range(len(SHIFTS)):
        for b in range(a + 1, len(SHIFTS)):
            d = np.sqrt(np.nanmean(np.linalg.norm(on_cal[a] - on_cal[b], axis=2) ** 2, axis=0))
            spread = np.maximum(spread, d)
    return {"seed": seed, "hand": hand, "errors": np.array(errors), "spread": spread}


def main(n: int, workers: int) -> None:
    jobs = [(s, h) for s in range(n) for h in ("right", "left")]
    with ProcessPoolExecutor(workers) as pool:
        rows = list(pool.map(evaluate, *zip(*jobs)))
    print(f"{len(rows)} subject-hands (seeds 0-{n - 1}), each calibrated from 4 frame subsets of its own trial")
    for k, d in enumerate("TIMRL"):
        lo = np.array([r["errors"][:, k].min() for r in rows])
        hi = np.array([r["errors"][:, k].max() for r in rows])
        worst = int(np.argmax(hi))
        sp = np.array([r["spread"][k] for r in rows])
        print(
            f"  {d}: grasp tip RMSE over the 4 fits, worst subject {lo[worst]:.2f}-{hi[worst]:.2f} mm "
            f"(seed {rows[worst]['seed']} {rows[worst]['hand']}); max - min: median {np.median(hi - lo):.2f}, "
            f"max {np.max(hi - lo):.2f} mm; tip centres apart on the calibration trial: median {np.median(sp):.2f}, "
            f"max {np.max(sp):.2f} mm"
        )
    best_of = np.array([r["errors"].min(axis=0).max() for r in rows])
    first = np.array([r["errors"][0].max() for r in rows])
    print(f"  worst digit per subject, the default picks: max {first.max():.2f} mm; the best of the 4: max "
          f"{best_of.max():.2f} mm (for scale only: no calibration can know which is best)")  # fmt: skip


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("n_subjects", nargs="?", type=int, default=10)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    a = ap.parse_args()
    main(a.n_subjects, a.workers)
