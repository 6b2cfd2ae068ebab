"""The ``handtrack`` command: a thin layer over the library.

Every sub-command is one function registered with its parser; bad input exits with status 2
and a one-line ``handtrack: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from handtrack import __version__


class CommandError(Exception):
    """Raised by a command for a user-facing failure (printed as one line, exit status 2)."""


def _cmd_simulate(args: argparse.Namespace) -> int:
    from handtrack.simulate.session import simulate_session

    out = simulate_session(
        args.outdir,
        args.seed,
        hand=args.hand,
        noise_mm=args.noise_mm,
        occlusion=args.occlusion,
        offset_mm=args.offset_mm if args.offset_mm is not None else (1.0 if args.population or args.arch else 0.3),
        compact=args.compact,
        population=args.population or args.arch,
        arch=args.arch,
        flexion=args.flexion,
    )
    print(
        f"simulated subject seed {args.seed} ({args.hand} hand) in {Path(args.outdir)}: "
        + ", ".join(p.name for p in out.values())
    )
    return 0


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="write a synthetic session with ground truth")
    p.add_argument("outdir")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--hand", choices=("right", "left"), default="right")
    p.add_argument("--noise-mm", type=float, default=0.4, help="marker noise SD per axis (mm)")
    p.add_argument("--occlusion", type=float, default=0.03, help="fraction of digit samples lost in bursts")
    p.add_argument(
        "--offset-mm", type=float, help="SD of each digit marker's fixed placement offset (mm; 0.3, population 1.0)"
    )
    p.add_argument(
        "--population",
        action="store_true",
        help="a subject of the population simulator (wider variation, some wrists outside the model)",
    )
    p.add_argument(
        "--arch",
        action="store_true",
        help="a population subject whose palm arches (4th/5th CMC flexion; implies --population)",
    )
    p.add_argument(
        "--flexion",
        action="store_true",
        help="also flexion.c3d: each finger flexed and extended in turn, as fast as real flexion trials",
    )
    p.add_argument("--compact", action="store_true", help="gzip the angle truth and omit the positions truth")
    p.set_defaults(func=_cmd_simulate)


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from handtrack.calibration.calibrate import calibrate
    from handtrack.calibration.subject import Subject
    from handtrack.io import read_trial
    from handtrack.io.labels import load_label_map
    from handtrack.io.markerdata import common_marker_set

    mapping = load_label_map(args.labels)
    trials = common_marker_set([read_trial(p, rate_hz=args.rate) for p in args.trials], mapping)
    for note in dict.fromkeys(n for t in trials for n in t.notices):
        print(f"notice: {note}")
    if args.estimate_thickness:
        from handtrack.calibration.subject import SubjectError
        from handtrack.calibration.thickness import with_estimated_thicknesses
        from handtrack.disk.jsonfile import read_json

        try:
            subject = with_estimated_thicknesses(read_json(Path(args.subject), "subject file", SubjectError), trials)
        except SubjectError as exc:
            raise SubjectError(f"{args.subject}: {exc}") from None
        print(f"thicknesses estimated, not measured: {', '.join(subject.extra['thickness_estimated']['labels'])}")
    else:
        subject = Subject.load(args.subject)
    result = calibrate(subject, trials) if args.frames is None else calibrate(subject, trials, max_frames=args.frames)
    print(result.report.text())
    print(f"{result.frames_used} of {result.frames_total} frames used for the model fit")
    if result.report.verdict == "fail" and not args.force:
        names = "; ".join(c.item for c in result.report.failures())
        raise CommandError(f"calibration failed ({names}); {args.output} not written (--force writes it anyway)")
    model = result.model
    if result.report.verdict == "fail":  # --force: the model records that it was forced
        from dataclasses import replace

        from handtrack.calibration.quality import acceptance_line, accepted_despite_failure

        model = replace(model, meta=accepted_despite_failure(model.meta, "forced (--force on the command line)", "cli"))
        print(acceptance_line(model.meta))
    if args.labels:  # remembered so that `track` can say which map the trials need
        from dataclasses import replace

        model = replace(model, meta=model.meta | {"label_map": str(args.labels)})
    model.save(args.output)
    print(f"wrote {args.output} (quality: {result.report.verdict})")
    return 0


def _add_calibrate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="fit the subject's hand model from calibration trial(s)")
    p.add_argument("subject", metavar="SUBJECT.json")
    p.add_argument("trials", nargs="+", metavar="CALIBRATION_TRIAL")
    p.add_argument("-o", "--output", required=True, metavar="MODEL.json")
    p.add_argument("--labels", metavar="MAP.json", help="label map {their label: our label}")
    p.add_argument("--rate", type=float, help="sampling rate (Hz) for CSV files without a time column")
    p.add_argument("--force", action="store_true", help="write the model even when the quality verdict is fail")
    p.add_argument(
        "--estimate-thickness",
        action="store_true",
        help="thicknesses missing from the subject file are estimated from hand size (flagged as estimates)",
    )
    p.add_argument(
        "--frames",
        type=_at_least(20, "--frames"),
        metavar="N",
        help="fit the model over at most N of the trial's frames (default: the calibration's own, "
        "core/calibration/calibrate.CALIBRATION_FRAMES); fewer is faster and less accurate",
    )
    p.set_defaults(func=_cmd_calibrate)


def _at_least(low: int, name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} takes a whole number, not {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{name} must be at least {low} frames, not {value}")
        return value

    return parse


def _tracker_options(args: argparse.Namespace):
    from handtrack.tracking.options import options_from_args

    return options_from_args(args)


def _cmd_track(args: argparse.Namespace) -> int:
    from handtrack.io.labels import load_label_map
    from handtrack.io.markerdata import TrialFormatError
    from handtrack.model.params import HandModel

    model = HandModel.load(args.model)
    mapping = load_label_map(args.labels)
    try:
        return _track(args, model, mapping)
    except TrialFormatError as exc:
        used = model.meta.get("label_map")
        if used and not args.labels and "missing required marker label" in str(exc):
            raise TrialFormatError(f"{exc} (the model was calibrated with --labels {used})") from None
        raise


def _track(args: argparse.Namespace, model, mapping: dict[str, str]) -> int:
    from handtrack.tracking.files import jobs_for, track_many, track_to_files

    options = _tracker_options(args)
    jobs = jobs_for(args.trial, args.output, args.positions, args.sd, args.mot, args.smooth, args.rate)
    if len(jobs) == 1:
        print("\n".join(track_to_files(model, jobs[0], options, mapping)))
        return 0
    failed = 0
    for job, ok, lines in track_many(model, jobs, options, mapping, args.jobs):
        if ok:
            print("\n".join(f"{Path(job.trial).name}: {line}" for line in lines), flush=True)
        else:
            failed += 1
            print(f"handtrack: error: {lines[0]}", file=sys.stderr, flush=True)
    print(f"{len(jobs) - failed} of {len(jobs)} trials tracked")
    return 2 if failed else 0


def _add_track_options(p: argparse.ArgumentParser) -> None:
    from handtrack.tracking.options import add_option_flags

    add_option_flags(p)


def _add_track(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("track", help="track a trial with the EKF")
    p.add_argument("model", metavar="MODEL.json")
    p.add_argument("trial", metavar="TRIAL", nargs="+", help="one trial, or several (then -o names a folder)")
    p.add_argument("-o", "--output", required=True, metavar="ANGLES.csv")
    p.add_argument(
        "-j", "--jobs", type=int, help="with several trials: processes to run them on (default: one per core)"
    )
    p.add_argument("--positions", metavar="POSITIONS.csv")
    p.add_argument("--mot", metavar="MOTION.mot", help="also write the angles as an OpenSim motion file (degrees)")
    p.add_argument("--sd", metavar="SD.csv", help="also write the standard deviation of every angle, frame by frame")
    p.add_argument("--smooth", action="store_true", help="add an RTS backward pass, bridging hidden-tip gaps (offline)")
    p.add_argument("--labels", metavar="MAP.json")
    p.add_argument("--rate", type=float, help="sampling rate (Hz) for CSV files without a time column")
    _add_track_options(p)
    p.set_defaults(func=_cmd_track)


def _cmd_stream(args: argparse.Namespace) -> int:
    from handtrack.io import read_trial
    from handtrack.streaming.replay import replay

    data = read_trial(args.trial, rate_hz=args.rate)
    name = args.name or f"HandTrack replay {Path(args.trial).stem}"
    print(
        f"streaming {name!r} (MoCap, {len(data.labels)} markers, {data.rate_hz * args.rate_scale:g} Hz, "
        f"{data.n_frames} frames{', looping' if args.loop else ''}); Ctrl-C stops",
        flush=True,
    )
    late: list[float] = []
    try:
        sent = replay(data, name, args.rate_scale, args.loop, wait_for_consumer_s=args.wait_consumer, lateness_ms=late)
    except KeyboardInterrupt:
        sent = len(late)
    import numpy as np

    lateness = f" (left {np.median(late):.2f} ms late in median, p99 {np.percentile(late, 99):.2f} ms)" if late else ""
    print(f"sent {sent} samples{lateness}")
    return 0


def _add_stream(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stream", help="replay a trial file as a live LSL MoCap stream at its real rate")
    p.add_argument("trial", metavar="TRIAL")
    p.add_argument("--rate-scale", type=float, default=1.0, help="play faster (>1) or slower (<1) than recorded")
    p.add_argument("--name", help="LSL stream name (default: 'HandTrack replay <trial>')")
    p.add_argument("--loop", action="store_true", help="start again at the end until stopped")
    p.add_argument(
        "--wait-consumer",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="wait this long for a receiver before the first sample, so none is missed (0: start at once)",
    )
    p.add_argument("--rate", type=float, help="sampling rate (Hz) for CSV files without a time column")
    p.set_defaults(func=_cmd_stream)


def _cmd_live(args: argparse.Namespace) -> int:
    from handtrack.io.labels import load_label_map
    from handtrack.model.params import HandModel
    from handtrack.streaming.headless import LiveJob, run_live

    model = HandModel.load(args.model)
    status = None
    if args.status_json:
        import json

        def status(d: dict) -> None:
            print(json.dumps(d), flush=True)

    def terminated(signum, frame):  # SIGTERM (a parent app stopping us) stops as Ctrl-C does
        raise KeyboardInterrupt

    import signal

    signal.signal(signal.SIGTERM, terminated)
    job = LiveJob(
        args.output,
        args.positions,
        args.stream,
        args.duration,
        _tracker_options(args),
        load_label_map(args.labels),
        args.record,
        None if args.no_publish else args.publish,
        args.wait,
        overwrite=args.overwrite,
        sd_csv=args.sd,
    )
    summary = run_live(model, job, status)
    if status is not None:
        status({"event": "summary", "samples": summary.samples, "tracked": summary.tracked} | summary.latency)
    print(summary.text())
    return 0


def _add_live(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("live", help="track a live LSL marker stream and write the CSVs row by row")
    p.add_argument("model", metavar="MODEL.json")
    p.add_argument("-o", "--output", required=True, metavar="ANGLES.csv")
    p.add_argument("--positions", metavar="POSITIONS.csv")
    p.add_argument("--stream", metavar="NAME", help="stream name (default: the first stream of type MoCap)")
    p.add_argument("--sd", metavar="SD.csv", help="also write the standard deviation of every angle, row by row")
    p.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this long (default: stream end)")
    p.add_argument("--labels", metavar="MAP.json")
    p.add_argument("--record", metavar="RECORDING.c3d", help="also record the raw stream (recovered after a crash)")
    p.add_argument("--publish", default="HandTrack joint angles", help="name of the JointAngles LSL outlet")
    p.add_argument("--no-publish", action="store_true", help="do not publish the joint angles over LSL")
    p.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the stream to appear")
    p.add_argument("--status-json", action="store_true", help="print a JSON status line every second (for the GUI)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace existing output files (never needed for a killed run's files: they are recovered first)",
    )
    _add_track_options(p)
    p.set_defaults(func=_cmd_live)


REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = [
    _add_simulate,
    _add_calibrate,
    _add_track,
    _add_stream,
    _add_live,
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="handtrack", description="Whole-hand kinematics from surface markers (EKF).")
    parser.add_argument("--version", action="version", version=f"handtrack {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for register in REGISTRARS:
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (CommandError, ValueError, OSError, InterruptedError, TimeoutError) as exc:
        msg = " ".join(str(exc).split())  # one line
        print(f"handtrack: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("handtrack: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
