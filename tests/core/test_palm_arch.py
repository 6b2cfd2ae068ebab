"""The palm's arch (4th/5th carpometacarpal flexion, issue 15): kinematics, calibration's decision, outputs, and
the real little finger it was built for.

A fast subset of ``benchmarks/eval_population.py --arch`` (20 subjects, both hands) and of
``benchmarks/eval_realdata.py --all``: population subject 0 (the first, not picked), right hand with an arching palm,
and the real Pinky trial bundled with the tests. Tolerances are issue 15's acceptance figures.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.fit import arch_obliquity
from handtrack.calibration.subject import Subject
from handtrack.calibration.thickness import with_estimated_thicknesses
from handtrack.cli import main
from handtrack.io import read_trial
from handtrack.io.labels import load_label_map
from handtrack.io.results import read_arch_angles, read_positions_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import ARCH, ARCH_COLUMNS, N_STATES, POSITION_POINTS, STATE_INDEX
from handtrack.model.limits import LIMITS_DEG
from handtrack.model.params import HandModel
from handtrack.simulate.population import OFFSET_MM, population_subject
from handtrack.simulate.session import simulate_session
from handtrack.tracking.api import track
from handtrack.tracking.options import TrackerOptions
from tests.core.test_model import _assert_jacobian_close, _fd_jacobian

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "realdata"
QUALISYS_MAP = ROOT / "resources" / "label_maps" / "qualisys-ganguly-2021.json"

TIPS = [POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]


@pytest.mark.parametrize("hand", ["right", "left"])
def test_the_arch_folds_the_ulnar_palm_palmar_and_its_jacobian_is_exact(hand, rng):
    model, _ = population_subject(3, hand, arch=True)
    kin = HandKinematics(model)
    assert list(kin.active_states) == list(range(N_STATES))
    q = np.zeros(N_STATES)
    flat = kin.points(q)
    q[ARCH] = np.radians(20.0)
    cupped = kin.points(q)
    n = kin.n_markers
    i_mcp, r_mcp, l_mcp = (n + POSITION_POINTS.index(f"{d}_MCP") for d in "IRL")
    cmc = [n + len(POSITION_POINTS) + k for k in range(2)]  # R_CMC, L_CMC follow the positions' points
    dorsal = np.array([0.0, 0.0, 1.0])  # the root frame's z at zero root states, either hand
    drop = (flat - cupped) @ dorsal
    assert drop[l_mcp] > drop[r_mcp] > 2.0 and abs(drop[i_mcp]) < 1e-9  # the little MCP folds most, index none
    np.testing.assert_allclose(cupped[cmc], flat[cmc], atol=1e-9)  # the joint centres stay on the palm
    seg = np.linalg.norm(cupped[l_mcp] - cupped[cmc[1]]), np.linalg.norm(flat[l_mcp] - flat[cmc[1]])
    assert abs(seg[0] - seg[1]) < 1e-9  # the metacarpal turns rigidly about its CMC joint
    for _ in range(5):
        q = rng.normal(0.0, 0.4, N_STATES)
        q[:3] = rng.normal(0.0, 200.0, 3)
        _, jac = kin.markers_and_jacobian(q)
        analytic = jac.copy()
        _assert_jacobian_close(analytic, _fd_jacobian(lambda x: kin.points(x)[:n], q))


def test_a_rigid_palm_model_never_moves_the_arch_state():
    model, _ = population_subject(3, "right")
    kin = HandKinematics(model)
    assert model.arch is None and ARCH not in kin.active_states
    q = np.zeros(N_STATES)
    before = kin.points(q)
    q[ARCH] = 0.5
    np.testing.assert_array_equal(kin.points(q), before)


def test_a_model_with_the_arch_is_saved_and_read_back(tmp_path):
    model, _ = population_subject(4, "left", arch=True)
    model.save(tmp_path / "m.json")
    back = HandModel.load(tmp_path / "m.json")
    assert back.arch == model.arch
    rigid, _ = population_subject(4, "left")
    assert "arch" not in rigid.to_dict()  # a rigid palm's file is as it was


@pytest.fixture(scope="module")
def arched(tmp_path_factory):
    out = tmp_path_factory.mktemp("arch0")
    simulate_session(out, 0, hand="right", offset_mm=OFFSET_MM, population=True, arch=True)
    cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
    return out, cal


def test_calibration_fits_the_arch_a_trial_shows_and_tracking_follows_it(arched, tmp_path):
    """Arch angle RMSE <= 2 deg (CMC4 and CMC5), ring and little tips <= 1.5 mm; the CSVs carry the arch."""
    out, cal = arched
    model = cal.model
    assert model.arch is not None
    assert any(n.startswith("palm arch fitted") for n in cal.report.notes)
    assert next(c for c in cal.report.checks if c.item == "ring/little arch CMC4/CMC5").verdict == "pass"
    # the rigid palm's fit misfits the ring and little markers by 0.7-2 mm; the arch explains them, so no digit's
    # marker offsets are held harder (read before the arch, this hand's ring and little were held 14x and 97x)
    assert not any(n.startswith("markers' offsets across the digit held") for n in cal.report.notes)
    res = track(model, read_trial(out / "pinch.c3d").select(), TrackerOptions())
    truth = read_arch_angles(out / "truth" / "pinch_angles.csv")
    assert truth is not None and truth[:, 1].max() > 8.0  # the simulated palm really cups
    est = np.degrees(res.states[:, ARCH])[:, None] * np.array([model.arch.ratio, 1.0])
    rmse = np.sqrt(np.nanmean((est - truth) ** 2, axis=0))
    assert rmse.max() <= 2.0, rmse.round(2)
    pos = read_positions_csv(out / "truth" / "pinch_positions.csv")
    err = np.linalg.norm(res.positions(model)[:, TIPS] - pos[:, TIPS], axis=2)
    tips = np.sqrt(np.nanmean(err**2, axis=0))
    assert tips[3:].max() <= 1.5 and tips.max() <= 1.5, tips.round(2)
    # the command line writes the arch's columns where interfaces.md puts them
    model.save(tmp_path / "m.json")
    angles, positions = tmp_path / "a.csv", tmp_path / "p.csv"
    assert main(["track", str(tmp_path / "m.json"), str(out / "pinch.c3d"), "-o", str(angles),
                 "--positions", str(positions)]) == 0  # fmt: skip
    header = angles.read_text().splitlines()[0].split(",")
    assert header[header.index("n_missing") + 1 : header.index("n_missing") + 3] == list(ARCH_COLUMNS)
    assert header[-2:] == ["fit_rms_mm", "flags"]
    written = read_arch_angles(angles)
    np.testing.assert_allclose(written, est, atol=2e-3)
    assert positions.read_text().splitlines()[0].split(",")[-6:] == [
        f"{p}_{a}_mm" for p in ("R_CMC", "L_CMC") for a in "xyz"
    ]


def test_shared_jacobian_evaluations_give_the_model_one_evaluation_per_parameter_gives(arched, monkeypatch):
    """The bundle adjustment's finite differences perturb parameters that move disjoint markers together. With the
    arch, whose axis moves nothing while the arch is straight, the model is the same, to the bit, as with one
    evaluation per parameter; and the arch's parameters are found to move the ring and little markers."""
    from handtrack.calibration import fit

    out, _ = arched
    trial = read_trial(out / "calibration.c3d").select()
    subject = Subject.load(out / "subject.json")
    grouped = calibrate(subject, [trial], max_frames=120)
    calls = []

    def spy(moves, params):
        calls.append(moves)
        return [[i] for i in params]

    monkeypatch.setattr(fit, "_disjoint_groups", spy)
    single = calibrate(subject, [trial], max_frames=120)
    assert grouped.model.arch is not None
    assert grouped.model.to_dict() == single.model.to_dict()
    labels = np.array(single.model.marker_set.labels)[fit.observed_rows(single.model)]
    obliquity, ratio = calls[-1][-2:]  # the last fit has the arch; its two parameters come last
    assert {lab[0] for lab in labels[obliquity]} == {"R", "L"}  # the axis tilts both metacarpals' paths
    assert {lab[0] for lab in labels[ratio]} == {"R"}  # CMC4 = ratio x CMC5: the 4th alone


