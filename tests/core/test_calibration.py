"""Calibration against the simulator's ground truth, and its handling of bad input."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handtrack.calibration.calibrate import CalibrationError, calibrate
from handtrack.calibration.subject import Subject, SubjectError
from handtrack.cli import main
from handtrack.io import write_trial
from handtrack.io.markerdata import MarkerData
from handtrack.model.kinematics import HandKinematics, rotvec_matrix
from handtrack.model.layout import DIGIT_NAMES, DIGITS, MARKER_INDEX, N_MARKERS, STATE_INDEX
from tests.core.helpers import calibration_case

JOINT_ROWS = slice(N_MARKERS + 1, None)  # every joint centre and fingertip centre (not the wrist)


@pytest.fixture(scope="module", params=[(11, "right"), (12, "right"), (13, "left")], ids=lambda p: f"seed{p[0]}-{p[1]}")
def calibrated(request):
    seed, hand = request.param
    subject, trial, truth, q = calibration_case(seed, hand)
    return calibrate(subject, [trial]), truth, q


def test_joint_centres_within_2mm(calibrated):
    """Joint centres of the calibrated model vs the true model, posed alike, in the palm frame.

    Finger angles mean the same in both models (same zero convention), so both are posed at the
    true angles of every frame used. A spherical TM joint's rest frame is a free choice (a gauge),
    so the thumb is posed at the true angles plus the constant offset between the two models'
    TM angles (mean of fitted minus true over the frames); MCP and IP are hinges, no offset.
    """
    res, truth, q_true = calibrated
    rms_per_joint = _joint_rms(res, truth, q_true)
    assert rms_per_joint.max() < 2.0, rms_per_joint.round(2)


def _joint_rms(res, truth, q_true) -> np.ndarray:
    """RMS distance (mm) of each joint and fingertip centre of the calibrated model from the true one, both posed
    at the true angles of the frames used (the thumb's TM at the two models' mean offset, its rest frame a gauge)."""
    q = q_true[res.frame_index].copy()
    q[:, :8] = 0.0  # root and wrist at zero: the palm frame
    q_cal = q.copy()
    tm = [STATE_INDEX[n] for n in ("T_TM_flex", "T_TM_abd", "T_TM_rot")]
    q_cal[:, tm] += np.mean(res.angles_rad[:, np.array(tm) - 6] - q_true[res.frame_index][:, tm], axis=0)
    est = HandKinematics(res.model).points_many(q_cal)[:, JOINT_ROWS]
    true = HandKinematics(truth).points_many(q)[:, JOINT_ROWS]
    return np.sqrt(np.mean(np.sum((est - true) ** 2, axis=2), axis=0))


@pytest.mark.parametrize("seed,hand", [(21, "right"), (22, "left")])
def test_markers_higher_than_the_subject_file_says_are_found_from_the_joints_motion(seed, hand):
    """The subject file leaves the markers' height out (0; the simulated markers sit 2 mm above the skin): each
    digit's fitted depth takes it up, from the trial, and the joint and fingertip centres land where they are.

    Tolerance: the correction is to within a third of the 2 mm error; the centres as good as with the right height.
    """
    subject, trial, truth, q = calibration_case(seed, hand)
    assert truth.marker_height_mm == 2.0
    res = calibrate(replace(subject, marker_height_mm=0.0), [trial])
    for d in DIGITS:
        depth = res.model.marker_depth_mm[f"{d}_TIP"]
        assert abs(depth - 2.0) < 0.7, (d, depth)
    rms_per_joint = _joint_rms(res, truth, q)
    assert rms_per_joint.max() < 2.0, rms_per_joint.round(2)
    trial_note = next(n for n in res.report.notes if n.startswith("from the trial"))
    assert all(f"{d} +" in trial_note for d in DIGITS), trial_note


def test_link_lengths_within_2mm(calibrated):
    """Each link within 2 mm of the truth. It was 1 mm while every joint was taken to lie under its marker. With
    each joint marker's offset along the digit fitted (``marker_along_mm``), a link trades a little against the
    offsets of the markers at its ends: seed 13 left's middle DIP-tip link comes out 1.6 mm short against its DIP
    marker's -1.7 mm. Over 20 population hands (seeds 0-9, both hands) the worst link was 1.27 mm with the fit and
    0.32 mm without; with the joint markers placed 1 mm SD off their joints along the digit, 1.21 mm with it and
    3.16 mm without (117 of 300 links over 1 mm)."""
    res, truth, _ = calibrated
    for d in DIGITS:
        np.testing.assert_allclose(res.model.digits[d].lengths_mm, truth.digits[d].lengths_mm, atol=2.0, err_msg=d)


def test_wrist_centre_within_3mm(calibrated):
    res, truth, _ = calibrated
    # bracelet_centre_mm is the bracelet centre seen from the wrist centre: same vector both ways
    assert np.linalg.norm(np.subtract(res.model.bracelet_centre_mm, truth.bracelet_centre_mm)) < 3.0


def test_mcp_abduction_axes_within_5deg(calibrated):
    res, truth, _ = calibrated
    for d in "IMRL":
        za = rotvec_matrix(res.model.digits[d].base_rotvec)[:, 2]
        zb = rotvec_matrix(truth.digits[d].base_rotvec)[:, 2]
        assert np.degrees(np.arccos(np.clip(za @ zb, -1, 1))) < 5.0, d
        np.testing.assert_allclose(res.model.digits[d].base_mm, truth.digits[d].base_mm, atol=2.0, err_msg=d)


def test_good_trial_passes(calibrated):
    res, _, _ = calibrated
    assert res.report.verdict in ("pass", "warn"), res.report.text()
    assert res.model.meta["quality"]["verdict"] == res.report.verdict


def _roll_sd(report) -> dict[str, float]:
    """The report's roll SD per finger name (``checks.reported_rolls``)."""
    from handtrack.calibration.checks import reported_rolls

    return {n: c.value for n, c in reported_rolls(report.checks).items()}


