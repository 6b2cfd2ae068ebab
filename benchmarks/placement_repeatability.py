"""Does calibration find the same hand twice? The real Qualisys trials, calibrated each on itself, within a placement.

    .venv/bin/python benchmarks/placement_repeatability.py

The 18 real trials (``eval_realdata.py --all``) are 9 marker placements (``eval_realdata.py --all --placements``
groups them by the forearm markers' spacing; within a group the digit markers' spacing agrees as well), several
of which carry more than one task. Two trials of one placement are the same markers on the same skin, so a
calibration that identifies the hand's geometry, not the trial's, gives the same links and the same marker
offsets from each. There is no truth in these files, but that much can be checked.

Printed per placement of 2 or more trials: for each digit that moves (>= 30 deg at some joint of the calibration)
in two or more of them, its three links from each trial and the largest difference; then for the digits resting
in all of them, the largest link difference. Across placements nothing is compared: they may be other subjects
(the radial styloid to medial epicondyle distance spans 233-288 mm over the 9).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_realdata import DATA, MORE, calibrate_group, read_placements  # noqa: E402

from handtrack.model.layout import DIGIT_NAMES, DIGITS  # noqa: E402

MOVES_DEG = 30.0  # a joint's calibration range (2-98th percentile) over which the digit counts as moving


def digit_moves(result, d: str) -> bool:
    """Whether some flexion of digit ``d`` spans MOVES_DEG in the calibration's own angle fit."""
    rom = {c.item: c.value for c in result.report.checks if c.section == "motion"}
    name = DIGIT_NAMES[d]
    return any(v >= MOVES_DEG for item, v in rom.items() if item.startswith(name) and "flex" in item)


def main() -> int:
    files = sorted(DATA.glob("*_trial0.csv")) + sorted(MORE.glob("*.csv"))
    datas, groups, refused = read_placements(files)
    if refused:
        print("refused:", refused)
    worst_moving, worst_resting = [], []
    for members in sorted(groups, key=len, reverse=True):
        if len(members) < 2:
            continue
        group = "+".join(f.stem for f in members)
        cals = {f: calibrate_group([datas[f]], [0]) for f in members}
        print(f"\nplacement of {len(members)} trials: " + ", ".join(f.stem for f in members))
        for d in DIGITS:
            moving = [f for f in members if digit_moves(cals[f], d)]
            links = {f: np.array(cals[f].model.digits[d].lengths_mm) for f in members}
            if len(moving) >= 2:
                diff = np.ptp([links[f] for f in moving], axis=0)
                worst_moving.append((float(diff.max()), d, group))
                each = "; ".join(f"{f.stem} " + "/".join(f"{x:.1f}" for x in links[f]) for f in moving)
                print(
                    f"  {DIGIT_NAMES[d]:7s} moving in {len(moving)}: {each}  -> largest difference {diff.max():.1f} mm"
                )
            elif not moving:
                diff = np.ptp([links[f] for f in members], axis=0)
                worst_resting.append((float(diff.max()), d, group))
                print(f"  {DIGIT_NAMES[d]:7s} resting in all: largest link difference {diff.max():.1f} mm")
    for what, rows in (("moving", worst_moving), ("resting", worst_resting)):
        if rows:
            vals = np.array([r[0] for r in rows])
            top = max(rows)
            print(f"\n{what} digits, largest link difference within a placement: median {np.median(vals):.1f} mm, "
                  f"worst {top[0]:.1f} mm ({DIGIT_NAMES[top[1]]}), over {len(rows)} digit-placements")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
