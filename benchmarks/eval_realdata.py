"""Calibrate and track the real Qualisys recordings of ``tests/data/realdata`` and print the figures.

    .venv/bin/python benchmarks/eval_realdata.py [--together] [--all [--only NAME] [--placements]] [--scheme S] [--smooth]
        [--set N=V]

The six single-digit trials carry our 20 digit markers, an anatomical forearm (RS, US, EM, EL:
the root frame, geometry learned) and two palm markers (CMC2, CMC5); the label map is
``resources/label_maps/qualisys-ganguly-2021.json``; no thicknesses were published, so they are
estimated from hand size. Trials are calibrated per marker placement (``placement_groups``: the
forearm markers' spacing tells placements apart); ``--together`` calibrates all six as one, to
show why that fails. Each trial is then tracked with its placement's model (default options).

Per trial it prints: whether its model's fit converged or stopped short at its iteration limit (the
calibration report's note); frames tracked; per digit the RMS distance of the model's predicted markers
from the measured ones; the share of frames inside the physiological ranges of
``core.model.limits`` when tracked *without* the joint-limit constraint (with it, every frame is
inside by construction); the flexion range of the moving digit's joints; the flexion SD of the
resting digits' joints, each against the SD of its own marker-line angle (the joint furthest over is shown);
and the correlation of the tracked MCP/PIP/DIP (thumb MCP/IP) flexion with the plain geometric angle
between the marker-to-marker lines around the joint: the study's wrist-MCP-PIP-DIP-tip lines (not the thumb
TM, a joint of three angles), the wrist midway between the styloid markers RS and US (trials without both:
PIP/DIP only). A finger's lines are measured in its flexion plane (``marker_flexion_deg``: a sideways kink
between two lines is not flexion); ``--all`` also prints both counts against the signed 3-D angle, and per
trial the little MCP's range tracked without limits next to its marker-line range over the same frames and the
median difference (the lines join skin markers, which sit dorsal of the joint centres, so their zero is not the
model's), and the calibration report's SD of each finger's roll (a star where it warns). ``--smooth`` tracks with
the smoother, as ``handtrack track --smooth`` does; ``--set NAME=VALUE`` sets a tracker option (a
``TrackerOptions`` field), e.g. ``--set skin_slide_sd_mm=0``.

``--all`` calibrates each of the 18 trials on itself; with ``--placements`` the 18 are grouped by marker placement
(the forearm markers' spacing, as above: 9 placements, several shared by more than one task; the digit markers'
spacing mostly agrees within a group, within 0.85 mm in the group of five and 1-2.3 mm in three others, but the thumb
IP-tip spacing of Middle_flexion_trial2 and Pinky_flexion_trial1 differs by 4.5 mm, which the thumb's own flexion spans:
README, the placement paragraph of the real-data section)
and each placement is calibrated once, on all of its trials.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handtrack.calibration.calibrate import UNCONVERGED_NOTE, calibrate  # noqa: E402
from handtrack.calibration.checks import reported_rolls  # noqa: E402
from handtrack.calibration.quality import QualityReport  # noqa: E402
from handtrack.calibration.thickness import with_estimated_thicknesses  # noqa: E402
from handtrack.geometry.rigid import marker_flexion_deg  # noqa: E402
from handtrack.geometry.rootframe import placement_groups  # noqa: E402
from handtrack.io.labels import load_label_map  # noqa: E402
from handtrack.io.trial import read_trial  # noqa: E402
from handtrack.model.kinematics import HandKinematics  # noqa: E402
from handtrack.model.layout import ARCH, DIGITS, STATE_INDEX  # noqa: E402
from handtrack.model.limits import LIMITS_DEG  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402
from handtrack.tracking.options import SCHEMES, TrackerOptions  # noqa: E402

DATA = ROOT / "tests/data/realdata/qualisys-hand-flexion"
LABEL_MAP = ROOT / "resources/label_maps/qualisys-ganguly-2021.json"
MOVING = {
    "Index_flexion": "I",
    "Middle_flexion": "M",
    "Ring_flexion": "R",
    "Pinky_flexion": "L",
    "Thumb_abduction": "T",
    "Thumb_flexion": "T",
}
CORR_MIN_RANGE_DEG = 15.0  # a hinge counts as moving when its marker-line angle spans this (2nd-98th pct)


def digit_states(d: str) -> list[str]:
    if d == "T":
        return ["T_TM_flex", "T_TM_abd", "T_TM_rot", "T_MCP_flex", "T_IP_flex"]
    return [f"{d}_MCP_flex", f"{d}_MCP_abd", f"{d}_PIP_flex", f"{d}_DIP_flex"]


def wrist_point(points: np.ndarray, labels: tuple[str, ...]) -> np.ndarray | None:
    """The wrist end of the study's marker lines: midway between the styloid markers (RS, US), or None."""
    if "RS" in labels and "US" in labels:
        return 0.5 * (points[:, labels.index("RS")] + points[:, labels.index("US")])
    return None


