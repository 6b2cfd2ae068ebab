"""Hand model: geometry checked with plain vector algebra on the computed points."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from handtrack.model.kinematics import POINT_NAMES, HandKinematics
from handtrack.model.layout import (
    DIGITS,
    FINGERS,
    N_STATES,
    POSITION_POINTS,
    STATE_INDEX,
    SUBCHAINS,
    digit_marker_labels,
)
from handtrack.model.limits import LIMITS_DEG
from handtrack.simulate.subject import make_subject

P = {n: i for i, n in enumerate(POINT_NAMES[:24])}  # markers by label
# positions-CSV names share spelling with marker labels (T_MCP ...), so index them past the markers
POS = {n: 24 + i for i, n in enumerate(POINT_NAMES[24:])}


def chain_points(digit: str) -> list[str]:
    return (
        ["T_TM", "T_MCP", "T_IP", "T_tip"] if digit == "T" else [f"{digit}_{j}" for j in ("MCP", "PIP", "DIP", "tip")]
    )


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    q = np.zeros((n, N_STATES))
    q[:, :3] = rng.normal(0, 300, (n, 3))
    q[:, 3:6] = rng.uniform(-1.2, 1.2, (n, 3))
    for name, (lo, hi) in LIMITS_DEG.items():
        q[:, STATE_INDEX[name]] = np.radians(rng.uniform(lo, hi, n))
    return q


@pytest.fixture(params=["right", "left"])
def kin(request) -> HandKinematics:
    return HandKinematics(make_subject(7, hand=request.param))


def test_segment_lengths_constant_under_motion(kin, rng):
    pts = kin.points_many(random_states(rng, 200))
    for d in DIGITS:
        names = chain_points(d)
        for (a, b), length in zip(zip(names, names[1:]), kin.model.digits[d].lengths_mm):
            seg = np.linalg.norm(pts[:, POS[b]] - pts[:, POS[a]], axis=1)
            np.testing.assert_allclose(seg, length, atol=1e-9)
        # base joint rigid on the palm: its distance to the wrist centre never changes
        base = np.linalg.norm(pts[:, POS[names[0]]] - pts[:, POS["wrist"]], axis=1)
        np.testing.assert_allclose(base, np.linalg.norm(kin.model.digits[d].base_mm), atol=1e-9)
    # bracelet: a rigid rectangle of the subject's length and width
    wr = pts[:, :4]
    np.testing.assert_allclose(np.linalg.norm(wr[:, 0] - wr[:, 1], axis=1), kin.model.bracelet_length_mm, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(wr[:, 1] - wr[:, 2], axis=1), kin.model.bracelet_width_mm, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", wr[:, 0] - wr[:, 1], wr[:, 1] - wr[:, 2]), 0.0, atol=1e-9)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    cos = np.einsum("ij,ij->i", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def test_joint_markers_on_sphere_at_half_flexion(kin, rng):
    q = random_states(rng, 300)
    pts = kin.points_many(q)
    m = kin.model
    for d in DIGITS:
        labels = digit_marker_labels(d)
        centres = chain_points(d)
        flex_states = (
            ["T_TM_flex", "T_MCP_flex", "T_IP_flex"]
            if d == "T"
            else [f"{d}_MCP_flex", f"{d}_PIP_flex", f"{d}_DIP_flex"]
        )
        for j in range(3):
            v = pts[:, P[labels[j]]] - pts[:, POS[centres[j]]]
            np.testing.assert_allclose(
                np.linalg.norm(v, axis=1), m.thickness_mm[labels[j]] / 2 + m.marker_height_mm, atol=1e-9
            )
            distal = pts[:, POS[centres[j + 1]]] - pts[:, POS[centres[j]]]
            theta = np.degrees(q[:, STATE_INDEX[flex_states[j]]])
            # zero flexion: marker dorsal, perpendicular to the distal segment; it turns by theta/2
            np.testing.assert_allclose(_angle_deg(v, distal), 90.0 + theta / 2, atol=1e-7)
            if j < 2:  # marker stays in the digit plane spanned by the next two segments
                after = pts[:, POS[centres[j + 2]]] - pts[:, POS[centres[j + 1]]]
                normal = np.cross(distal, after)
                ok = np.linalg.norm(normal, axis=1) > 1e-3 * 40 * 25  # skip nearly straight joints
                dist = np.einsum("ij,ij->i", v, normal)[ok] / np.linalg.norm(normal[ok], axis=1)
                np.testing.assert_allclose(dist, 0.0, atol=1e-7)
        tip_v = pts[:, P[labels[3]]] - pts[:, POS[centres[3]]]
        np.testing.assert_allclose(
            np.linalg.norm(tip_v, axis=1), m.thickness_mm[labels[3]] / 2 + m.marker_height_mm, atol=1e-9
        )
        last = pts[:, POS[centres[3]]] - pts[:, POS[centres[2]]]
        np.testing.assert_allclose(np.einsum("ij,ij->i", tip_v, last), 0.0, atol=1e-7)


def test_flexion_is_palmar_and_zero_is_straight():
    kin = HandKinematics(make_subject(2))
    q = np.zeros(N_STATES)
    pts = kin.points(q)
    for d in FINGERS:  # straight finger at zero: MCP, PIP, DIP, tip collinear
        c = [pts[POS[n]] for n in chain_points(d)]
        assert np.linalg.norm(np.cross(c[1] - c[0], c[3] - c[0])) < 1e-9
    q[STATE_INDEX["I_PIP_flex"]] = np.radians(60)
    bent = kin.points(q)
    # the root frame is the lab frame here, z dorsal: flexion moves the tip palmar (down)
    assert bent[POS["I_tip"], 2] < pts[POS["I_tip"], 2] - 20


def test_left_hand_is_exact_mirror(rng):
    right = HandKinematics(make_subject(5, hand="right"))
    left = HandKinematics(make_subject(5, hand="left"))
    mirror = np.diag([-1.0, 1.0, 1.0])
    for q in random_states(rng, 50):
        q0 = q.copy()
        q0[:6] = 0.0
        np.testing.assert_allclose(left.points(q0), right.points(q0) @ mirror, atol=1e-10)
        rot = Rotation.from_euler("XYZ", q[3:6]).as_matrix()
        expected = (right.points(q) - q[:3]) @ rot @ mirror @ rot.T + q[:3]
        np.testing.assert_allclose(left.points(q), expected, atol=1e-9)


def test_root_rotation_is_intrinsic_xyz(rng):
    kin = HandKinematics(make_subject(4))
    q = random_states(rng, 1)[0]
    q0 = q.copy()
    q0[:6] = 0.0
    local = kin.points(q0)
    rot = Rotation.from_euler("XYZ", q[3:6]).as_matrix()
    np.testing.assert_allclose(kin.points(q), local @ rot.T + q[:3], atol=1e-9)


def _fd_jacobian(f, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = h
        cols.append((f(x + dx) - f(x - dx)) / (2 * h))
    return np.stack(cols, axis=-1)


def _assert_jacobian_close(analytic, numeric):
    # relative to each column's size (1 mm/rad floor for columns that are nearly zero)
    scale = np.maximum(np.linalg.norm(numeric.reshape(-1, numeric.shape[-1]), axis=0), 1.0)
    err = np.linalg.norm((analytic - numeric).reshape(-1, numeric.shape[-1]), axis=0) / scale
    assert err.max() < 1e-6, err.max()


def test_full_jacobian_matches_finite_differences(kin, rng):
    for q in random_states(rng, 10):
        _, jac = kin.markers_and_jacobian(q)
        analytic = jac.copy()
        numeric = _fd_jacobian(lambda x: kin.points(x)[:24], q)
        _assert_jacobian_close(analytic, numeric)


def test_a_stack_of_states_gives_each_states_own_markers_and_jacobian(kin, rng):
    """The calibration's batched Jacobians are the single-state ones, to the bit (a calibration must not move)."""
    qs = random_states(rng, 7)
    pts, jac = kin.markers_and_jacobians_many(qs)
    assert pts.shape == (7, kin.n_markers, 3) and jac.shape == (7, kin.n_markers, 3, N_STATES)
    for t, q in enumerate(qs):
        one_pts, one_jac = kin.markers_and_jacobian(q)
        np.testing.assert_array_equal(pts[t], one_pts)
        np.testing.assert_array_equal(jac[t], one_jac)
    assert not np.array_equal(jac[0], jac[1])  # each state its own


