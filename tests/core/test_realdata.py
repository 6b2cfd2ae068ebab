"""Real exports from other labs (tests/data/realdata, copied unchanged from ../shared/realdata with their
attribution): each loads with the right labels, rate and units without the user naming the format; the
Qualisys trials (anatomical forearm markers, palm markers, no thicknesses) calibrate and track.

The figures for all six trials come from ``benchmarks/eval_realdata.py``; the tests here hold the
ones that do hold, on the two fastest trials to calibrate (a finger's and the thumb's)."""

from __future__ import annotations

import filecmp
import functools
from pathlib import Path

import numpy as np
import pytest

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.thickness import with_estimated_thicknesses
from handtrack.geometry.rigid import marker_flexion_deg
from handtrack.geometry.rootframe import placement_groups
from handtrack.io import read_trial
from handtrack.io.labels import load_label_map
from handtrack.io.markerdata import MarkerData
from handtrack.io.results import read_angles_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import MARKER_LABELS, POSITION_POINTS, STATE_INDEX, MarkerSet
from handtrack.model.params import HandModel
from handtrack.tracking.api import track

DATA = Path(__file__).resolve().parents[1] / "data" / "realdata"
SHARED = Path(__file__).resolve().parents[3] / "shared" / "realdata"
QUALISYS = sorted((DATA / "qualisys-hand-flexion").glob("*.csv"))
QUALISYS_LABELS = (
    tuple(f"FT{i}" for i in range(1, 6))
    + tuple(f"DP{i}" for i in range(2, 6))
    + tuple(f"PP{i}" for i in range(2, 6))
    + ("IP",)
    + tuple(f"MP{i}" for i in range(1, 6))
    + ("CMC1", "CMC2", "CMC5", "RS", "US", "EM", "EL")
)
GLOVE_LABELS = (
    "hand_top", "hand_left", "hand_right", "thumb_tip", "thumb_middle", "little_tip", "little_middle",
    "ring_tip", "ring_middle", "middle_middle", "middle_tip", "index_tip", "index_middle", "right_elbow",
    "back_top", "back_left", "back_right", "right_shoulder", "pillow_top", "pillow_left", "pillow_right",
)  # fmt: skip


def _dist(data, a, b, percentile: float = 50.0):
    """The distance between two markers over the trial: its median, or another percentile of it."""
    pa, pb = data.points[:, data.labels.index(a)], data.points[:, data.labels.index(b)]
    return float(np.nanpercentile(np.linalg.norm(pa - pb, axis=1), percentile))


def test_the_copies_are_the_shared_files():
    if not SHARED.is_dir():
        pytest.skip("../shared/realdata is not beside this clone")
    for sub in ("qualisys-hand-flexion", "qtm-tsv-glove"):
        names = sorted(p.name for p in (SHARED / sub).iterdir())
        assert sorted(p.name for p in (DATA / sub).iterdir()) == names
        assert all(filecmp.cmp(SHARED / sub / n, DATA / sub / n, shallow=False) for n in names)
    more = "qualisys-hand-flexion-more"  # one file of it is copied
    assert all(filecmp.cmp(SHARED / more / p.name, p, shallow=False) for p in (DATA / more).iterdir())


@pytest.mark.parametrize("path", QUALISYS, ids=lambda p: p.stem)
def test_qualisys_tab_separated_csv(path):
    data = read_trial(path)  # '.csv' that is really tab-separated: sniffed, not named
    assert data.labels == QUALISYS_LABELS
    assert data.rate_hz == pytest.approx(150.0, abs=0.2)  # time column steps 0.00667 s
    assert data.meta["format"] == "table (tab-separated)"
    # units: mm. Index MCP->tip marker distance of an adult hand is 80-110 mm; styloid markers 30-80 mm apart (39-53 seen)
    assert 80 < _dist(data, "MP2", "FT2") < 110
    assert 30 < _dist(data, "RS", "US") < 80
    assert np.isfinite(data.points).all(axis=2).mean() > 0.99
    mapped = data.select(MARKER_LABELS[4:], load_label_map(Path("resources/label_maps/qualisys-ganguly-2021.json")))
    assert mapped.labels == MARKER_LABELS[4:]  # all 20 digit markers of our protocol are there


def test_qtm_tsv_export():
    data = read_trial(DATA / "qtm-tsv-glove" / "recording.tsv")
    assert data.labels == GLOVE_LABELS
    assert data.rate_hz == 100.0 and data.n_frames == 6000 and data.meta["format"] == "qtm-tsv"
    assert data.meta["time_stamp"].startswith("2021-08-26")
    assert int((~np.isfinite(data.points[:, data.labels.index("thumb_tip")]).all(axis=1)).sum()) == 493
    assert 50 < _dist(data, "hand_top", "index_tip") < 250  # mm, not m


