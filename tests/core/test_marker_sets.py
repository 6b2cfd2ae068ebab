"""Marker sets beyond the bracelet: a root frame from other forearm markers, palm markers.

Ground truth comes from the simulator: the true model carries anatomical-style forearm markers
(styloid- and epicondyle-like positions, unknown to the calibration) and two palm markers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.subject import Subject
from handtrack.io.labels import load_label_map
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.model import tree
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import DIGITS, POSITION_POINTS, STATE_INDEX, MarkerSet, marker_set_from_map
from handtrack.simulate.session import subject_of
from handtrack.simulate.subject import make_subject
from handtrack.simulate.trials import RATE_HZ, calibration_trajectory, observe, pinch_trajectory
from handtrack.tracking.api import track

FOREARM = {
    "RS": (-26.0, -12.0, 2.0),
    "US": (24.0, -18.0, -6.0),
    "EM": (-34.0, -255.0, -12.0),
    "EL": (36.0, -246.0, 6.0),
}
PALM = {"CMC2": (-14.0, 28.0, 13.0), "CMC5": (22.0, 24.0, 9.0)}
ROLES = {lab: "forearm" for lab in FOREARM} | {lab: "palm" for lab in PALM}
TIPS = [POSITION_POINTS.index(f"{d}_tip") for d in DIGITS]
FLEX = [f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")] + ["T_IP_flex"]


@pytest.fixture(scope="module", params=["right", "left"])
def forearm_case(request):
    """(true model, calibrated model, pinch trial, true pinch states, true pinch points)."""
    hand = request.param
    base = make_subject(51, hand)
    truth = replace(base, bracelet_centre_mm=(0.0, 0.0, 0.0), root_markers_mm=FOREARM, palm_markers_mm=PALM)
    kin = HandKinematics(truth)
    rng = np.random.default_rng(52)
    q_cal = calibration_trajectory(rng, 30.0)
    q_pinch, _ = pinch_trajectory(HandKinematics(base), rng, reps=2)
    labels = kin.marker_labels
    cal_obs, _ = observe(kin, q_cal, rng)
    pinch_obs, pinch_truth = observe(kin, q_pinch, rng, offset_mm=0.0)
    # the operator's subject file has no bracelet: the forearm markers carry the root frame
    d = subject_of(base).to_dict()
    d.pop("bracelet_mm")
    subject = Subject.from_dict(d)
    cal = calibrate(subject, [MarkerData(labels, RATE_HZ, cal_obs, "forearm-cal")])
    pinch = MarkerData(labels, RATE_HZ, pinch_obs, "forearm-pinch")
    return truth, cal, pinch, q_pinch, pinch_truth


def test_learned_forearm_geometry_matches_truth(forearm_case):
    truth, cal, *_ = forearm_case
    model = cal.model
    assert model.marker_set == MarkerSet(tuple(FOREARM), tuple(PALM))
    learned, true = model.root_template_mm(), truth.root_template_mm()
    dl = np.linalg.norm(learned[:, None] - learned[None], axis=2)
    dt = np.linalg.norm(true[:, None] - true[None], axis=2)
    assert np.abs(dl - dt).max() < 1.0  # marker-to-marker distances: the template's shape, to 1 mm
    rigid = [c for c in cal.report.checks if c.section == "root"]
    assert rigid and all(c.verdict == "pass" for c in rigid)
    # the palm markers' fitted positions: distances to the MCP centres (free of the palm frame's gauge)
    for lab in PALM:
        for d in "IMRL":
            got = np.linalg.norm(np.subtract(model.palm_markers_mm[lab], model.digits[d].base_mm))
            want = np.linalg.norm(np.subtract(truth.palm_markers_mm[lab], truth.digits[d].base_mm))
            assert abs(got - want) < 1.5, (lab, d, got, want)
    assert [c.verdict for c in cal.report.checks if c.item.startswith("palm marker")] == ["pass", "pass"]


def test_tracking_with_forearm_and_palm_markers_against_truth(forearm_case):
    truth, cal, pinch, q_true, pts_true = forearm_case
    result = track(cal.model, pinch)
    assert np.isfinite(result.states).all()  # zero frames lost
    pos = result.positions(cal.model)
    n = HandKinematics(truth).n_markers
    tips = np.sqrt(np.mean(np.sum((pos[:, TIPS] - pts_true[:, n:][:, TIPS]) ** 2, axis=2), axis=0))
    assert tips.max() <= 2.0, tips  # the bracelet protocol's accuracy target, every digit
    flex = [np.sqrt(np.mean((result.states[:, STATE_INDEX[s]] - q_true[:, STATE_INDEX[s]]) ** 2)) for s in FLEX]
    assert np.degrees(max(flex)) <= 3.0, dict(zip(FLEX, np.degrees(flex).round(2)))
    assert result.n_missing.max() <= n  # counted over the model's 26 markers


def test_marker_set_errors(forearm_case, tmp_path):
    truth, cal, pinch, *_ = forearm_case
    with pytest.raises(ValueError, match="3 or more forearm markers"):
        marker_set_from_map({"RS": "forearm", "US": "forearm"})
    bad = tmp_path / "two.json"
    bad.write_text('{"RS": "forearm", "US": "forearm"}')
    with pytest.raises(TrialFormatError, match="3 or more forearm markers"):
        load_label_map(bad)
    # a trial recorded without one of the palm markers the map names: the marker set does without it, and says so
    raw = MarkerData(pinch.labels[:-1], RATE_HZ, pinch.points[:, :-1], "no-cmc5")
    got = raw.select(label_map=ROLES)
    assert got.labels == pinch.labels[:-1]
    assert got.notices == [
        "no-cmc5: marker CMC5 is not in the file; left out of the marker set (its role has enough markers)"
    ]
    # without two of the four forearm markers the root frame cannot be fitted: a clear error, not a guess
    no_root = [i for i, lab in enumerate(pinch.labels) if lab not in ("RS", "US")]
    raw = MarkerData(tuple(pinch.labels[i] for i in no_root), RATE_HZ, pinch.points[:, no_root], "no-styloids")
    with pytest.raises(TrialFormatError, match="missing required marker label.*RS, US"):
        raw.select(label_map=ROLES)
    # a bracelet (protocol) trial given to the forearm model
    proto = MarkerData(
        ("WR1", "WR2", "WR3", "WR4") + pinch.labels[4:24], RATE_HZ, pinch.points[:, :24], "bracelet-trial"
    )
    with pytest.raises(TrialFormatError, match="markers the model was calibrated on"):
        track(cal.model, proto)
    # the protocol's WR1-WR4 need the bracelet size: a subject without it is refused for them
    d = subject_of(truth).to_dict()
    subject = Subject.from_dict({k: v for k, v in d.items() if k != "bracelet_mm"})
    from handtrack.calibration.calibrate import CalibrationError

    with pytest.raises(CalibrationError, match="no bracelet_mm"):
        calibrate(subject, [proto])


def test_moved_markers_between_trials_fail_the_placement_check(forearm_case):
    truth, cal, pinch, *_ = forearm_case
    kin = HandKinematics(truth)
    rng = np.random.default_rng(9)
    q = calibration_trajectory(rng, 12.0, wrist_s=6.0)
    first, _ = observe(kin, q, rng)
    moved = replace(truth, root_markers_mm=FOREARM | {"US": (36.0, -18.0, -6.0)})  # US stuck on 12 mm further
    second, _ = observe(HandKinematics(moved), q, rng)
    d = subject_of(truth).to_dict()
    subject = Subject.from_dict({k: v for k, v in d.items() if k != "bracelet_mm"})
    labels = kin.marker_labels
    res = calibrate(subject, [MarkerData(labels, RATE_HZ, first, "a"), MarkerData(labels, RATE_HZ, second, "b")])
    check = next(c for c in res.report.checks if c.item == "one marker placement")
    assert check.verdict == "fail" and check.value == 2 and "calibrate each placement on its own (a; b)" in check.hint
    assert res.report.verdict == "fail"


def test_topology_cache_tells_marker_sets_apart():
    """Models with the same frames but other marker points must not share cached point frames."""
    base = make_subject(3)
    palm = replace(base, palm_markers_mm=PALM)
    tree._TOPOLOGY.clear()
    fresh = HandKinematics(palm).points(np.zeros(29))
    tree._TOPOLOGY.clear()
    HandKinematics(base).points(np.zeros(29))  # the protocol model first fills the cache
    after = HandKinematics(palm).points(np.zeros(29))
    np.testing.assert_array_equal(fresh, after)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_marker_line_angles_follow_the_true_flexion(hand):
    """The model-free check used on real data: signed marker-line angles (wrist-MCP-PIP-DIP-tip) track the
    simulator's joint angles."""
    from handtrack.geometry.rigid import marker_flexion_deg

    model = make_subject(61, hand)
    kin = HandKinematics(model)
    rng = np.random.default_rng(62)
    q = calibration_trajectory(rng, 20.0, wrist_s=4.0)
    obs, truth = observe(kin, q, rng, occlusion=0.0)
    wrist = truth[:, kin.n_markers]  # the simulator has no styloid markers: the wrist centre stands in
    for d in DIGITS:
        lines = marker_flexion_deg(obs, kin.marker_labels, d, hand, wrist)
        assert ("T_TM_flex" not in lines) if d == "T" else (f"{d}_MCP_flex" in lines)  # the TM is no hinge
        for joint, angle in lines.items():
            truth = np.degrees(q[:, STATE_INDEX[joint]])
            assert np.corrcoef(angle, truth)[0, 1] > 0.97, joint
            slope = np.polyfit(truth, angle, 1)[0]
            assert 0.5 < slope < 1.5, (joint, slope)  # same sign, similar size (skin-stretch markers)