@pytest.mark.parametrize("hand", ["right", "left"])
def test_a_joint_marker_off_its_joint_rides_the_distal_segment_and_keeps_an_exact_jacobian(hand, rng):
    """``marker_along_mm``: the offset turns with the segment distal of the joint, the rest of the marker at half
    the joint's angle (a second half turn about the marker); over the joint (0) the model is the paper's."""
    from dataclasses import replace

    model = make_subject(4, hand)
    labels = [lab for d in DIGITS for lab in digit_marker_labels(d) if not lab.endswith("TIP")]
    along = dict(zip(labels, map(float, rng.normal(0.0, 2.0, len(labels)))))
    kin_a, kin_0 = HandKinematics(replace(model, marker_along_mm=along)), HandKinematics(model)
    n = kin_a.n_markers
    for q in random_states(rng, 4):
        pts_a, pts_0 = kin_a.points(q).copy(), kin_0.points(q)
        np.testing.assert_allclose(pts_a[n:], pts_0[n:])  # the joints do not move
        for lab, (a, b) in (("I_PIP", ("I_PIP", "I_DIP")), ("T_TM", ("T_TM", "T_MCP")), ("L_DIP", ("L_DIP", "L_tip"))):
            seg = pts_0[n + POSITION_POINTS.index(b)] - pts_0[n + POSITION_POINTS.index(a)]
            shift = pts_a[kin_a.marker_set.index[lab]] - pts_0[kin_0.marker_set.index[lab]]
            np.testing.assert_allclose(shift, along[lab] * seg / np.linalg.norm(seg), atol=1e-9)
        _, jac = kin_a.markers_and_jacobian(q)
        _assert_jacobian_close(jac.copy(), _fd_jacobian(lambda x: kin_a.points(x)[:24].copy(), q))


