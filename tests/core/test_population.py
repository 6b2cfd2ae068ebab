"""The population simulator: the variation it promises, and its truth for hands outside the model family."""

from __future__ import annotations

import numpy as np

from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import POSITION_POINTS, STATE_INDEX
from handtrack.model.nominal import NOMINAL_FINGER_LENGTHS_MM, NOMINAL_THICKNESS_MM
from handtrack.simulate.population import (
    along_offsets,
    along_rng,
    lateral_offsets,
    population_subject,
    soft_tissue_shift,
    sta_rng,
    true_points,
)
from handtrack.simulate.trials import calibration_trajectory

SEEDS = range(40)


def test_subjects_vary_as_promised():
    subjects = [population_subject(s)[0] for s in SEEDS]
    dev = np.array([population_subject(s)[1] for s in SEEDS])
    middle = np.array([m.digits["M"].lengths_mm[0] / NOMINAL_FINGER_LENGTHS_MM["M"][0] for m in subjects])
    assert 0.85 <= middle.min() and middle.max() <= 1.16 and np.ptp(middle) > 0.12  # scale 0.9-1.1 x 0.95-1.05
    thick = np.array([m.thickness_mm["I_PIP"] / NOMINAL_THICKNESS_MM["I_PIP"] for m in subjects])
    assert 0.85 <= thick.min() and thick.max() <= 1.16
    bracelet = np.array([m.bracelet_centre_mm for m in subjects])
    assert (bracelet[:, 2] >= 20).all() and (bracelet[:, 2] <= 25).all()
    assert (-bracelet[:, 1] >= 3).all() and (-bracelet[:, 1] <= 7).all()
    assert ((dev == 0) | ((dev >= 4) & (dev <= 6))).all() and 5 <= (dev > 0).sum() <= 25  # about one in three
    left, _ = population_subject(3, "left")
    assert left.digits == subjects[3].digits and left.hand == "left"  # the same subject, mirrored