OVERRIDES: dict = {}  # --set NAME=VALUE: tracker options other than the defaults


def add_set_argument(ap) -> None:
    """``--set NAME=VALUE ...`` on an argparse parser: tracker options other than the defaults, several after one
    ``--set`` or ``--set`` repeated (read them with :func:`option_overrides`)."""
    ap.add_argument(
        "--set",
        action="extend",
        nargs="+",
        default=[],
        metavar="NAME=VALUE",
        help="tracker options other than the defaults (TrackerOptions fields; several after one --set, or repeated)",
    )


def option_overrides(pairs: list[str]) -> dict:
    """``NAME=VALUE`` pairs of TrackerOptions fields as {name: value}, each value in its field's type (also
    ``eval_real_occlusion.py``'s ``OPTION=VALUE``)."""
    defaults = TrackerOptions()
    out = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if not hasattr(defaults, name):
            raise SystemExit(f"unknown tracker option {name!r}; known: {', '.join(sorted(vars(defaults)))}")
        default = getattr(defaults, name)
        out[name] = value.lower() in ("1", "true", "yes") if isinstance(default, bool) else type(default)(value)
    return out


def evaluate(model, data, task: str, hand: str, scheme: str = "full", smooth: bool = False) -> dict:
    opts = replace(TrackerOptions(scheme=scheme), **OVERRIDES)
    res = track(model, data, opts, smooth=smooth)
    free = track(model, data, replace(opts, joint_limits=False), smooth=smooth)
    kin = HandKinematics(model)
    ok = np.isfinite(res.states).all(axis=1)
    pred = kin.points_many(res.states[ok])[:, : kin.n_markers]
    meas = data.points[ok]
    err = np.linalg.norm(pred - meas, axis=2)
    ms = model.marker_set
    rms = {d: float(np.sqrt(np.nanmean(err[:, list(ms.digit_rows(d))] ** 2))) for d in DIGITS}
    deg = np.degrees(res.states[ok])
    free_ok = np.isfinite(free.states).all(axis=1)
    free_deg = np.degrees(free.states[free_ok])
    inside = np.ones(len(free_deg), dtype=bool)
    outside = {}
    for name, (lo, hi) in LIMITS_DEG.items():
        col = free_deg[:, STATE_INDEX[name]]
        bad = (col < lo) | (col > hi)
        inside &= ~bad
        if bad.any():
            outside[name] = f"{int(bad.sum())} frames, {col.min():.0f}..{col.max():.0f}"
    moving = MOVING[task]
    ranges = {}
    for s in digit_states(moving):
        lo, hi = np.percentile(deg[:, STATE_INDEX[s]], [1, 99])
        ranges[s] = (float(lo), float(hi))
    wrist = wrist_point(data.points[ok], data.labels)
    rest_sd, corr = {}, {}
    for ref, in_plane in (("", True), ("3d_", False)):  # in the flexion plane (the reference), and the 3-D angle
        rest_sd[ref], corr[ref] = {}, {}
        for d in DIGITS:
            if d != moving:  # each flexion against its own marker-line angle; the joint furthest over 2x is shown
                lines = marker_flexion_deg(data.points[ok], data.labels, d, hand, wrist, in_plane)
                pairs = {s: (float(np.std(deg[:, STATE_INDEX[s]])), float(np.nanstd(g))) for s, g in lines.items()}
                worst = max(pairs, key=lambda s: pairs[s][0] / max(pairs[s][1], 1e-9))
                rest_sd[ref][d] = (worst, *pairs[worst])
        geo = marker_flexion_deg(data.points[ok], data.labels, moving, hand, wrist, in_plane)
        for s, g in geo.items():
            t = deg[:, STATE_INDEX[s]]
            fin = np.isfinite(g)
            if fin.sum() > 10 and np.ptp(np.percentile(g[fin], [2, 98])) >= CORR_MIN_RANGE_DEG:  # the lines move
                corr[ref][s] = float(np.corrcoef(t[fin], g[fin])[0, 1])
    arch = np.percentile(deg[:, ARCH], [1, 99]) if model.arch is not None else (0.0, 0.0)
    l_mcp = free_deg[:, STATE_INDEX["L_MCP_flex"]]
    l_line = marker_flexion_deg(  # the study's own little-MCP angle over the same frames
        data.points[free_ok], data.labels, "L", hand, wrist_point(data.points[free_ok], data.labels)
    )
    l_line = l_line.get("L_MCP_flex", np.full(len(l_mcp), np.nan))
    return {
        "arch": tuple(map(float, arch)),
        "l_mcp_free": (float(l_mcp.min()), float(l_mcp.max())),
        "l_mcp_lines": (float(np.nanmin(l_line)), float(np.nanmax(l_line)), float(np.nanmedian(l_mcp - l_line))),
        "frames": data.n_frames,
        "tracked": int(ok.sum()),
        "rms": rms,
        "inside": float(inside.mean()),
        "outside": outside,
        "ranges": ranges,
        "rest_sd": rest_sd[""],
        "corr": corr[""],
        "3d_rest_sd": rest_sd["3d_"],
        "3d_corr": corr["3d_"],
    }