def test_calibration_keeps_a_rigid_palm_rigid(tmp_path, monkeypatch):
    """A palm that does not arch is kept rigid. And the priors of the fit that decides so hold the arch's axis
    obliquity and ratio with their stated SDs (45 +- 30 deg, 0.5 +- 0.15): linearised where the arch is straight,
    where neither moves a marker, the fit's own SDs of them are the priors' (their weights were once the SDs' ratio
    to the marker noise unsquared: 0.27 for the ratio)."""
    from handtrack.calibration import fit

    calls = []
    bundle_adjust = fit.bundle_adjust

    def spy(packing, observed, angles0, *args, **kwargs):
        calls.append((packing, observed, angles0))
        return bundle_adjust(packing, observed, angles0, *args, **kwargs)

    monkeypatch.setattr(fit, "bundle_adjust", spy)
    out = tmp_path / "rigid"
    simulate_session(out, 0, hand="right", offset_mm=OFFSET_MM, population=True)
    cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
    assert cal.model.arch is None
    assert any(n.startswith("palm kept rigid") for n in cal.report.notes)
    assert read_arch_angles(out / "truth" / "pinch_angles.csv") is None
    packing, observed, angles0 = next(c for c in calls if c[0].arch)  # the decision's fit, its arch flat at first
    assert np.all(angles0[:, -1] == 0.0)
    straight = bundle_adjust(packing, observed[:100], angles0[:100], iterations=1)  # linearised at the start
    np.testing.assert_allclose(
        straight.param_sd[packing.arch_params], [fit.ARCH_OBLIQUITY_SD, fit.ARCH_RATIO_SD], rtol=1e-3
    )


