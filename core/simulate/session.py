"""Write a whole synthetic session (subject, trials, ground truth) to a folder."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

from handtrack.calibration.subject import Subject
from handtrack.io.c3d import write_c3d
from handtrack.io.markerdata import MarkerData
from handtrack.io.results import write_angles_csv, write_positions_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import ARCH, MARKER_LABELS, N_MARKERS, POSITION_POINTS
from handtrack.simulate.population import (
    along_offsets,
    along_rng,
    arch_rng,
    lateral_offsets,
    placement_rng,
    population_subject,
    soft_tissue_shift,
    sta_rng,
    true_points,
)
from handtrack.simulate.subject import make_subject
from handtrack.simulate.trials import (
    RATE_HZ,
    Contact,
    arch_motion,
    calibration_trajectory,
    flexion_trajectory,
    grasp_trajectory,
    observe,
    pinch_trajectory,
)

TRIALS = ("calibration", "pinch", "grasp")


def subject_of(model) -> Subject:
    return Subject(
        model.subject,
        model.hand,
        model.bracelet_length_mm,
        model.bracelet_width_mm,
        dict(model.thickness_mm),
        model.marker_height_mm,
    )


def write_contacts(path: Path, contacts: list[Contact], rate_hz: float) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["digit", "start_frame", "end_frame", "start_s", "end_s", "distance_mm"])
        for c in contacts:
            w.writerow(
                [
                    c.digit,
                    c.start_frame,
                    c.end_frame,
                    f"{c.start_frame / rate_hz:.6f}",
                    f"{c.end_frame / rate_hz:.6f}",
                    f"{c.distance_mm:.6f}",
                ]
            )


def read_contacts(path: str | Path) -> list[Contact]:
    with Path(path).open() as fh:
        return [
            Contact(r["digit"], int(r["start_frame"]), int(r["end_frame"]), float(r["distance_mm"]))
            for r in csv.DictReader(fh)
        ]


def simulate_session(
    outdir: str | Path,
    seed: int,
    hand: str = "right",
    noise_mm: float = 0.4,
    occlusion: float = 0.03,
    calibration_s: float = 30.0,
    compact: bool = False,
    offset_mm: float = 0.3,
    population: bool = False,
    arch: bool = False,
    tips_first: bool = False,
    soft_tissue: float = 0.0,
    along_mm: float = 0.0,
    flexion: bool = False,
) -> dict[str, Path]:
    """Simulate subject ``seed`` and write ``subject.json``, three C3D trials (four with ``flexion``) and ``truth/``.

    ``population``: a subject of ``core.simulate.population`` (pass ``offset_mm`` = its 1 mm) instead
    of the sample session's narrower simulator, whose markers sit ``offset_mm`` off in all three axes, placed once
    for the session (the calibration trial's draw; before, each trial drew a placement of its own). ``tips_first``: occlusions as a real grasping recording
    loses markers (``trials.occlusion_shares``: mostly fingertips, the thumb's above all, in longer gaps)
    instead of evenly over the digit markers. ``soft_tissue`` (population only): the skin slide of the digit
    markers (``population.soft_tissue_shift``) at that multiple of ``population.STA_MM_PER_RAD``; 0: none.
    ``along_mm`` (population only): the joint markers placed off their joints along the digit, that SD
    (``population.along_offsets``); 0: none. ``flexion``: also ``flexion.c3d``, each finger flexed and extended in
    turn at the speed of the real Qualisys flexion trials (``trials.flexion_trajectory``; its own draws, so the
    other trials stay as they are without it).

    ``truth/`` holds ``model.json`` (the true hand model) and, per trial, ``<trial>_angles.csv``,
    ``<trial>_positions.csv`` (interfaces.md columns) and ``<trial>_missing.csv``;
    ``pinch_contacts.csv`` lists the contact intervals. ``compact`` (for the bundled sample)
    writes the angle truth gzipped and leaves out the positions truth, which the same seed
    regenerates exactly.
    """
    out = Path(outdir)
    truth_dir = out / "truth"
    truth_dir.mkdir(parents=True, exist_ok=True)
    dev_offset = 0.0
    if population:  # core.simulate.population: wider variation, some hands outside the model family
        model, dev_offset = population_subject(seed, hand, arch=arch)
    else:
        model = make_subject(seed, hand)
    kin = HandKinematics(model)
    rng = np.random.default_rng(seed + 1000)
    subject_of(model).save(out / "subject.json")
    model.save(truth_dir / "model.json")
    pinch, contacts = pinch_trajectory(kin, rng)
    trajectories = {
        "calibration": calibration_trajectory(rng, calibration_s),
        "pinch": pinch,
        "grasp": grasp_trajectory(rng),
    }
    if flexion:
        trajectories["flexion"] = flexion_trajectory(np.random.default_rng(seed + 3000))
    written = {"subject": out / "subject.json"}
    if model.arch is not None:  # the palm cups with the ring and little fingers (its own draws)
        arng = arch_rng(seed)
        for name, q in trajectories.items():  # the calibration starts with the palm flat for 2 s
            q[:, ARCH] = arch_motion(q, arng, flat_s=2.0 if name == "calibration" else 0.0)
    placement: dict = {}  # the sample's markers are placed once for the session (observe's ``placement``)
    for name, q in trajectories.items():
        if population:  # placement errors across the digit, fixed on the skin; the hand may be outside the model
            truth = true_points(kin, q, dev_offset)
            obs, truth = observe(kin, q, rng, noise_mm=noise_mm, offset_mm=0.0, occlusion=occlusion, truth=truth,
                                 tips_first=tips_first)  # fmt: skip
            obs += lateral_offsets(kin, truth, placement_rng(seed), offset_mm)
            if soft_tissue > 0:
                obs += soft_tissue_shift(kin, q, truth, sta_rng(seed), soft_tissue)
            if along_mm > 0:
                obs += along_offsets(kin, truth, along_rng(seed), along_mm)
        else:
            obs, truth = observe(kin, q, rng, noise_mm=noise_mm, offset_mm=offset_mm, occlusion=occlusion,
                                 tips_first=tips_first, placement=placement)  # fmt: skip
        n_missing = (~np.isfinite(obs).all(axis=2)).sum(axis=1)
        data = MarkerData(MARKER_LABELS, RATE_HZ, obs, str(out / f"{name}.c3d"))
        write_c3d(data, out / f"{name}.c3d")
        suffix = ".csv.gz" if compact else ".csv"
        write_angles_csv(truth_dir / f"{name}_angles{suffix}", q, RATE_HZ, n_missing, arch_ratio=kin.model.arch_ratio)
        if not compact:
            write_positions_csv(truth_dir / f"{name}_positions.csv", truth[:, N_MARKERS:], RATE_HZ, precision=6)
        written[name] = out / f"{name}.c3d"
        if name == "pinch" and model.arch is not None:
            # the postures were solved on a flat palm; the arch added since moves the ring and little tips off
            # each other: the truth is the distance the hand then really holds (mean over the contact)
            tips = [N_MARKERS + POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
            contacts = [
                replace(c, distance_mm=float(np.mean(np.linalg.norm(
                    truth[c.start_frame : c.end_frame, tips[0]] - truth[c.start_frame : c.end_frame, tips["TIMRL".index(c.digit)]],
                    axis=1))))
                for c in contacts
            ]  # fmt: skip
    write_contacts(truth_dir / "pinch_contacts.csv", contacts, RATE_HZ)
    return written