def test_each_fingers_roll_is_reported_with_an_sd_that_covers_its_true_error(calibrated):
    """The report gives each finger's roll (its flexion axes turned about its length, the calibration's weakest
    parameter) the fit's SD, and the true roll error lies within it. Tolerance: 3.5 SD; over 20 population hands
    (``benchmarks/tip_error_parts.py 10``) the true error over the SD was 0.86-1.25 RMS per finger, 2.68 at worst.
    A full trial pins it to well under the check's 0.6 deg."""
    res, truth, _ = calibrated
    sd = _roll_sd(res.report)
    assert set(sd) == {DIGIT_NAMES[d] for d in "IMRL"}, res.report.text()
    for d in "IMRL":
        turn = rotvec_matrix(truth.digits[d].base_rotvec).T @ rotvec_matrix(res.model.digits[d].base_rotvec)
        error = np.degrees(Rotation.from_matrix(turn).as_rotvec()[1])  # about the rest frame's y, the length
        assert sd[DIGIT_NAMES[d]] < 0.6, (d, sd)
        assert abs(error) <= 3.5 * sd[DIGIT_NAMES[d]], (d, error, sd)


def test_a_finger_kept_straight_at_pip_and_dip_has_its_roll_told_less_well():
    """A finger bent at its MCP alone moves under a roll as under an abduction; only its curl and the markers'
    height over the joints tell them apart. With the little finger's PIP and DIP held straight through the trial its
    reported roll SD grows: measured 2.0-3.1x the other fingers' median on three subjects (seeds 21, 22 middle; 23
    little), so at least 1.75x."""
    little = {STATE_INDEX[f"L_{j}"]: 0.0 for j in ("PIP_flex", "DIP_flex")}
    subject, trial, _, _ = calibration_case(23, hold=little, duration_s=20)
    sd = _roll_sd(calibrate(subject, [trial]).report)
    assert sd["little"] >= 1.75 * np.median([sd[n] for n in ("index", "middle", "ring")]), sd


def test_finger_that_hardly_moves_fails_its_range_of_motion():
    ring = [STATE_INDEX[f"R_{j}"] for j in ("MCP_flex", "PIP_flex", "DIP_flex")]
    subject, trial, _, _ = calibration_case(21, freeze=tuple(ring), duration_s=20)
    report = calibrate(subject, [trial]).report
    failed = {c.item for c in report.failures()}
    assert {"ring MCP flex", "ring PIP flex", "ring DIP flex"} <= failed
    assert all("repeat the trial" in c.hint for c in report.failures() if c.item.startswith("ring"))
    assert not any(c.item.startswith("index") for c in report.failures())


def _swap(trial: MarkerData, a: str, b: str) -> MarkerData:
    pts = trial.points.copy()
    pts[:, [MARKER_INDEX[a], MARKER_INDEX[b]]] = pts[:, [MARKER_INDEX[b], MARKER_INDEX[a]]]
    return MarkerData(trial.labels, trial.rate_hz, pts, trial.source)


def test_swapped_labels_within_a_digit_are_named():
    subject, trial, _, _ = calibration_case(22, duration_s=12)
    report = calibrate(subject, [_swap(trial, "I_PIP", "I_DIP")]).report
    assert report.verdict == "fail"
    hints = " ".join(c.hint for c in report.failures())
    assert "I_PIP" in hints and "I_DIP" in hints


def test_swapped_labels_across_digits_fail_those_digits():
    subject, trial, _, _ = calibration_case(23, duration_s=12)
    report = calibrate(subject, [_swap(trial, "M_TIP", "R_TIP")]).report
    failed = " ".join(c.item for c in report.failures())
    assert report.verdict == "fail" and "middle" in failed and "ring" in failed
    assert "index" not in failed and "thumb" not in failed


