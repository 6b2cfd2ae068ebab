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
