"""Occlusion on real recordings: hide markers that were recorded, and compare the prediction with them.

    .venv/bin/python benchmarks/eval_real_occlusion.py [--every FRAMES] [--burst FRAMES] [--smooth] [--more]
        [OPTION=VALUE ...]

The simulator's missing/visible error ratio has ground truth; real files have one too for a marker
that was recorded and is then hidden on purpose. For each real Qualisys trial (calibrated per marker
placement, as in ``eval_realdata.py``), the moving digit's tip marker, then its last two markers,
are hidden in bursts (``--burst`` frames, one every ``--every`` frames from frame 60); the trial is
tracked; the model's prediction of the tip marker is compared with the recorded one. Printed: RMS
distance (mm) over the hidden frames and over the other frames, and their ratio; with ``--smooth``, the
same for the smoothed track. ``--more``: the twelve trials of ``../shared/realdata/qualisys-hand-flexion-more``
instead of the six, each calibrated on itself. ``OPTION=VALUE``
pairs are TrackerOptions fields (e.g. ``coupling=False``, ``coupling_memory_s=20``) for comparison
with the defaults.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from eval_realdata import (  # noqa: E402
    LABEL_MAP,
    MORE,
    MOVING,
    calibrate_group,
    load_trials,
    option_overrides,
    placement_groups_of,
)

from handtrack.io.labels import load_label_map  # noqa: E402
from handtrack.io.markerdata import MarkerData  # noqa: E402
from handtrack.io.trial import read_trial  # noqa: E402
from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.model.layout import digit_marker_labels  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402
from handtrack.tracking.options import TrackerOptions  # noqa: E402


def hidden_tip_error(
    model, data: MarkerData, hide: list[str], mask: np.ndarray, options: TrackerOptions, smooth: bool = False
):
    """RMS tip-marker prediction error (mm) over the hidden frames and over the rest."""
    pts = data.points.copy()
    for label in hide:
        pts[mask, data.labels.index(label)] = np.nan
    res = track(model, MarkerData(data.labels, data.rate_hz, pts, data.source + " (hidden)"), options, smooth=smooth)
    ok = np.isfinite(res.states).all(axis=1)
    tip = data.labels.index(hide[-1])
    pred = HandKinematics(model).points_many(np.where(ok[:, None], res.states, 0.0))[:, tip]
    err = np.linalg.norm(pred - data.points[:, tip], axis=1)
    usable = ok & np.isfinite(err)
    return tuple(float(np.sqrt(np.mean(err[usable & m] ** 2))) for m in (mask, ~mask))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--every", type=int, default=120)
    ap.add_argument("--burst", type=int, default=30)
    ap.add_argument("--smooth", action="store_true", help="also track smoothed and print its errors")
    ap.add_argument("--more", action="store_true", help="the twelve trials of qualisys-hand-flexion-more instead, "
                    "each calibrated on itself")  # fmt: skip
    ap.add_argument("option", nargs="*", help="TrackerOptions field=value")
    args = ap.parse_args()
    options = replace(TrackerOptions(), **option_overrides(args.option))
    if args.more:
        mapping = load_label_map(LABEL_MAP)
        files = sorted(MORE.glob("*.csv"))
        trials = [read_trial(f).select(label_map=mapping) for f in files]
        groups = [[i] for i in range(len(files))]
    else:
        files, trials = load_trials()
        groups = placement_groups_of(trials)
    print(
        f"bursts of {args.burst} frames every {args.every}; options differing from the defaults: {args.option or 'none'}"
    )
    print(
        "trial            hidden markers   hidden mm  visible mm  ratio"
        + ("  | smoothed: hidden  visible" * args.smooth)
    )
    for group in groups:
        model = calibrate_group(trials, group).model
        for i in group:
            data = trials[i]
            task = files[i].stem.rsplit("_trial", 1)[0]
            labels = digit_marker_labels(MOVING[task])
            mask = np.zeros(data.n_frames, dtype=bool)
            for start in range(60, data.n_frames - args.burst, args.every):
                mask[start : start + args.burst] = True
            for hide in (labels[3:], labels[2:]):
                hidden, visible = hidden_tip_error(model, data, hide, mask, options)
                line = (
                    f"{files[i].stem if args.more else task:16s} {'+'.join(hide):16s} "
                    f"{hidden:9.2f}  {visible:10.2f}  {hidden / visible:5.2f}"
                )
                if args.smooth:
                    sm_hidden, sm_visible = hidden_tip_error(model, data, hide, mask, options, smooth=True)
                    line += f"  |          {sm_hidden:6.2f}  {sm_visible:7.2f}"
                print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