@pytest.mark.parametrize("hand", ["right", "left"])
def test_marker_line_angles_of_resting_straight_joints_keep_their_size(hand):
    """The resting-digit reference on real data: a near-straight joint's marker-line angle, measured in the flexion
    plane, moves as much as the joint (not 13x, as the signed 3-D angle does where placement errors put a sideways
    kink between the lines and its sign flips; nor a fraction of it, as the 3-D angle's size near zero does).
    Population subjects (1 mm placement errors across the digit), fingers resting with a 2 deg wobble at 1-5 deg."""
    from handtrack.geometry.rigid import marker_flexion_deg
    from handtrack.simulate.population import OFFSET_MM, population_subject

    ratios = []
    for seed in range(3):
        model, _ = population_subject(seed, hand)
        kin = HandKinematics(model)
        rng = np.random.default_rng((seed, 71))
        q = calibration_trajectory(rng, 10.0, wrist_s=4.0)  # wrist and thumb move; the fingers rest
        t = np.arange(len(q)) / RATE_HZ
        for d in "IMRL":
            for joint, mean in (("MCP", 5.0), ("PIP", 3.0), ("DIP", 1.0)):
                wobble = np.sin(2 * np.pi * rng.uniform(0.1, 0.5) * t + rng.uniform(0, 2 * np.pi))
                q[:, STATE_INDEX[f"{d}_{joint}_flex"]] = np.radians(mean + 2.0 * wobble)
            q[:, STATE_INDEX[f"{d}_MCP_abd"]] = np.radians(rng.uniform(-5, 5))
        obs, truth = observe(kin, q, rng, noise_mm=0.1, offset_mm=OFFSET_MM, occlusion=0.0)
        for d in "IMRL":
            for joint, angle in marker_flexion_deg(obs, kin.marker_labels, d, hand, truth[:, kin.n_markers]).items():
                ratios.append(np.std(angle) / np.std(np.degrees(q[:, STATE_INDEX[joint]])))
    # skin-stretch joint markers turn at half the joint's angle, so the lines can turn more than the joint
    # (measured here 0.98-1.26; the signed 3-D angle gives 0.71-5.5); 2x is the resting criterion's own allowance
    assert 0.8 < min(ratios) and max(ratios) < 2.0, (min(ratios), max(ratios))