def load_trials() -> tuple[list[Path], list]:
    """The six trial files and their MarkerData, selected through the label map."""
    mapping = load_label_map(LABEL_MAP)
    files = sorted(DATA.glob("*_trial0.csv"))
    return files, [read_trial(f).select(label_map=mapping) for f in files]


def placement_groups_of(trials: list, together: bool = False) -> list[list[int]]:
    """Trial indices per marker placement (told apart by the forearm markers), or one group of all."""
    nroot = len(trials[0].labels) - 20 - 2
    return [list(range(len(trials)))] if together else placement_groups([t.points[:, :nroot] for t in trials])


def calibrate_group(trials: list, group: list[int], hand: str = "right"):
    """Calibrate on the trials of one group, thicknesses estimated from hand size."""
    cal_trials = [trials[i] for i in group]
    return calibrate(with_estimated_thicknesses({"subject": "ganguly2021", "hand": hand}, cal_trials), cal_trials)


MORE = ROOT.parent / "shared" / "realdata" / "qualisys-hand-flexion-more"


def read_placements(files: list[Path], grouped: bool = True) -> tuple[dict, list[list[Path]], list[str]]:
    """Each file's MarkerData (those that read), the files grouped by marker placement (``placement_groups`` on the
    forearm markers all of them carry; ``grouped`` False: each file alone), and the refusals."""
    mapping = load_label_map(LABEL_MAP)
    datas, refused = {}, []
    for f in files:
        try:
            datas[f] = read_trial(f).select(label_map=mapping)
        except ValueError as exc:
            refused.append(f"{f.name}: {exc}")
    read = list(datas)
    if not grouped:
        return datas, [[f] for f in read], refused
    roots = [datas[f].labels[: len(datas[f].labels) - 20 - 2] for f in read]  # less the digit and palm markers
    common = [lab for lab in roots[0] if all(lab in r for r in roots)]
    groups = placement_groups([datas[f].points[:, [datas[f].labels.index(lab) for lab in common]] for f in read])
    return datas, [[read[i] for i in g] for g in groups], refused