def test_subchain_jacobians_match_finite_differences(kin, rng):
    for q in random_states(rng, 5):
        for chain in SUBCHAINS:
            qq = q.copy()
            if chain.frame in ("root", "palm"):
                qq[:6] = 0.0
            if chain.frame == "palm":
                qq[6:8] = 0.0
            states = np.array(chain.states)
            _, jac = kin.subchain_jacobian(qq, states, chain.markers)

            def f(x, qq=qq, states=states, chain=chain):
                z = qq.copy()
                z[states] = x
                return kin.points(z)[list(chain.markers)].reshape(-1)

            _assert_jacobian_close(jac, _fd_jacobian(f, qq[states]))


def test_left_and_right_built_in_any_order_keep_their_own_jacobians(rng):
    """Regression: the cached tree topology must not carry one hand's mirror into the other."""
    q = random_states(rng, 1)[0]
    for order in (("right", "left"), ("left", "right")):
        for hand in order:
            kin = HandKinematics(make_subject(9, hand=hand))
            _, jac = kin.markers_and_jacobian(q)
            _assert_jacobian_close(jac.copy(), _fd_jacobian(lambda x, kin=kin: kin.points(x)[:24], q))


def test_a_marker_off_the_midline_sits_across_its_segment_and_is_saved(tmp_path, rng):
    """A marker's offset across the digit moves it along its segment's flexion axis, whatever the pose, and the
    model file keeps it (a model without offsets is written as before, with no such key)."""
    from dataclasses import replace

    from handtrack.model.params import HandModel

    base = make_subject(3)
    moved = replace(base, marker_lateral_mm={"I_DIP": 1.5, "T_IP": -0.8})
    k0, k1 = HandKinematics(base), HandKinematics(moved)
    for _ in range(5):
        q = rng.normal(0.0, 0.4, N_STATES)
        p0, p1 = k0.points(q), k1.points(q)
        shift = p1 - p0
        moving = {POINT_NAMES.index("I_DIP"): 1.5, POINT_NAMES.index("T_IP"): 0.8}
        for i, size in moving.items():
            assert abs(np.linalg.norm(shift[i]) - size) < 1e-9
        others = [i for i in range(len(shift)) if i not in moving]
        assert np.abs(shift[others]).max() < 1e-9
        # across the segment: perpendicular to the middle phalanx (PIP -> DIP centre) the I_DIP marker rides
        seg = p0[POINT_NAMES.index("I_DIP", 24)] - p0[POINT_NAMES.index("I_PIP", 24)]
        assert abs(shift[POINT_NAMES.index("I_DIP")] @ seg) < 1e-9
    moved.save(tmp_path / "m.json")
    assert HandModel.load(tmp_path / "m.json").marker_lateral_mm == {"I_DIP": 1.5, "T_IP": -0.8}
    assert "marker_lateral_mm" not in base.to_dict()