def test_the_real_little_finger_fits_with_the_arch():
    """Pinky_flexion_trial0: the rigid palm left the little finger 3.8 mm RMS from its markers; with the arch it
    fits within 3 mm, and its MCP stays within the physiological range without joint limits. Its markers misfit,
    so the fit is run again with their offsets held harder, which moves the arch too: the report's note on the arch
    gives the saved model's ratio and axis (it had given the arch before that refit: a ratio of 1.09 here where the
    model has 1.01; 0.70 and 61 deg on this trial's five-trial placement, whose model has 0.75 and 64)."""
    data = read_trial(DATA / "qualisys-hand-flexion" / "Pinky_flexion_trial0.csv").select(
        label_map=load_label_map(QUALISYS_MAP)
    )
    cal = calibrate(with_estimated_thicknesses({"subject": "ganguly2021", "hand": "right"}, [data]), [data])
    model = cal.model
    assert model.arch is not None
    assert any(n.startswith("markers' offsets across the digit held") for n in cal.report.notes)  # the refit ran
    note = next(n for n in cal.report.notes if n.startswith("palm arch fitted"))
    assert f"the 4th {model.arch.ratio:.2f} times" in note, (note, model.arch.ratio)
    assert f"axis {np.degrees(arch_obliquity(model.arch)):.0f} deg oblique" in note, note
    free = track(model, data, replace(TrackerOptions(), joint_limits=False))
    assert np.isfinite(free.states).all()
    kin = HandKinematics(model)
    err = np.linalg.norm(kin.points_many(free.states)[:, : kin.n_markers] - data.points, axis=2)
    for d in "RL":
        rms = float(np.sqrt(np.nanmean(err[:, list(model.marker_set.digit_rows(d))] ** 2)))
        assert rms <= 3.0, (d, rms)
    lo, hi = LIMITS_DEG["L_MCP_flex"]
    mcp = np.degrees(free.states[:, STATE_INDEX["L_MCP_flex"]])
    assert lo <= mcp.min() and mcp.max() <= hi, (mcp.min(), mcp.max())


def test_a_little_finger_thrown_off_with_its_arch_is_re_solved_with_the_arch(arched):
    """The little finger and the palm's arch thrown off together (arch +25 deg, little MCP +40 deg), the filter sure
    of it: the little finger's markers fail the gate, it is lost and re-solved, and the arch restarts with it (it
    moves the ring and little fingers; left with its covariance, it was still 5.6 deg off 10 frames later, the
    little MCP carrying its error). Within 10 frames the little tip is within 2 mm of the truth and the arch within
    2 deg of it (measured here 1.1 mm and 1.1 deg; on arched population subjects 0-3, both hands, the arch 0.46-1.34
    deg off at frame 10, against 0.50-5.65 before the arch restarted with the finger)."""
    from handtrack.tracking.tracker import Tracker

    out, cal = arched
    model = cal.model
    data = read_trial(out / "pinch.c3d").select()
    pos = read_positions_csv(out / "truth" / "pinch_positions.csv")
    arch_true = read_arch_angles(out / "truth" / "pinch_angles.csv")[:, 1]  # CMC5, the arch state's own angle
    tracker, kin = Tracker(model, data.rate_hz, TrackerOptions()), HandKinematics(model)
    tip = kin.n_markers + TIPS[4]
    at, err, arch_err, events = 600, [], [], []
    for t in range(at + 12):
        x = tracker.step(data.points[t])
        if t == at:
            tracker.x[ARCH] += np.radians(25.0)
            tracker.x[STATE_INDEX["L_MCP_flex"]] += np.radians(40.0)
            tracker.bank.p3[:] *= 1e-4
        if t > at:
            err.append(np.linalg.norm(kin.points(x)[tip] - pos[t, TIPS[4]]))
            arch_err.append(abs(np.degrees(x[ARCH]) - arch_true[t]))
            events.append(tracker.events)
    err, arch_err = np.array(err), np.array(arch_err)
    assert err[0] > 20, err.round(1)  # it really was off
    assert any("reinit:L" in e for e in events[:10]), events
    assert err[9] < 2.0 and arch_err[9] < 2.0, (err.round(1), arch_err.round(1))


def test_an_arch_turning_cmc4_against_cmc5_is_flagged(arched):
    """Real hands flex the 4th and 5th carpometacarpal joints together. A fitted arch whose ratio is negative
    (Middle_flexion_trial0 calibrated on itself: -0.18, its ring and little fingers at rest) is no arch but a misfit
    taken up, and the report says so on the ring's card; a rigid palm has no such check."""
    from handtrack.calibration.checks import arch_checks
    from handtrack.calibration.quality import card_of

    model = arched[1].model
    (check,) = arch_checks(model)
    assert check.verdict == "pass" and check.value == model.arch.ratio > 0
    (against,) = arch_checks(replace(model, arch=replace(model.arch, ratio=-0.18)))
    assert against.verdict == "warn" and "against the 5th" in against.hint and card_of(against) == "ring"
    assert arch_checks(replace(model, arch=None)) == []