def test_format_is_found_by_content_not_ending(tmp_path):
    (tmp_path / "export.dat").write_bytes((DATA / "qtm-tsv-glove" / "recording.tsv").read_bytes())
    assert read_trial(tmp_path / "export.dat").meta["format"] == "qtm-tsv"
    (tmp_path / "trial.txt").write_bytes(QUALISYS[0].read_bytes())
    assert read_trial(tmp_path / "trial.txt").labels == QUALISYS_LABELS


QUALISYS_MAP = Path(__file__).resolve().parents[2] / "resources" / "label_maps" / "qualisys-ganguly-2021.json"


def _mapped(name: str):
    return read_trial(DATA / "qualisys-hand-flexion" / f"{name}_trial0.csv").select(
        label_map=load_label_map(QUALISYS_MAP)
    )


def test_the_six_trials_are_four_marker_placements():
    """The forearm markers' spacing changes between trials (EM-EL 66-78 mm, RS-US 39-53 mm): placed anew."""
    names = [p.stem.removesuffix("_trial0") for p in QUALISYS]
    trials = [_mapped(n) for n in names]
    assert trials[0].labels == MarkerSet(("RS", "US", "EM", "EL"), ("CMC2", "CMC5")).labels
    groups = [[names[i] for i in g] for g in placement_groups([t.points[:, :4] for t in trials])]
    assert sorted(groups) == sorted(
        [["Index_flexion", "Pinky_flexion", "Ring_flexion"], ["Middle_flexion"], ["Thumb_abduction"], ["Thumb_flexion"]]
    )


def test_trials_of_one_placement_share_their_digit_markers_too():
    """The placement groups come from the forearm markers alone; the digit markers say the same. Within the group of
    three, the spacing of each digit's distal markers and of the palm markers to the knuckles (10th percentile over
    the trial: the straightest pose) agrees within 1 mm (measured 0.09-0.84); against each other group some pair
    differs by over 2 mm (measured 7.6-12.2): the digit markers were placed anew with the forearm's."""
    pairs = [(f"{d}_{a}", f"{d}_{b}") for d in "IMRL" for a, b in (("PIP", "DIP"), ("DIP", "TIP"))]
    pairs += [("T_IP", "T_TIP"), ("CMC2", "I_MCP"), ("CMC5", "L_MCP")]

    def spacing(name):
        t = _mapped(name)
        return np.array([_dist(t, a, b, 10.0) for a, b in pairs])

    group = [spacing(n) for n in ("Index_flexion", "Pinky_flexion", "Ring_flexion")]
    assert np.ptp(group, axis=0).max() < 1.0, np.ptp(group, axis=0).round(2)
    for other in ("Middle_flexion", "Thumb_abduction", "Thumb_flexion"):
        assert np.abs(spacing(other) - group[0]).max() > 2.0, other


@functools.cache
def _calibrated(name: str):
    """The trial calibrated on itself with estimated thicknesses (once per name: two tests use Middle_flexion)."""
    data = _mapped(name)
    return calibrate(with_estimated_thicknesses({"subject": "ganguly2021", "hand": "right"}, [data]), [data])


@pytest.mark.parametrize(
    "name, moving, joint", [("Middle_flexion", "M", "M_PIP_flex"), ("Thumb_abduction", "T", "T_MCP_flex")]
)
def test_real_trial_calibrates_and_tracks(name, moving, joint):
    data = _mapped(name)
    cal = _calibrated(name)
    rigid = next(c for c in cal.report.checks if c.item.startswith("forearm markers rigid"))
    assert rigid.verdict == "pass"  # the styloid and epicondyle markers keep one shape within a trial
    result = track(cal.model, data)
    assert np.isfinite(result.states).all()  # zero frames lost
    kin = HandKinematics(cal.model)
    err = np.linalg.norm(kin.points_many(result.states)[:, : kin.n_markers] - data.points, axis=2)
    for d in "TIMRL":
        rms = float(np.sqrt(np.nanmean(err[:, list(cal.model.marker_set.digit_rows(d))] ** 2)))
        assert rms < 3.0, (d, rms)  # the model's markers within 3 mm RMS of the measured ones
    # the moving digit's tracked flexion follows the plain angle between its marker lines
    geometric = marker_flexion_deg(data.points, data.labels, moving, "right")[joint]
    tracked = np.degrees(result.states[:, STATE_INDEX[joint]])
    assert np.ptp(np.percentile(tracked, [2, 98])) > 30.0  # it did move
    assert np.corrcoef(tracked, geometric)[0, 1] > 0.95