def placement_models(files: list[Path], hand: str, grouped: bool = False) -> tuple[dict, list[str]]:
    """Per file (those read and calibrated) its MarkerData, its model and the trials that model was calibrated on;
    and the refusals. Each trial is calibrated on itself, or (``grouped``) each marker placement once, on all of its
    trials together, as a lab calibrates once per placement (:func:`read_placements`)."""
    datas, groups, refused = read_placements(files, grouped)
    out = {}
    for g in groups:
        try:
            model = calibrate_group([datas[f] for f in g], list(range(len(g))), hand).model
        except ValueError as exc:
            refused += [f"{f.name}: {exc}" for f in g]
            continue
        out.update({f: (datas[f], model, "+".join(h.stem for h in g)) for f in g})
    return out, refused


def roll_sds(model) -> str:
    """The calibration report's roll SD per finger (``checks.reported_rolls``), a star on a warning."""
    rolls = reported_rolls(QualityReport.from_dict(model.meta.get("quality", {})).checks)
    return " ".join(f"{n[0].upper()} {c.value:.2f}{'*' if c.verdict != 'pass' else ''}" for n, c in rolls.items())


def summary_of_all(hand: str, only: str = "", scheme: str = "full", smooth: bool = False, grouped: bool = False) -> int:
    """The 18 trials (the six here and the twelve of ../shared/realdata/qualisys-hand-flexion-more), each calibrated
    on itself (``grouped``: per marker placement) with estimated thicknesses, against the generalisation issue's
    real-data criteria."""
    files = [f for f in sorted(DATA.glob("*_trial0.csv")) + sorted(MORE.glob("*.csv")) if only in f.name]
    lost, over_3mm = 0, []
    weak_corr, corr_n, rest_bad, rest_n = {"": [], "3d_": []}, {"": 0, "3d_": 0}, {"": [], "3d_": []}, {"": 0, "3d_": 0}
    models, refused = placement_models(files, hand, grouped)
    if grouped:
        groups = sorted({g for _, _, g in models.values()}, key=lambda g: -g.count("+"))
        print(f"{len(groups)} placements, each calibrated on its trials: " + "; ".join(groups), flush=True)
    for f in files:
        if f not in models:
            continue
        task = f.stem.rsplit("_trial", 1)[0]
        data, model, group = models[f]
        r = evaluate(model, data, task, hand, scheme, smooth)
        lost += r["frames"] - r["tracked"]
        over_3mm += [f"{f.stem} {d} {v:.1f}" for d, v in r["rms"].items() if v > 3.0]
        for ref in weak_corr:
            corr_n[ref] += len(r[f"{ref}corr"])
            weak_corr[ref] += [f"{f.stem} {s} {v:.2f}" for s, v in r[f"{ref}corr"].items() if v < 0.9]
            rest_n[ref] += len(r[f"{ref}rest_sd"])
            rest_bad[ref] += [f"{f.stem} {d} {s} {v:.1f} vs {2 * g:.1f}"
                              for d, (s, v, g) in r[f"{ref}rest_sd"].items() if v > 2 * g]  # fmt: skip
        arch = "-" if model.arch is None else f"{r['arch'][0]:.0f}..{r['arch'][1]:.0f}"
        short = any(n.startswith(UNCONVERGED_NOTE) for n in model.meta.get("quality", {}).get("notes", ()))
        print(f"{f.stem}: fit {'stopped short' if short else 'converged'} | RMS " + " ".join(f"{d} {v:.1f}" for d, v in r["rms"].items())
              + " | corr " + (" ".join(f"{s} {v:.2f}" for s, v in r["corr"].items()) or "-")
              + f" | arch {arch} | L_MCP free {r['l_mcp_free'][0]:.0f}..{r['l_mcp_free'][1]:.0f}"
              + f" (lines {r['l_mcp_lines'][0]:.0f}..{r['l_mcp_lines'][1]:.0f}, median {r['l_mcp_lines'][2]:+.0f} from them)"
              + f" | roll SD {roll_sds(model) or '-'}", flush=True)  # fmt: skip
    print(f"\n{len(files)} trials; refused {len(refused)}: {refused or ''}; frames lost {lost}")
    print(f"digits with predicted-marker RMS over 3 mm: {len(over_3mm)}: {', '.join(over_3mm)}")
    for ref, what in (("", "marker-line angle in the flexion plane"), ("3d_", "3-D marker-line angle, signed")):
        print(f"[{what}]")
        print(f"  moving hinges (>= {CORR_MIN_RANGE_DEG:g} deg) correlating below 0.9: "
              f"{len(weak_corr[ref])} of {corr_n[ref]}: {', '.join(weak_corr[ref])}")  # fmt: skip
        print(f"  resting digits moving more than 2x their marker lines: {len(rest_bad[ref])} of {rest_n[ref]}: "
              f"{', '.join(rest_bad[ref])}")  # fmt: skip
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--together", action="store_true", help="one model from all six trials")
    ap.add_argument("--all", action="store_true", help="all 18 trials, each calibrated on itself: the summary")
    ap.add_argument("--placements", action="store_true", help="with --all: calibrated per marker placement")
    ap.add_argument("--hand", default="right")
    ap.add_argument("--only", default="", help="with --all: only the trials whose file name contains this")
    ap.add_argument("--scheme", default=TrackerOptions().scheme, choices=SCHEMES, help="the tracker's filter layout")
    ap.add_argument("--smooth", action="store_true", help="track with the smoother (track --smooth)")
    add_set_argument(ap)
    args = ap.parse_args()
    OVERRIDES.update(option_overrides(args.set))
    if args.all:
        return summary_of_all(args.hand, args.only, args.scheme, args.smooth, args.placements)
    files, trials = load_trials()
    groups = placement_groups_of(trials, args.together)
    print(f"{len(groups)} calibration group(s): " + "; ".join("+".join(files[i].stem for i in g) for g in groups))
    for g in groups:
        cal = calibrate_group(trials, g, args.hand)
        fails = [c.item for c in cal.report.checks if c.verdict == "fail"]
        print(f"\n== calibration on {' + '.join(files[i].stem for i in g)}: verdict {cal.report.verdict}")
        model_rms = {c.item: round(c.value, 2) for c in cal.report.checks if c.section == "model"}
        print(f"   model residuals (mm): {model_rms}")
        print(f"   failed checks: {', '.join(fails) or 'none'}")
        for i in g:
            task = files[i].stem.removesuffix("_trial0")
            r = evaluate(cal.model, trials[i], task, args.hand, args.scheme, args.smooth)
            print(f"-- {task}: tracked {r['tracked']}/{r['frames']} frames")
            print("   marker RMS per digit (mm): " + ", ".join(f"{d} {v:.2f}" for d, v in r["rms"].items()))
            print(f"   inside physiological ranges without limits: {100 * r['inside']:.1f} % of frames {r['outside']}")
            print(
                "   moving digit range (1-99th pct, deg): "
                + ", ".join(f"{s} {lo:.0f}..{hi:.0f}" for s, (lo, hi) in r["ranges"].items())
            )
            print(
                "   resting digits, flexion SD (deg) [its marker-line SD], the joint furthest over: "
                + ", ".join(f"{d} {s} {v:.1f} [{g:.1f}]" for d, (s, v, g) in r["rest_sd"].items())
            )
            print(
                "   correlation with geometric angle: "
                + (", ".join(f"{s} {v:.3f}" for s, v in r["corr"].items()) or "-")
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
