"""The simulator and `handtrack simulate`: output readable by plain ezc3d, exact contacts."""

from __future__ import annotations

import json

import ezc3d
import numpy as np

from handtrack.calibration.subject import Subject
from handtrack.cli import main
from handtrack.io.results import read_angles_csv, read_positions_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import ANGLE_COLUMNS, MARKER_LABELS, POSITION_POINTS
from handtrack.model.params import HandModel
from handtrack.simulate.session import read_contacts
from handtrack.simulate.trials import RATE_HZ


def test_cli_simulate_writes_a_session(tmp_path, capsys):
    assert main(["simulate", str(tmp_path / "s"), "--seed", "4"]) == 0
    out = tmp_path / "s"
    for name in ("calibration", "pinch", "grasp"):
        c = ezc3d.c3d(str(out / f"{name}.c3d"))
        assert tuple(c["parameters"]["POINT"]["LABELS"]["value"]) == MARKER_LABELS
        assert float(c["parameters"]["POINT"]["RATE"]["value"][0]) == RATE_HZ
        assert c["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"
        assert (out / "truth" / f"{name}_angles.csv").read_text().splitlines()[0] == ",".join(ANGLE_COLUMNS)
    cal = ezc3d.c3d(str(out / "calibration.c3d"))
    assert cal["data"]["points"].shape[2] == 30 * 120
    subject = Subject.load(out / "subject.json")  # validates every field
    assert subject.subject == "SIM04"
    assert json.loads((out / "subject.json").read_text())["hand"] == "right"
    assert "simulated subject seed 4" in capsys.readouterr().out


def test_pinch_contacts_put_tips_at_half_sum_of_thicknesses(sim_session):
    contacts = read_contacts(sim_session / "truth" / "pinch_contacts.csv")
    assert [c.digit for c in contacts] == [d for d in "IMRL" for _ in range(5)]
    pos = read_positions_csv(sim_session / "truth" / "pinch_positions.csv")
    thick = json.loads((sim_session / "subject.json").read_text())["thickness_mm"]
    idx = {p: i for i, p in enumerate(POSITION_POINTS)}
    for c in contacts:
        assert c.end_frame - c.start_frame >= RATE_HZ * 0.9  # ~1 s each
        d = np.linalg.norm(
            pos[c.start_frame : c.end_frame, idx["T_tip"]] - pos[c.start_frame : c.end_frame, idx[f"{c.digit}_tip"]],
            axis=1,
        )
        expected = (thick["T_TIP"] + thick[f"{c.digit}_TIP"]) / 2
        np.testing.assert_allclose(d, expected, atol=0.01)
        before = np.linalg.norm(pos[c.start_frame - 40, idx["T_tip"]] - pos[c.start_frame - 40, idx[f"{c.digit}_tip"]])
        assert before > expected + 5  # and apart between contacts


def test_markers_are_model_plus_noise(sim_session):
    model = HandModel.load(sim_session / "truth" / "model.json")
    angles = read_angles_csv(sim_session / "truth" / "grasp_angles.csv")
    q = angles[:, 2:-1].copy()
    q[:, 3:] = np.radians(q[:, 3:])
    truth = HandKinematics(model).points_many(q)[:, :24]
    c = ezc3d.c3d(str(sim_session / "grasp.c3d"))
    obs = np.transpose(c["data"]["points"][:3], (2, 1, 0))
    err = np.linalg.norm(obs - truth, axis=2)
    seen = np.isfinite(err)
    # 0.4 mm per-axis noise and 0.3 mm offsets: 3-D error ~ sqrt(3 * (0.4^2 + 0.3^2)) ~ 0.87 mm rms
    assert 0.6 < np.sqrt(np.mean(err[seen] ** 2)) < 1.1
    missing = 1 - seen[:, 4:].mean()
    assert 0.01 < missing < 0.06  # ~3 % occlusion on digit markers, in bursts
    assert (angles[:, -1] == (~seen).sum(axis=1)).all()  # n_missing column counts them


def test_the_flexion_trial_moves_as_the_real_flexions_and_leaves_the_other_trials_as_they_were(tmp_path):
    """``flexion=True`` adds ``flexion.c3d`` (each finger flexed and extended in turn) without changing a sample of
    the other trials, and it moves as the 18 real Qualisys flexion trials' moving fingers do
    (``benchmarks/motion_predictability.py``: 102 deg/s RMS, holding the angle 100 ms ahead 8.8 deg RMS wrong and
    continuing its rate 0.80 x that). The pinch and grasp move at 36 deg/s and a held angle is 3.6 deg wrong
    100 ms ahead; the bounds are the real figures' +-40 %."""
    from handtrack.io import read_trial
    from handtrack.model.layout import STATE_INDEX
    from handtrack.simulate.population import OFFSET_MM
    from handtrack.simulate.session import simulate_session

    plain, flex = tmp_path / "plain", tmp_path / "flex"
    simulate_session(plain, 7, hand="left", offset_mm=OFFSET_MM, population=True, calibration_s=8.0)
    written = simulate_session(flex, 7, hand="left", offset_mm=OFFSET_MM, population=True, calibration_s=8.0,
                               flexion=True)  # fmt: skip
    assert set(written) == {"subject", "calibration", "pinch", "grasp", "flexion"}
    assert not (plain / "flexion.c3d").exists()
    for trial in ("calibration", "pinch", "grasp"):
        np.testing.assert_array_equal(
            read_trial(plain / f"{trial}.c3d").points, read_trial(flex / f"{trial}.c3d").points
        )
    truth = read_angles_csv(flex / "truth" / "flexion_angles.csv")[:, 2:-1]
    assert len(truth) == read_trial(flex / "flexion.c3d").n_frames
    k = round(0.1 * RATE_HZ)  # 100 ms
    w = round(0.025 * RATE_HZ)
    rates, hold, cv = [], [], []
    for d in "IMRL":
        for j in ("MCP", "PIP", "DIP"):
            g = truth[:, STATE_INDEX[f"{d}_{j}_flex"]]
            assert np.ptp(np.percentile(g, [2, 98])) >= 15.0, (d, j)  # every finger's joints move through the trial
            t = np.arange(w, len(g) - k)
            rates.append(np.diff(g) * RATE_HZ)
            hold.append(g[t + k] - g[t])
            cv.append(g[t + k] - g[t] - k * (g[t] - g[t - w]) / w)
    rms = [float(np.sqrt(np.mean(np.concatenate(x) ** 2))) for x in (rates, hold, cv)]
    assert 60.0 <= rms[0] <= 145.0, rms  # deg/s
    assert 5.3 <= rms[1] <= 12.3, rms  # deg
    assert 0.48 <= rms[2] / rms[1] <= 1.12, rms


def test_a_sessions_markers_are_placed_once_for_all_its_trials():
    """``observe(placement=)``: the later trials keep the first trial's placement offsets (markers stay stuck on
    between trials) while their noise and occlusions are drawn as without it; without it each trial has its own."""
    from handtrack.simulate.subject import make_subject
    from handtrack.simulate.trials import calibration_trajectory, observe

    kin = HandKinematics(make_subject(1, "right"))
    q = calibration_trajectory(np.random.default_rng(0), 2.0)
    placement: dict = {}
    first, _ = observe(kin, q, np.random.default_rng(1), noise_mm=0.0, occlusion=0.0, placement=placement)
    again, _ = observe(kin, q, np.random.default_rng(2), noise_mm=0.0, occlusion=0.0, placement=placement)
    anew, _ = observe(kin, q, np.random.default_rng(2), noise_mm=0.0, occlusion=0.0)
    np.testing.assert_allclose(again, first, atol=1e-9)  # the same skin offsets: the same markers
    assert np.abs(anew - first).max() > 0.1  # a placement of its own (0.3 mm SD per axis)
    # the first trial's draw is its own, and the noise and occlusions of a later one are what they would have been
    plain, _ = observe(kin, q, np.random.default_rng(1))
    kept, _ = observe(kin, q, np.random.default_rng(1), placement={})
    np.testing.assert_array_equal(kept, plain)