def test_link_lengths_of_a_good_trial_pass_the_hand_size_check(calibrated):
    res, _, _ = calibrated
    rows = [c for c in res.report.checks if c.item.endswith("links vs hand size")]
    assert len(rows) == 5 and all(c.verdict == "pass" for c in rows), res.report.text()


def test_a_thumb_marker_placed_on_the_metacarpal_shaft_is_flagged_by_its_link_length():
    """The T_TM marker 12 mm distal of the joint, towards T_MCP (a marker on the metacarpal's shaft), in a trial
    that keeps the thumb still, as the real finger trials do: the model puts the TM under the marker, so the
    metacarpal comes out short by about as much (a real thumb's came out 30.5 mm where its other trials gave 44)."""
    thumb = tuple(STATE_INDEX[s] for s in ("T_TM_abd", "T_TM_rot", "T_TM_flex", "T_MCP_flex", "T_IP_flex"))
    subject, trial, truth, _ = calibration_case(24, freeze=thumb, duration_s=12)
    still = {c.item.split()[0]: c for c in calibrate(subject, [trial]).report.checks if "links vs hand size" in c.item}
    assert still["thumb"].verdict == "pass", still["thumb"].line()  # the still thumb alone is not flagged
    pts = trial.points.copy()
    tm, mcp = MARKER_INDEX["T_TM"], MARKER_INDEX["T_MCP"]
    along = pts[:, mcp] - pts[:, tm]
    pts[:, tm] += 12.0 * along / np.linalg.norm(along, axis=1, keepdims=True)
    res = calibrate(subject, [MarkerData(trial.labels, trial.rate_hz, pts, trial.source)])
    assert res.model.digits["T"].lengths_mm[0] < truth.digits["T"].lengths_mm[0] - 8.0
    rows = {c.item.split()[0]: c for c in res.report.checks if c.item.endswith("links vs hand size")}
    assert rows["thumb"].verdict == "warn" and rows["thumb"].value < 75.0
    assert "TM-MCP" in rows["thumb"].hint and "T_TM" in rows["thumb"].hint and "T_MCP" in rows["thumb"].hint
    assert all(rows[d].verdict == "pass" for d in ("index", "middle", "ring", "little"))


# --- the CLI: one-line errors, non-zero exit, no MODEL.json -------------------------------