@pytest.mark.parametrize("hand", ["right", "left"])
def test_a_wrist_with_two_axes_turns_the_palm_about_its_deviation_axis_with_an_exact_jacobian(hand, tmp_path, rng):
    """``wrist_dev_offset_mm``: the deviation axis passes that far from the wrist centre towards the middle MCP, so
    that point of the palm stays on the flexion-turned axis however the wrist deviates; the wrist centre (the
    positions' first point) stays on the flexion axis; the Jacobian stays exact; the model file keeps the offset (one
    centre is written as before, without the key)."""
    from dataclasses import replace

    from handtrack.model.params import HandModel

    base = make_subject(5, hand)
    two = replace(base, wrist_dev_offset_mm=5.0)
    k0, k2 = HandKinematics(base), HandKinematics(two)
    n, w, m = k0.n_markers, POSITION_POINTS.index("wrist"), POSITION_POINTS.index("M_MCP")
    tips = [n + POSITION_POINTS.index(f"{d}_tip") for d in DIGITS]
    for q in random_states(rng, 4):
        q[STATE_INDEX["wrist_dev"]] = rng.choice([-1.0, 1.0]) * rng.uniform(0.2, 0.4)  # 11-23 deg
        straight = q.copy()
        straight[STATE_INDEX["wrist_dev"]] = 0.0
        p_straight, p0, p2 = k0.points(straight), k0.points(q), k2.points(q)
        np.testing.assert_allclose(k2.points(straight), p_straight, atol=1e-9)  # the same hand undeviated
        np.testing.assert_allclose(p2[n + w], p0[n + w], atol=1e-9)  # the wrist centre does not move
        towards = p_straight[n + m] - p_straight[n + w]
        pivot = p_straight[n + w] + 5.0 * towards / np.linalg.norm(towards)  # the deviation axis's point
        d_straight, d0, d2 = (np.linalg.norm(p[tips] - pivot, axis=1) for p in (p_straight, p0, p2))
        np.testing.assert_allclose(d2, d_straight, atol=1e-9)  # the hand turns about that axis ...
        assert np.abs(d0 - d_straight).max() > 0.2  # ... which one centre does not
        _, jac = k2.markers_and_jacobian(q)
        _assert_jacobian_close(jac.copy(), _fd_jacobian(lambda x: k2.points(x)[:24].copy(), q))
    two.save(tmp_path / "m.json")
    assert HandModel.load(tmp_path / "m.json").wrist_dev_offset_mm == 5.0
    assert "wrist_dev_offset_mm" not in base.to_dict()