def test_command_line_on_a_real_trial(tmp_path, capsys):
    """The CLI path a lab would take: no calipers, a label map with forearm markers, --force past the
    single-digit coverage fail; track needs the same map and says so when it is left out."""
    from handtrack.cli import main

    trial = DATA / "qualisys-hand-flexion" / "Middle_flexion_trial0.csv"
    subject = tmp_path / "subject.json"
    subject.write_text('{"subject": "G01", "hand": "right"}')
    model = tmp_path / "MODEL.json"
    args = ["calibrate", str(subject), str(trial), "-o", str(model), "--labels", str(QUALISYS_MAP)]
    assert main(args + ["--estimate-thickness", "--force", "--frames", "240"]) == 0  # the path, not the fit
    out = tmp_path / "angles.csv"
    assert main(["track", str(model), str(trial), "-o", str(out)]) == 2
    assert "calibrated with --labels" in capsys.readouterr().err and not out.exists()
    assert main(["track", str(model), str(trial), "-o", str(out), "--labels", str(QUALISYS_MAP)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + 695 and all(line.split(",")[2] for line in lines[1:])  # every frame tracked


def test_a_trial_without_one_forearm_marker_is_calibrated_and_tracked(tmp_path, capsys):
    """Middle_flexion_trial1 has no EL column at all: three forearm markers remain, so it is a notice."""
    from handtrack.cli import main

    trial = DATA / "qualisys-hand-flexion-more" / "Middle_flexion_trial1.csv"
    assert "EL" not in read_trial(trial).labels
    subject = tmp_path / "subject.json"
    subject.write_text('{"subject": "G01", "hand": "right"}')
    model = tmp_path / "MODEL.json"
    args = ["calibrate", str(subject), str(trial), "-o", str(model), "--labels", str(QUALISYS_MAP)]
    assert main(args + ["--estimate-thickness", "--force", "--frames", "240"]) == 0  # the notice, not the fit
    out = capsys.readouterr().out
    assert f"notice: {trial}: marker EL is not in the file; left out of the marker set" in out
    assert HandModel.load(model).marker_set.root == ("RS", "US", "EM")
    angles = tmp_path / "angles.csv"
    assert main(["track", str(model), str(trial), "-o", str(angles), "--labels", str(QUALISYS_MAP)]) == 0
    rows = read_angles_csv(angles)
    assert len(rows) == read_trial(trial).n_frames and np.isfinite(rows[:, 2:31]).all()  # zero frames lost


def test_a_model_with_four_forearm_markers_tracks_a_file_that_lost_one():
    """The same trial with and without its EL column: the root frame from 3 markers gives the same hand."""
    data = _mapped("Middle_flexion")
    model = _calibrated("Middle_flexion").model
    keep = [i for i, lab in enumerate(data.labels) if lab != "EL"]
    raw = MarkerData(tuple(data.labels[i] for i in keep), data.rate_hz, data.points[:, keep], "no-EL")
    lost = raw.select(model.marker_set.labels)
    assert lost.notices == ["no-EL: marker EL is not in the file; tracked without it (its role has enough markers)"]
    full, without = track(model, data), track(model, lost)
    kin = HandKinematics(model)
    tips = [kin.n_markers + POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
    gap = np.linalg.norm(kin.points_many(full.states)[:, tips] - kin.points_many(without.states)[:, tips], axis=2)
    assert np.isfinite(without.states).all()
    assert np.sqrt(np.mean(gap**2)) < 1.0  # mm: the fingertips agree within a millimetre RMS


def test_a_real_right_hand_mirrored_is_the_same_left_hand():
    """The real trial reflected through the lab's x (a left hand's recording) and calibrated as a left hand gives
    the mirror image of the right hand's: the same angles and positions, the same report, to rounding. The
    simulator's hands are mirrored in the model itself; this holds the whole pipeline (label map, anatomical
    forearm frame, handedness, calibration and tracking) to it on real markers."""
    data = _mapped("Middle_flexion")
    right = _calibrated("Middle_flexion")
    mirror = np.array([-1.0, 1.0, 1.0])
    left_data = MarkerData(data.labels, data.rate_hz, data.points * mirror, data.source, data.first_frame)
    subject = with_estimated_thicknesses({"subject": "ganguly2021", "hand": "left"}, [left_data])
    left = calibrate(subject, [left_data])
    assert left.model.hand == "left"
    assert [(c.item, c.verdict) for c in left.report.checks] == [(c.item, c.verdict) for c in right.report.checks]
    r_res, l_res = track(right.model, data), track(left.model, left_data)
    np.testing.assert_allclose(l_res.states[:, 6:], r_res.states[:, 6:], atol=1e-9)  # rad: every joint angle
    r_pts = HandKinematics(right.model).points_many(r_res.states)
    l_pts = HandKinematics(left.model).points_many(l_res.states)
    np.testing.assert_allclose(l_pts, r_pts * mirror, atol=1e-6)  # mm: every marker, joint centre and tip
