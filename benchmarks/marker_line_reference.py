"""How far the study's marker-line angle is from the joint angle it stands for: on simulated hands, where the truth
is known, and on the real trials whose hinges correlate below 0.9 with it.

Run: .venv/bin/python benchmarks/marker_line_reference.py [N]     (N population subjects, right hand; default 5)

The marker-line angle at a finger's PIP or DIP (``geometry.rigid.marker_flexion_deg``, in the flexion plane) joins
skin markers, which sit dorsal of the joint centres and slide with the joints (the paper's half-angle model, which
the simulator draws with each subject's own thicknesses). So the line at a joint also turns with its neighbour:
the line across the DIP starts at the PIP marker, whose height above the middle phalanx changes as the PIP bends
(and the one across the PIP at the MCP marker).
Printed per joint: over the simulated subjects' calibration and grasp trials (with their marker noise), the
least-squares fit ``line = a * joint + b * neighbour + const`` against the truth, and the correlation of the line
with the true joint. Then, for the real trials named in ``REAL``, the same fit against the tracked angles (full
filter, default options), and the line's correlation with the tracked joint (and with the same joint fitted frame by
frame by least squares with the same model, no dynamics) and with the tracked neighbour. Where a
joint moves little while its neighbour moves much, ``b * neighbour`` is a large part of the line, and even the
true angle correlates weakly with it.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from handtrack.geometry.rigid import marker_flexion_deg  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.io.results import read_angles_csv  # noqa: E402
from handtrack.model.layout import STATE_INDEX  # noqa: E402
from handtrack.simulate.population import OFFSET_MM  # noqa: E402
from handtrack.simulate.session import simulate_session  # noqa: E402

# the real hinges that correlate below 0.9 with their marker lines (eval_realdata.py --all), each with its neighbour
REAL = (
    ("qualisys-hand-flexion-more/Ring_flexion_trial2.csv", "R_DIP_flex", "R_PIP_flex"),
    ("qualisys-hand-flexion-more/Pinky_flexion_trial2.csv", "L_PIP_flex", "L_MCP_flex"),
)


def two_joint_fit(line: np.ndarray, joint: np.ndarray, neighbour: np.ndarray) -> tuple[float, float]:
    ok = np.isfinite(line) & np.isfinite(joint) & np.isfinite(neighbour)
    a = np.c_[joint[ok], neighbour[ok], np.ones(ok.sum())]
    coef, *_ = np.linalg.lstsq(a, line[ok], rcond=None)
    return float(coef[0]), float(coef[1])


def corr(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    return float(np.corrcoef(x[ok], y[ok])[0, 1])


def simulated(n: int) -> None:
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n):
            out = Path(tmp) / str(seed)
            simulate_session(out, seed, offset_mm=OFFSET_MM, population=True)
            for trial in ("calibration", "grasp"):
                data = read_trial(out / f"{trial}.c3d").select()
                ang = read_angles_csv(out / "truth" / f"{trial}_angles.csv")[:, 2:]
                for d in "IMRL":
                    lines = marker_flexion_deg(data.points, data.labels, d, "right", None, True)
                    for j, o in (("PIP", "MCP"), ("DIP", "PIP")):
                        line = lines[f"{d}_{j}_flex"]
                        t, nb = ang[:, STATE_INDEX[f"{d}_{j}_flex"]], ang[:, STATE_INDEX[f"{d}_{o}_flex"]]
                        rows.setdefault(f"{j} (neighbour {o})", []).append((*two_joint_fit(line, t, nb), corr(line, t)))
    print(f"simulated: population seeds 0-{n - 1}, right hand, calibration and grasp trials, four fingers each")
    for name, r in rows.items():
        a, b, c = np.array(r).T
        print(f"  {name}: line = a joint + b neighbour: a {np.median(a):.2f} ({a.min():.2f}..{a.max():.2f}), "
              f"b {np.median(b):.2f} ({b.min():.2f}..{b.max():.2f}); corr(line, true joint) "
              f"{np.median(c):.3f} ({c.min():.3f}..{c.max():.3f})")  # fmt: skip


def framewise(model, points: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """(T, 29) rad: each frame fitted alone by least squares with the same model, no limits, warm-started."""
    from handtrack.model.kinematics import HandKinematics
    from handtrack.tracking.baseline import FramewiseSolver

    free = np.full(len(q0), np.inf)
    return FramewiseSolver(HandKinematics(model), -free, free, iterations=30).solve_trial(points, q0)


def real() -> None:
    from eval_realdata import LABEL_MAP, calibrate_group, wrist_point

    from handtrack.io.labels import load_label_map
    from handtrack.tracking.api import track

    mapping = load_label_map(LABEL_MAP)
    print("real (each trial calibrated on itself, full filter, default options), against the tracked angles:")
    for rel, joint, neighbour in REAL:
        f = ROOT.parent / "shared" / "realdata" / rel
        data = read_trial(f).select(label_map=mapping)
        model = calibrate_group([data], [0], "right").model
        res = track(model, data)
        ok = np.isfinite(res.states).all(axis=1)
        deg = np.degrees(res.states[ok])
        lsq = np.degrees(framewise(model, data.points[ok], res.states[ok][0]))
        wrist = wrist_point(data.points[ok], data.labels)
        line = marker_flexion_deg(data.points[ok], data.labels, joint[0], "right", wrist, True)[joint]
        t, nb = deg[:, STATE_INDEX[joint]], deg[:, STATE_INDEX[neighbour]]
        a, b = two_joint_fit(line, t, nb)
        span = np.ptp(np.percentile(t, [2, 98])), np.ptp(np.percentile(nb, [2, 98]))
        print(f"  {f.stem} {joint}: tracked range {span[0]:.0f} deg, {neighbour} {span[1]:.0f} deg; line = {a:.2f} "
              f"joint + {b:.2f} neighbour; corr(line, joint) {corr(line, t):.2f} (frame-wise least squares, same "
              f"model: {corr(line, lsq[:, STATE_INDEX[joint]]):.2f}), corr(line, neighbour) {corr(line, nb):.2f}")  # fmt: skip


if __name__ == "__main__":
    simulated(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
    real()