@pytest.fixture(scope="module")
def cli_case(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    subject, trial, _, _ = calibration_case(31, duration_s=12)
    subject.save(d / "subject.json")
    write_trial(trial, d / "cal.c3d")
    short = MarkerData(trial.labels, trial.rate_hz, trial.points[:200], "short")
    write_trial(short, d / "short.c3d")
    dead = trial.points.copy()
    dead[:, MARKER_INDEX["R_DIP"]] = np.nan
    write_trial(MarkerData(trial.labels, trial.rate_hz, dead, "dead"), d / "dead.c3d")
    return d


def _run_cli(capsys, *args) -> tuple[int, str]:
    code = main(["calibrate", *map(str, args)])
    err = capsys.readouterr().err.strip()
    return code, err


def test_cli_calibrate_writes_model(cli_case, capsys, tmp_path):
    code = main(
        ["calibrate", str(cli_case / "subject.json"), str(cli_case / "cal.c3d"), "-o", str(tmp_path / "MODEL.json")]
    )
    out = capsys.readouterr().out
    assert code == 0 and (tmp_path / "MODEL.json").exists()
    assert "Calibration quality:" in out and "Range of motion covered" in out
    assert json.loads((tmp_path / "MODEL.json").read_text())["schema"] == "handtrack.model/1"


def _subject_variant(cli_case, tmp_path, change) -> str:
    d = json.loads((cli_case / "subject.json").read_text())
    change(d)
    path = tmp_path / "subject_bad.json"
    path.write_text(json.dumps(d))
    return str(path)


@pytest.mark.parametrize(
    "case, expected",
    [
        ("missing_subject", "subject file not found"),
        ("malformed_subject", "not valid JSON"),
        ("thickness_range", "thickness_mm.I_PIP: 80 mm is implausible"),
        ("short_trial", "needs at least 2 s"),
        ("wrong_hand", "look like a right hand, but the subject file says left"),
        ("dead_marker", "missing in every frame: R_DIP"),
    ],
)
def test_cli_bad_input(cli_case, tmp_path, capsys, case, expected):
    subject, trial = str(cli_case / "subject.json"), str(cli_case / "cal.c3d")
    if case == "missing_subject":
        subject = str(tmp_path / "nope.json")
    elif case == "malformed_subject":
        (tmp_path / "bad.json").write_text('{"subject": "S1", "hand": ')
        subject = str(tmp_path / "bad.json")
    elif case == "thickness_range":
        subject = _subject_variant(cli_case, tmp_path, lambda d: d["thickness_mm"].update(I_PIP=80))
    elif case == "short_trial":
        trial = str(cli_case / "short.c3d")
    elif case == "wrong_hand":
        subject = _subject_variant(cli_case, tmp_path, lambda d: d.update(hand="left"))
    elif case == "dead_marker":
        trial = str(cli_case / "dead.c3d")
    out = tmp_path / "MODEL.json"
    code, err = _run_cli(capsys, subject, trial, "-o", out)
    assert code != 0
    assert expected in err and len(err.splitlines()) == 1, err
    assert not out.exists()


def test_cli_failing_quality_writes_nothing_without_force(tmp_path, capsys):
    ring = [STATE_INDEX[f"R_{j}"] for j in ("MCP_flex", "PIP_flex", "DIP_flex")]
    subject, trial, _, _ = calibration_case(24, freeze=tuple(ring), duration_s=12)
    subject.save(tmp_path / "s.json")
    write_trial(trial, tmp_path / "t.c3d")
    few = ("--frames", "120")  # the verdict and the write, not the fit
    code, err = _run_cli(capsys, tmp_path / "s.json", tmp_path / "t.c3d", "-o", tmp_path / "M.json", *few)
    assert code != 0 and "ring PIP flex" in err and not (tmp_path / "M.json").exists()
    code, _ = _run_cli(capsys, tmp_path / "s.json", tmp_path / "t.c3d", "-o", tmp_path / "M.json", "--force", *few)
    assert code == 0 and (tmp_path / "M.json").exists()


@pytest.mark.parametrize(
    "frames, says", [("3", "must be at least 20 frames, not 3"), ("many", "takes a whole number, not 'many'")]
)
def test_cli_frames_must_be_a_usable_count(tmp_path, capsys, frames, says):
    with pytest.raises(SystemExit) as exit_:
        main(["calibrate", "s.json", "t.c3d", "-o", str(tmp_path / "M.json"), "--frames", frames])
    assert exit_.value.code == 2 and f"--frames {says}" in capsys.readouterr().err
    assert not (tmp_path / "M.json").exists()


def test_subject_validation_names_the_field():
    good = json.loads(json.dumps({
        "subject": "S01", "hand": "right", "bracelet_mm": {"length": 60.0, "width": 35.0}, "marker_height_mm": 0.0,
        "thickness_mm": {lab: 15.0 for lab in [f"{d}_{j}" for d in "IMRL" for j in ("MCP", "PIP", "DIP", "TIP")]
                         + ["T_TM", "T_MCP", "T_IP", "T_TIP"]},
    }))  # fmt: skip
    assert Subject.from_dict(good).thickness_mm["T_TM"] == 15.0
    cases = [
        (lambda d: d.pop("subject"), "subject: missing"),
        (lambda d: d.update(hand="both"), "hand: 'both'"),
        (lambda d: d["bracelet_mm"].pop("width"), "bracelet_mm.width"),
        (lambda d: d["thickness_mm"].pop("L_DIP"), "thickness_mm.L_DIP: missing"),
        (lambda d: d["thickness_mm"].update(T_IP="16"), "thickness_mm.T_IP: '16' is not a number"),
        (lambda d: d["thickness_mm"].update(M_MCP=-3), "thickness_mm.M_MCP: -3 must be a positive"),
        (lambda d: d["thickness_mm"].update(M_TIP=2.0), "thickness_mm.M_TIP: 2 mm is implausible"),
        (lambda d: d.update(marker_height_mm=float("nan")), "marker_height_mm"),
        (lambda d: d["thickness_mm"].update(X_PIP=10), "unknown label(s) X_PIP"),
    ]
    for change, msg in cases:
        d = json.loads(json.dumps(good))
        change(d)
        with pytest.raises(SubjectError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            Subject.from_dict(d)


def test_trial_without_root_frame_is_an_error():
    subject, trial, _, _ = calibration_case(25, duration_s=3)
    pts = trial.points.copy()
    pts[:, 1:3] = np.nan  # two bracelet markers lost throughout
    with pytest.raises(CalibrationError, match="fewer than 3 bracelet markers"):
        calibrate(subject, [MarkerData(trial.labels, trial.rate_hz, pts, "nobracelet")])


@pytest.mark.parametrize("seed", [0, 1])
def test_a_trial_that_never_turns_the_wrist_holds_its_centre_at_the_estimate(seed, monkeypatch):
    """No wrist motion at all: nothing in the trial locates the wrist centre (with the digit bases it is a gauge),
    so the fit holds it at the bracelet's estimate; the report says it came from a prior, and the centre lands
    nearer the truth than the unheld fit's (population subjects 0 and 1, right hand)."""
    from handtrack.calibration import fit
    from handtrack.simulate.population import population_subject
    from handtrack.simulate.session import subject_of
    from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe

    truth, _ = population_subject(seed, "right")
    kin = HandKinematics(truth)
    rng = np.random.default_rng(seed + 500)
    q = calibration_trajectory(rng, wrist_s=1e-3)  # no wrist-only part, and the wrist held still throughout
    q[:, STATE_INDEX["wrist_flex"]], q[:, STATE_INDEX["wrist_dev"]] = 0.1, 0.05
    obs, _ = observe(kin, q, rng)
    trial = MarkerData(kin.marker_labels, RATE_HZ, obs, "still-wrist")
    held = calibrate(subject_of(truth), [trial])
    assert any(n.startswith("wrist centre from the prior") for n in held.report.notes)
    assert held.model.wrist_dev_offset_mm == 0.0  # nor its two axes: one centre, as the paper's
    priors = next(n for n in held.report.notes if n.startswith("from priors"))
    assert "the wrist centre" in priors
    assert "the wrist centre" not in next(n for n in held.report.notes if n.startswith("from the trial"))
    monkeypatch.setattr(fit, "WRIST_PRIOR_SD_MM", 1e9)  # the same fit, the centre free
    free = calibrate(subject_of(truth), [trial])
    err_held, err_free = (np.linalg.norm(np.subtract(m.bracelet_centre_mm, truth.bracelet_centre_mm))
                          for m in (held.model, free.model))  # fmt: skip
    assert err_held < err_free, (err_held, err_free)


@pytest.mark.parametrize("seed", [0, 1])
def test_fingers_the_trial_holds_still_keep_their_geometric_estimate(seed):
    """Ring and little held still through the calibration trial (population subjects 0 and 1, right hand): their
    geometry stays where the geometric method put it, so their MCP centres lie within 1.5 mm of the truth's
    distance from the moving index and middle MCPs (left free, the fit took them 3-6 mm nearer the middle finger),
    and the report says which fingers were held."""
    from handtrack.simulate.population import population_subject
    from handtrack.simulate.session import subject_of
    from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe

    truth, _ = population_subject(seed, "right")
    kin = HandKinematics(truth)
    rng = np.random.default_rng(seed + 900)
    q = calibration_trajectory(rng)
    for d in "RL":
        for joint, deg in (("MCP_flex", 20), ("MCP_abd", 0), ("PIP_flex", 30), ("DIP_flex", 15)):
            q[:, STATE_INDEX[f"{d}_{joint}"]] = np.radians(deg)
    obs, _ = observe(kin, q, rng)
    res = calibrate(subject_of(truth), [MarkerData(kin.marker_labels, RATE_HZ, obs, "still-ring-little")])
    assert any(n.startswith("ring, little: the trial barely moves the MCP") for n in res.report.notes)

    def apart(model, a, b):  # a distance between MCP centres: the same in any palm frame
        return np.linalg.norm(np.subtract(model.digits[a].base_mm, model.digits[b].base_mm))

    for a in "RL":
        for b in "IM":
            assert abs(apart(res.model, a, b) - apart(truth, a, b)) < 1.5, (a, b)


@pytest.mark.parametrize("hand", ["right", "left"])
@pytest.mark.parametrize("seed", [0, 1])
def test_a_thumb_the_trial_holds_still_keeps_its_geometric_estimate(seed, hand):
    """The thumb held still through the calibration trial (as in the real single-finger trials): a TM that barely
    turns does not show where its centre is, so it and the thumb's rest frame stay where the geometric method put
    them, and the report says so. The TM centre's distances from the index and little MCP centres are then within
    3 mm of the truth's (seeds 0-3, both hands: 0.35-2.8 mm); left free, the fit took the TM 4.6-6.4 mm nearer both,
    on every one of those eight hands."""
    from handtrack.simulate.population import population_subject
    from handtrack.simulate.session import subject_of
    from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe

    truth, _ = population_subject(seed, hand)
    kin = HandKinematics(truth)
    rng = np.random.default_rng(seed + 950)
    q = calibration_trajectory(rng)
    for state, deg in (("T_TM_flex", 10), ("T_TM_abd", 10), ("T_TM_rot", 0), ("T_MCP_flex", 10), ("T_IP_flex", 10)):
        q[:, STATE_INDEX[state]] = np.radians(deg)
    obs, _ = observe(kin, q, rng)
    res = calibrate(subject_of(truth), [MarkerData(kin.marker_labels, RATE_HZ, obs, "still-thumb")])
    assert any(n.startswith("thumb: the trial barely moves the TM") for n in res.report.notes)
    priors = next(n for n in res.report.notes if n.startswith("from priors:"))
    assert "the base joint and axes of the thumb, from the markers' geometry" in priors, priors
    assert "centres of T " in priors, priors  # its depth too

    def apart(model, a, b):  # a distance between base joint centres: the same in any palm frame
        return np.linalg.norm(np.subtract(model.digits[a].base_mm, model.digits[b].base_mm))

    for other in "IL":
        assert abs(apart(res.model, "T", other) - apart(truth, "T", other)) < 3.0, other


def test_several_trials_report_which_trial_covered_which_joint():
    from handtrack.io.markerdata import MarkerData
    from handtrack.model.layout import finger_state_slice

    index = range(finger_state_slice("I").start, finger_state_slice("I").stop)
    others = [i for d in "MRLT" for i in range(finger_state_slice(d).start, finger_state_slice(d).stop)]
    subject, a, truth, _ = calibration_case(31, freeze=tuple(others), duration_s=15)  # only the index moves
    _, b, _, _ = calibration_case(31, freeze=tuple(index), duration_s=15)  # everything but the index
    a = MarkerData(a.labels, a.rate_hz, a.points, "index_only")
    b = MarkerData(b.labels, b.rate_hz, b.points, "other_digits")
    result = calibrate(subject, [a, b])
    notes = {n.split(":")[1].split("(")[0].strip(): n for n in result.report.notes if n.startswith("coverage:")}
    assert set(notes) == {"index_only", "other_digits"}
    assert "index PIP flex" in notes["index_only"] and "index PIP flex" not in notes["other_digits"]
    assert "middle PIP flex" in notes["other_digits"] and "middle" not in notes["index_only"]
    # and the two trials together calibrate every digit: joint centres as good as from one full trial
    kin_err = np.abs(np.array(result.model.digits["I"].lengths_mm) - np.array(truth.digits["I"].lengths_mm))
    assert kin_err.max() < 1.0


def test_unmeasured_thicknesses_are_estimated_from_hand_size_and_flagged(tmp_path, capsys):
    import json

    from handtrack.calibration.thickness import hand_scale
    from handtrack.cli import main
    from handtrack.model.params import HandModel

    subject, trial, truth, _ = calibration_case(35, duration_s=15)
    # the simulated subject's true scale: its finger link sums over the nominal hand's
    from handtrack.model.nominal import NOMINAL_FINGER_LENGTHS_MM

    true_scale = np.median([sum(truth.digits[d].lengths_mm) / sum(NOMINAL_FINGER_LENGTHS_MM[d]) for d in "IMRL"])
    scale = hand_scale([trial])
    # MCP-to-TIP marker distance of a straight finger ~ the link sum; markers sit on the skin: within 5 %
    assert abs(scale / true_scale - 1) < 0.05
    d = subject.to_dict()
    del d["thickness_mm"]
    (tmp_path / "subject.json").write_text(json.dumps(d))
    write_trial(trial, tmp_path / "cal.c3d")
    args = ["calibrate", str(tmp_path / "subject.json"), str(tmp_path / "cal.c3d"), "-o", str(tmp_path / "m.json")]
    assert main(args) == 2  # without the option, a missing thickness stays an error
    assert "thickness_mm: missing" in capsys.readouterr().err
    assert main(args + ["--estimate-thickness"]) == 0
    out = capsys.readouterr().out
    assert "thicknesses estimated, not measured: T_TM" in out and "20 thicknesses estimated" in out
    model = HandModel.load(tmp_path / "m.json")
    assert model.meta["thickness_estimated"]["labels"] == list(subject.thickness_mm)
    est = np.array([model.thickness_mm[k] for k in subject.thickness_mm])
    true = np.array(list(subject.thickness_mm.values()))
    assert np.abs(est / true - 1).max() < 0.12  # nominal proportions x scale vs this subject's own (3 % SD each)
    warn = [c for c in model.meta["quality"]["checks"] if c["section"] == "subject"]
    assert warn and warn[0]["verdict"] == "warn"


@pytest.mark.parametrize("seed", [3, 8])
def test_limits_learned_from_the_calibration_never_clip_what_it_showed(seed):
    """A subject whose index PIP hyperextends to about -25 deg (the physiological limit is -10): calibration
    widens that joint's limits in the model and says so, and the tracker follows the hyperextension instead
    of pinning the joint at -10 deg as fixed limits do."""
    from dataclasses import replace

    from handtrack.model.limits import LIMITS_KEY
    from handtrack.simulate.session import subject_of
    from handtrack.simulate.subject import make_subject
    from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, grasp_trajectory, observe
    from handtrack.tracking.api import track

    truth = make_subject(seed)
    kin = HandKinematics(truth)
    rng = np.random.default_rng(seed)
    pip = STATE_INDEX["I_PIP_flex"]
    cal_q = calibration_trajectory(rng)
    cal_q[:, pip] -= np.radians(28.0)  # the calibration moves it 3..87 deg: now about -25..59
    obs, _ = observe(kin, cal_q, rng)
    model = calibrate(subject_of(truth), [MarkerData(kin.marker_labels, RATE_HZ, obs, "cal")]).model
    lo, hi = model.meta[LIMITS_KEY]["I_PIP_flex"]
    assert lo <= -30 and hi == 115  # -25 and a 10 deg margin, to whole degrees; the upper limit as it was
    assert any(n.startswith("I_PIP_flex limits") for n in model.meta["quality"]["notes"])
    q = grasp_trajectory(rng)
    q[:, pip] = np.minimum(q[:, pip], np.radians(40.0)) - np.radians(40.0)  # down to about -40..0 deg
    q[:, pip] = np.maximum(q[:, pip], np.radians(-24.0))  # within what the calibration showed
    obs, _ = observe(kin, q, rng)
    data = MarkerData(kin.marker_labels, RATE_HZ, obs, "grasp")
    beyond = q[:, pip] < np.radians(-15.0)
    assert beyond.mean() > 0.2
    fixed = replace(model, meta={k: v for k, v in model.meta.items() if k != LIMITS_KEY})
    err = {}
    for name, m in (("learned", model), ("fixed", fixed)):
        est = track(m, data).states[:, pip]
        err[name] = np.degrees(np.sqrt(np.mean((est[beyond] - q[beyond, pip]) ** 2)))
    assert err["learned"] < 3.0 and err["fixed"] > 5.0, err


def test_a_misfitting_digit_has_its_marker_offsets_held_harder_and_only_that_digit():
    """``placement_weights``: a digit within its noise keeps the placement prior's weight (x1), one misfitting by
    MISFIT_NOTE_MM doubles it, by 1 mm 26x; each digit marker takes its own digit's weight."""
    from handtrack.calibration.calibrate import MISFIT_NOTE_MM, placement_weights
    from handtrack.model.layout import MARKER_LABELS, MarkerSet

    ms = MarkerSet.from_labels(MARKER_LABELS)
    misfit = np.array([0.0, MISFIT_NOTE_MM, 1.0, 0.0, 0.0])  # T I M R L
    w = dict(zip(ms.digit_labels, placement_weights(misfit, ms)))
    assert len(w) == len(ms.digit_labels) == 20
    for lab, weight in w.items():
        assert weight == pytest.approx({"I": 2.0, "M": 26.0}.get(lab[0], 1.0)), lab


def test_a_simulated_hands_model_fit_is_not_said_to_have_stopped_short(calibrated):
    """On a simulated hand the bundle adjustment settles within its iteration limits (or stops at one with nothing
    left to gain, UNCONVERGED_NOTE_GAIN), and the report carries no note that it stopped short."""
    res, _, _ = calibrated
    assert not [n for n in res.report.notes if n.startswith("the model fit stopped")], res.report.notes


def test_a_model_fit_stopped_at_its_iteration_limit_says_so(monkeypatch):
    """Where the fit runs out of iterations while its cost still falls (real hands whose angles press their bounds;
    here forced with a limit of 2), the report says that the geometry is where it stopped."""
    import handtrack.calibration.calibrate as cc

    subject, trial, _, _ = calibration_case(11, "right")
    real = cc.fit.bundle_adjust
    monkeypatch.setattr(cc.fit, "bundle_adjust", lambda *a, **k: real(*a, **{**k, "iterations": 2}))
    res = calibrate(subject, [trial], max_frames=120)
    notes = [n for n in res.report.notes if n.startswith("the model fit stopped at its iteration limit (2)")]
    assert len(notes) == 1 and "lowered the misfit by" in notes[0], res.report.notes


def test_a_joint_marker_at_the_along_fits_limit_is_a_warning():
    """The report's 'off their joints' check: the largest fitted offset along each digit, a warning where one
    reached the fit's wall (the marker that far off its joint, or the offset taking up another misfit)."""
    from handtrack.calibration.checks import along_checks
    from handtrack.calibration.fit import ALONG_MAX_MM
    from handtrack.simulate.subject import make_subject

    model = make_subject(3, "right")
    placed = replace(model, marker_along_mm={"I_PIP": 1.2, "I_DIP": -0.4, "L_MCP": -ALONG_MAX_MM})
    checks = {c.item: c for c in along_checks(placed)}
    assert set(checks) == {f"{DIGIT_NAMES[d]} markers off their joints" for d in DIGITS}
    index, little = checks["index markers off their joints"], checks["little markers off their joints"]
    assert (index.verdict, index.value, index.hint) == ("pass", 1.2, "largest I_PIP")
    assert little.verdict == "warn" and little.value == ALONG_MAX_MM and "L_MCP" in little.hint
    assert "proximal" in little.hint
    assert checks["middle markers off their joints"].value == 0.0  # none fitted: over the joint


@pytest.mark.parametrize(("seed", "hand"), [(2, "right"), (4, "left")])
def test_link_spread_is_read_against_the_model_so_a_sound_hand_passes_and_a_sliding_marker_does_not(
    tmp_path, seed, hand
):
    """The geometric method's links change with posture wherever a marker sits deeper or off the line than it
    assumes, which the population draws: read raw, their per-frame SD went over the 3 mm warning on 8 of 16
    population hand-calibrations (seeds 0-7, none with a loose marker; these two among them, at 4.0 and 3.0-3.2 mm)
    and on the moving finger of 6 of the 18 real trials. Read against the same method on the fitted model's markers,
    a sound hand's worst link is 0.6 mm (seeds 0-2), the real trials' 2.5 mm. A marker sliding +-6 mm along the
    digit (a loose one; SD 4.2 mm) is still flagged on that digit's links, measured 3.8-4.1 mm."""
    from handtrack.io import read_trial
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session

    simulate_session(tmp_path, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
    subject, trial = Subject.load(tmp_path / "subject.json"), read_trial(tmp_path / "calibration.c3d").select()
    spread = [c for c in calibrate(subject, [trial]).report.checks if c.item.endswith("(SD)")]
    assert len(spread) == 15 and all(c.verdict == "pass" for c in spread), [c.line() for c in spread if c.value > 1]
    pts = trial.points.copy()
    j, k = MARKER_INDEX["M_DIP"], MARKER_INDEX["M_TIP"]
    along = (pts[:, k] - pts[:, j]) / np.linalg.norm(pts[:, k] - pts[:, j], axis=1, keepdims=True)
    pts[:, j] += 6.0 * np.sin(2 * np.pi * np.arange(len(pts)) / trial.rate_hz / 3.0)[:, None] * along
    loose = calibrate(subject, [MarkerData(trial.labels, trial.rate_hz, pts, "loose M_DIP")]).report
    flagged = {c.item for c in loose.checks if c.item.endswith("(SD)") and c.verdict != "pass"}
    assert flagged and all(item.startswith("middle") for item in flagged), flagged


def test_a_wrist_phase_finds_how_far_the_deviation_axis_lies_from_the_flexion_axis(tmp_path):
    """Calibrated from its own trial, whose first seconds turn the wrist through flexion and deviation with the
    fingers still, the first population subject whose deviation axis sits 4-6 mm distal of the flexion axis gets
    that offset within 1 mm (a fifth of the offsets; measured 0.1-0.2 mm on seeds 0 and 1), and the report says the
    wrist has two axes and that the trial decided how far apart. The first whose axes cross keeps one centre, the
    offset tried said in the report (under calibrate.WRIST_OFFSET_MIN_MM). A trial without a wrist phase keeps one
    centre too (the still-wrist test above)."""
    from handtrack.io import read_trial
    from handtrack.simulate.population import OFFSET_MM, population_subject
    from handtrack.simulate.session import simulate_session

    offsets = {s: population_subject(s)[1] for s in range(20)}
    with_offset, without = next(s for s, d in offsets.items() if d > 0), next(s for s, d in offsets.items() if d == 0)
    for seed, hand in ((with_offset, "right"), (without, "left")):
        out = tmp_path / f"{seed}{hand}"
        simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
        cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
        trial_note = next(n for n in cal.report.notes if n.startswith("from the trial"))
        if seed == with_offset:
            assert abs(cal.model.wrist_dev_offset_mm - offsets[seed]) <= 1.0, (seed, cal.model.wrist_dev_offset_mm)
            assert any(n.startswith("wrist with two axes") for n in cal.report.notes)
            assert "deviation axis" in trial_note
        else:
            assert cal.model.wrist_dev_offset_mm == 0.0
            assert any(n.startswith("wrist with one centre") and "came out" in n for n in cal.report.notes)
            assert "deviation axis" not in trial_note


def test_a_trial_smoothed_by_its_capture_software_is_said_to_be_so_not_given_a_noise():
    """A real Qualisys export jitters 0.004-0.007 mm from frame to frame: its software smoothed it, so that is no
    marker noise, and the report says so instead of "marker noise 0.01 mm". A raw simulated trial reads its noise
    (0.4 mm); the same trial through a 9-frame moving average jitters 0.03 mm and is called smoothed; the note on a
    slow capture rate stays either way."""
    from pathlib import Path

    from scipy.ndimage import uniform_filter1d

    from handtrack.calibration.calibrate import FILTERED_NOISE_MM, _noise_notes, _trial_noise
    from handtrack.io import read_trial
    from handtrack.io.labels import load_label_map

    root = Path(__file__).resolve().parents[2]
    real = read_trial(root / "tests" / "data" / "realdata" / "qualisys-hand-flexion" / "Pinky_flexion_trial0.csv")
    real = real.select(label_map=load_label_map(root / "resources" / "label_maps" / "qualisys-ganguly-2021.json"))
    _, raw, _, _ = calibration_case(11, duration_s=5, occlusion=0.0)
    smooth = MarkerData(raw.labels, raw.rate_hz, uniform_filter1d(raw.points, 9, axis=0), "smoothed")
    slow = smooth.decimated(2)  # 60 Hz
    for trial, smoothed in ((real, True), (raw, False), (smooth, True), (slow, True)):
        notes: list[str] = []
        noise = _trial_noise([trial])
        _noise_notes(noise, [trial], notes)
        assert (noise < FILTERED_NOISE_MM) == smoothed, (trial.source, noise)
        assert any("looks smoothed by its capture software" in n for n in notes) == smoothed, notes
        assert any(n.startswith("marker noise 0.40 mm") for n in notes) == (trial is raw), notes
        assert any(n.startswith("captured at 60 Hz") for n in notes) == (trial is slow), notes
