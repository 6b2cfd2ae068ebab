"""How predictable the fingers' motion is, on the real trials and on the population simulator, measured the same way.

Run: .venv/bin/python benchmarks/motion_predictability.py [N]     (N population subjects, both hands; default 5)

A motion model that keeps a joint's rate (``--process constant_velocity``) beats one that holds it (the random walk)
while markers are hidden only if the motion goes on as it was going. The population simulator says it does: there
the constant-velocity model won the hidden-tip figures. Real fingertips hidden on purpose did not prefer it
(``eval_real_occlusion.py``). This script asks whether the simulator's motion is more predictable than the real
one. On the real trials it takes the study's marker-line angles (``geometry.rigid.marker_flexion_deg``, in the
flexion plane; the exports are filtered, 0.005 mm of noise) of the moving finger's MCP, PIP and DIP, on the simulator
the true angles of every finger's MCP, PIP and DIP in each subject-hand's pinch and grasp, and in the flexion trial
made to move as the real ones (``trials.flexion_trajectory``; the markers' 0.4 mm of noise would swamp a rate read
off three frames): each joint that moves (2nd-98th percentile range 15 deg or more).
For a horizon ``h`` (s) it prints, over all frames of all such
joints, the RMS of what each model predicts wrong ``h`` ahead: holding (``g(t + h) - g(t)``) and continuing the rate
(``g(t + h) - g(t) - h v(t)``, ``v`` the difference over the ``VEL_WINDOW_S`` before ``t``), and their
ratio: under 1 the rate helps. Also the RMS rate and acceleration of those joints. No tracking, no model.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_realdata import DATA, LABEL_MAP, MOVING, wrist_point  # noqa: E402

from handtrack.geometry.rigid import marker_flexion_deg  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.io.labels import load_label_map  # noqa: E402
from handtrack.io.results import read_angles_csv  # noqa: E402
from handtrack.model.layout import STATE_INDEX  # noqa: E402
from handtrack.simulate.population import OFFSET_MM  # noqa: E402
from handtrack.simulate.session import simulate_session  # noqa: E402

MORE = DATA.parent / "qualisys-hand-flexion-more"
HORIZONS_S = (0.05, 0.1, 0.2)
VEL_WINDOW_S = 0.025  # the rate from the angle this long before (a few frames at 120-150 Hz)
MOVING_DEG = 15.0
FINGER_JOINTS = [f"{d}_{j}_flex" for d in "IMRL" for j in ("MCP", "PIP", "DIP")]


def errors(g: np.ndarray, rate: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(hold error, constant-rate error) deg, every frame where both are defined."""
    k, w = max(1, round(h * rate)), max(1, round(VEL_WINDOW_S * rate))
    t = np.arange(w, len(g) - k)
    v = (g[t] - g[t - w]) / w  # per frame
    hold = g[t + k] - g[t]
    cv = hold - k * v
    ok = np.isfinite(hold) & np.isfinite(cv)
    return hold[ok], cv[ok]


def joint_series(points, labels, digits: str, hand: str, rate: float) -> list[tuple[np.ndarray, float]]:
    """The marker-line angles of ``digits``' joints that move, each with the capture rate."""
    lines = marker_flexion_deg(points, labels, digits, hand, wrist_point(points, labels))
    return moving([(g, rate) for g in lines.values()])


def moving(series: list[tuple[np.ndarray, float]]) -> list[tuple[np.ndarray, float]]:
    out = []
    for g, rate in series:
        fin = g[np.isfinite(g)]
        if len(fin) > 50 and np.ptp(np.percentile(fin, [2, 98])) >= MOVING_DEG:
            out.append((g, rate))
    return out


def summary(name: str, series: list[tuple[np.ndarray, float]]) -> None:
    print(f"{name}: {len(series)} moving joints")
    for h in HORIZONS_S:
        each = [errors(g, r, h) for g, r in series]
        hold, cv = (np.concatenate(p) for p in zip(*each))
        rh, rc = np.sqrt(np.mean(hold**2)), np.sqrt(np.mean(cv**2))
        per = [np.sqrt(np.mean(c**2)) / np.sqrt(np.mean(o**2)) for o, c in each]
        print(f"  {1000 * h:4.0f} ms ahead: hold {rh:6.2f} deg RMS, keep the rate {rc:6.2f} deg: ratio {rc / rh:.2f} "
              f"(per joint median {np.median(per):.2f}, 10-90th pct {np.percentile(per, 10):.2f}-"
              f"{np.percentile(per, 90):.2f})")  # fmt: skip
    vel = np.concatenate([np.diff(g) * r for g, r in series])
    acc = np.concatenate([np.diff(g, 2) * r * r for g, r in series])
    vel, acc = vel[np.isfinite(vel)], acc[np.isfinite(acc)]
    print(f"  rate RMS {np.sqrt(np.mean(vel**2)):.0f} deg/s (95th pct |rate| {np.percentile(abs(vel), 95):.0f}); "
          f"acceleration RMS {np.sqrt(np.mean(acc**2)):.0f} deg/s^2 (frame differences, noise included)")  # fmt: skip


def main(n: int) -> None:
    mapping = load_label_map(LABEL_MAP)
    real = []
    for f in sorted(DATA.glob("*_trial0.csv")) + sorted(MORE.glob("*.csv")):
        data = read_trial(f).select(label_map=mapping)
        task = next(t for t in MOVING if f.name.startswith(t))
        if MOVING[task] != "T":  # the thumb's marker lines are not its flexions (eval_realdata.py)
            real += joint_series(data.points, data.labels, MOVING[task], "right", data.rate_hz)
    summary("real Qualisys flexion trials (moving finger)", real)
    sim: dict[str, list] = {"pinch": [], "grasp": [], "flexion": []}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(n):
            for hand in ("right", "left"):
                folder = Path(tmp) / f"{seed}{hand}"
                simulate_session(folder, seed, hand=hand, offset_mm=OFFSET_MM, population=True, flexion=True)
                rate = read_trial(folder / "pinch.c3d").rate_hz
                for trial, series in sim.items():
                    truth = read_angles_csv(folder / "truth" / f"{trial}_angles.csv")[:, 2:-1]
                    series += moving([(truth[:, STATE_INDEX[j]], rate) for j in FINGER_JOINTS])
    who = f"seeds 0-{n - 1}, both hands, every finger, true angles"
    summary(f"population simulator, pinch and grasp ({who})", sim["pinch"] + sim["grasp"])
    summary(f"population simulator, flexion (simulate_session's flexion=True; {who})", sim["flexion"])


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