def test_a_wrist_outside_the_model_deviates_about_its_own_axis():
    """With the deviation axis 5 mm distal, the palm point on that axis stays put while the wrist deviates."""
    model, _ = population_subject(5)
    kin = HandKinematics(model)
    q = np.zeros((50, 29))
    q[:, STATE_INDEX["wrist_dev"]] = np.radians(np.linspace(-20, 20, 50))
    n, w, m = kin.n_markers, POSITION_POINTS.index("wrist"), POSITION_POINTS.index("M_MCP")
    same = true_points(kin, q, 0.0)
    np.testing.assert_array_equal(same, kin.points_many(q))
    pts = true_points(kin, q, 5.0)
    # the axis: 5 mm from the wrist centre towards the middle MCP of the undeviated hand (fixed here)
    undeviated = kin.points_many(np.zeros((1, 29)))[0, n + m] - same[0, n + w]
    pivot = same[0, n + w] + 5.0 * undeviated / np.linalg.norm(undeviated)
    tips = [n + POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
    about_pivot = np.linalg.norm(pts[:, tips] - pivot, axis=2)
    about_centre = np.linalg.norm(pts[:, tips] - pts[:, [n + w]], axis=2)
    assert np.ptp(about_pivot, axis=0).max() < 1e-6  # the hand turns rigidly about the distal axis ...
    assert np.ptp(about_centre, axis=0).max() > 1.0  # ... not about the model's wrist centre
    np.testing.assert_allclose(pts[:, :4], same[:, :4])  # the bracelet stays on the forearm


def test_the_models_two_axis_wrist_is_the_simulators():
    """The model's own wrist with two axes (``HandModel.wrist_dev_offset_mm``) moves every point as the simulator's
    independent construction of such a wrist (``true_points``) does, on the calibration motion of subjects that
    have one, both hands."""
    from dataclasses import replace

    with_offset = [s for s in SEEDS if population_subject(s)[1] > 0][:3]
    for seed in with_offset:
        for hand in ("right", "left"):
            model, offset = population_subject(seed, hand)
            q = calibration_trajectory(np.random.default_rng(seed), 10.0)
            truth = true_points(HandKinematics(model), q, offset)
            np.testing.assert_allclose(
                HandKinematics(replace(model, wrist_dev_offset_mm=offset)).points_many(q), truth, atol=1e-9
            )


def test_placement_errors_lie_across_the_digit_and_stay_on_the_skin():
    model, _ = population_subject(7)
    kin = HandKinematics(model)
    q = calibration_trajectory(np.random.default_rng(7), 5.0)
    truth = kin.points_many(q)
    off = lateral_offsets(kin, truth, np.random.default_rng(1), 1.0)
    assert np.abs(off[:, :4]).max() == 0.0  # no bracelet error
    size = np.linalg.norm(off[:, 4:], axis=2)
    assert np.ptp(size, axis=0).max() < 1e-9 and 0.3 < size[0].std() < 2.0  # one offset per marker, ~1 mm SD
    n, i_pip, i_dip = kin.n_markers, POSITION_POINTS.index("I_PIP"), POSITION_POINTS.index("I_DIP")
    seg = truth[:, n + i_dip] - truth[:, n + i_pip]
    r = kin.marker_set.index["I_PIP"]
    assert np.abs(np.einsum("ij,ij->i", off[:, r], seg)).max() < 1e-9  # across the segment, not along it


def test_joint_markers_placed_off_their_joints_move_along_the_digit_and_the_nail_markers_not():
    model, _ = population_subject(8)
    kin = HandKinematics(model)
    q = calibration_trajectory(np.random.default_rng(8), 5.0)
    truth = kin.points_many(q)
    off = along_offsets(kin, truth, along_rng(8), 1.5)
    ms = kin.marker_set
    nails = [ms.index[f"{d}_TIP"] for d in "TIMRL"]
    joints = [r for r in range(4, kin.n_markers) if r not in nails]
    assert np.abs(off[:, :4]).max() == 0.0 and np.abs(off[:, nails]).max() == 0.0
    size = np.linalg.norm(off[:, joints], axis=2)
    assert np.ptp(size, axis=0).max() < 1e-9 and 0.5 < size[0].std() < 3.0  # one offset per marker, ~1.5 mm SD
    n, i_pip, i_dip = kin.n_markers, POSITION_POINTS.index("I_PIP"), POSITION_POINTS.index("I_DIP")
    seg = truth[:, n + i_dip] - truth[:, n + i_pip]
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    r = ms.index["I_PIP"]
    along = np.einsum("ij,ij->i", off[:, r], seg)  # along the segment distal of its joint, as the segment turns
    np.testing.assert_allclose(np.abs(along), np.linalg.norm(off[:, r], axis=1), atol=1e-9)
    np.testing.assert_array_equal(off, along_offsets(kin, truth, along_rng(8), 1.5))  # the subject's own, fixed


def test_tips_first_occlusion_loses_fingertips_as_the_real_glove_recording_does():
    """``observe(..., tips_first=True)``: the thumb tip is lost most, then the finger tips, knuckles least, in gaps
    of 19-68 frames (the real recording: 16-57 frames at 100 Hz); the bracelet keeps its rare single losses."""
    from handtrack.simulate.trials import grasp_trajectory, observe

    kin = HandKinematics(population_subject(0)[0])
    ms = kin.marker_set
    lost = []
    lengths = []
    for seed in range(6):
        rng = np.random.default_rng(seed)
        obs, _ = observe(kin, grasp_trajectory(rng), rng, tips_first=True)
        miss = ~np.isfinite(obs[:, :, 0])
        lost.append(miss.mean(axis=0))
        for m in range(len(ms.root_rows), kin.n_markers):
            d = np.diff(np.r_[0, miss[:, m].astype(int), 0])
            runs = np.flatnonzero(d == -1) - np.flatnonzero(d == 1)
            lengths += list(runs)
    lost = np.mean(lost, axis=0)
    share = {lab: lost[ms.index[lab]] for lab in ms.labels}
    tips = [f"{d}_TIP" for d in "IMRL"]
    knuckles = [f"{d}_{j}" for d in "IMRL" for j in ("MCP", "PIP", "DIP")]
    assert share["T_TIP"] > 1.8 * np.mean([share[t] for t in tips]) > 3.0 * np.mean([share[k] for k in knuckles])
    assert 0.08 < share["T_TIP"] < 0.16  # the thumb tip 4x the 3 % mean
    runs = np.array(lengths)
    assert runs.min() >= 19 and np.percentile(runs, 90) <= 68 + 20  # overlapping gaps may join


def test_the_skin_slides_with_the_flexions_that_pull_it():
    """A knuckle marker slides as the wrist flexes, a PIP marker does not; the slide is fixed per subject and
    scales with ``scale``; nothing slides at scale 0."""
    model, _ = population_subject(4)
    kin = HandKinematics(model)
    q = np.zeros((40, 30))
    q[:, STATE_INDEX["wrist_flex"]] = np.radians(np.linspace(-40, 40, 40))
    truth = true_points(kin, q, 0.0)
    shift = soft_tissue_shift(kin, q, truth, sta_rng(4))
    labels = kin.marker_set.labels
    knuckle, pip = labels.index("R_MCP"), labels.index("R_PIP")
    assert np.ptp(np.linalg.norm(shift[:, knuckle], axis=1)) > 0.1  # 1.4 rad of wrist x N(0, 0.75 mm/rad) per axis
    np.testing.assert_array_equal(shift[:, pip], 0.0)  # no flexion of its own digit: it stays on its segment
    np.testing.assert_array_equal(shift, soft_tissue_shift(kin, q, truth, sta_rng(4)))  # the same subject's skin
    np.testing.assert_allclose(soft_tissue_shift(kin, q, truth, sta_rng(4), 2.0), 2.0 * shift)
    np.testing.assert_array_equal(soft_tissue_shift(kin, q, truth, sta_rng(4), 0.0), 0.0)
    q[:, STATE_INDEX["R_PIP_flex"]] = np.radians(60.0)
    moved = soft_tissue_shift(kin, q, true_points(kin, q, 0.0), sta_rng(4))
    assert np.linalg.norm(moved[0, pip]) > 0.05  # now its own joint pulls it