def _digit_set(model):
    """Index: 3 markers (no DIP marker); middle: 5 (a second one rigid mid proximal phalanx)."""
    from handtrack.model.layout import DigitMarker, protocol_digit_markers

    digits = []
    for d in DIGITS:
        markers = list(protocol_digit_markers(d))
        if d == "I":
            markers = [markers[0], markers[1], markers[3]]
        if d == "M":
            markers = [markers[0], DigitMarker("M_P1", -1, 0, 0.5), *markers[1:]]
        digits.append(tuple(markers))
    thickness = dict(model.thickness_mm) | {"M_P1": 0.5 * (model.thickness_mm["M_MCP"] + model.thickness_mm["M_PIP"])}
    return replace(model, digit_markers=tuple(digits), thickness_mm=thickness)


@pytest.mark.parametrize("seed", [5, 6])
def test_a_digit_with_3_markers_and_one_with_5_are_tracked_against_truth(seed, tmp_path):
    """The marker set describes each digit: rows, skin-slide states and couplings follow from it, and both
    digits track to within the protocol's own accuracy on the same hand and motion."""
    from handtrack.model.params import HandModel
    from handtrack.simulate.trials import grasp_trajectory

    truth_model = make_subject(seed)
    custom = _digit_set(truth_model)
    ms = custom.marker_set
    assert len(ms.digit_rows("I")) == 3 and len(ms.digit_rows("M")) == 5 and ms.n == 24
    assert HandModel.from_dict(custom.to_dict()).marker_set == ms  # the description survives the model file
    q = grasp_trajectory(np.random.default_rng(seed))
    tips = [POSITION_POINTS.index(f"{d}_tip") for d in "IM"]
    errors = {}
    for name, model in (("protocol", truth_model), ("3 and 5", custom)):
        kin = HandKinematics(model)
        obs, truth = observe(kin, q, np.random.default_rng(seed + 100))
        result = track(model, MarkerData(ms.labels if model is custom else kin.marker_labels, RATE_HZ, obs, name))
        pos = result.positions(model)
        true_tips = truth[:, kin.n_markers :][:, tips]
        errors[name] = np.sqrt(np.nanmean(np.sum((pos[:, tips] - true_tips) ** 2, axis=2), axis=0))
        assert np.isfinite(result.states[result.init_frame :]).all()
    # 3 markers on the index: its DIP is seen only through the nail marker, so the tip is about twice as far
    # off as with 4 (measured 1.0-1.5 mm against 0.6-0.7 on these two hands): within 2 mm, the hidden-marker
    # tolerance of the generalisation issue. 5 on the middle: as good as 4 (RMSE, mm)
    assert errors["3 and 5"][0] < 2.0, errors
    assert errors["3 and 5"][1] < 1.1 * errors["protocol"][1] + 0.1, errors
