"""Tracking against the simulator's ground truth (seeds not used for tuning), and bad input.

The acceptance conditions of the tracking issue are 0.4 mm marker noise and ~3 % occlusion
bursts; the ``session`` fixture simulates exactly those (no fixed placement offsets). The
``offset_session`` adds the simulator's default 0.3 mm placement offsets, under which the
positional criteria are checked too (offsets bias joint angles by up to a few degrees: a
marker 0.3 mm off its midline at a 10 mm radius reads as ~2-3 deg; see the closing note).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from handtrack.calibration.calibrate import CalibrationError, calibrate
from handtrack.calibration.subject import Subject
from handtrack.cli import main
from handtrack.io import read_trial
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.results import read_angles_csv, read_positions_csv
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import (
    ANGLE_COLUMNS,
    DIGITS,
    MARKER_INDEX,
    POSITION_COLUMNS,
    POSITION_POINTS,
    STATE_INDEX,
    digit_marker_labels,
)
from handtrack.model.limits import state_bounds
from handtrack.model.params import HandModel
from handtrack.simulate.session import read_contacts, simulate_session
from handtrack.simulate.subject import make_subject
from handtrack.tracking import ekf, kernels
from handtrack.tracking.api import track
from handtrack.tracking.baseline import FramewiseSolver
from handtrack.tracking.coupling import _line as coupling_line
from handtrack.tracking.coupling import coupling_step
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.smoother import coupling_bridge
from handtrack.tracking.tracker import Tracker, usable_for_init

TIPS = [POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
FLEX = [f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")] + ["T_IP_flex"]


@pytest.fixture(scope="module", params=[41, 42], ids=lambda s: f"seed{s}")
def session(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"trk{request.param}")
    simulate_session(out, seed=request.param, offset_mm=0.0)
    subject = Subject.load(out / "subject.json")
    model = calibrate(subject, [read_trial(out / "calibration.c3d").select()]).model
    return out, model


def _truth(out, trial):
    angles = read_angles_csv(out / "truth" / f"{trial}_angles.csv")[:, 2:-1]
    return read_positions_csv(out / "truth" / f"{trial}_positions.csv"), angles


def _errors(result, model, out, trial):
    pos, ang = _truth(out, trial)
    tips = np.sqrt(np.mean(np.sum((result.positions(model)[:, TIPS] - pos[:, TIPS]) ** 2, axis=2), axis=0))
    flex = [
        np.sqrt(np.mean((np.degrees(result.states[:, STATE_INDEX[n]]) - ang[:, STATE_INDEX[n]]) ** 2)) for n in FLEX
    ]
    return tips, np.array(flex)


@pytest.mark.parametrize("trial", ["pinch", "grasp"])
def test_accuracy_against_truth(session, trial):
    out, model = session
    result = track(model, read_trial(out / f"{trial}.c3d").select())
    tips, flex = _errors(result, model, out, trial)
    assert tips.max() <= 2.0, tips  # fingertip-centre RMSE, every digit
    assert flex.max() <= 3.0, dict(zip(FLEX, flex.round(2)))  # PIP, DIP, IP flexion RMSE
    assert np.isfinite(result.states).all()  # zero frames lost


@pytest.fixture(scope="module")
def offset_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("trk_offsets")
    simulate_session(out, seed=43)  # default placement offsets (0.3 mm SD)
    subject = Subject.load(out / "subject.json")
    return out, calibrate(subject, [read_trial(out / "calibration.c3d").select()]).model


def test_positions_with_placement_offsets(offset_session):
    out, model = offset_session
    result = track(model, read_trial(out / "pinch.c3d").select())
    tips, _ = _errors(result, model, out, "pinch")
    assert tips.max() <= 2.0, tips
    test_pinch_contact_error(offset_session)


def test_pinch_contact_error(session):
    out, model = session
    result = track(model, read_trial(out / "pinch.c3d").select())
    pos = result.positions(model)
    for digit in "IMRL":
        errs = []
        for c in read_contacts(out / "truth" / "pinch_contacts.csv"):
            if c.digit == digit:
                d = np.linalg.norm(
                    pos[c.start_frame : c.end_frame, TIPS[0]]
                    - pos[c.start_frame : c.end_frame, POSITION_POINTS.index(f"{digit}_tip")],
                    axis=1,
                )
                errs.append(np.mean(np.abs(d - c.distance_mm)))
        assert len(errs) == 5 and np.mean(errs) <= 1.5, (digit, errs)


def test_smoothing_strictly_better(session):
    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    fwd_tips, fwd_flex = _errors(track(model, data), model, out, "grasp")
    sm_tips, sm_flex = _errors(track(model, data, smooth=True), model, out, "grasp")
    assert (sm_tips < fwd_tips).all(), (fwd_tips, sm_tips)
    assert sm_flex.mean() < fwd_flex.mean()


@pytest.mark.parametrize(("scheme", "digit"), [("full", "I"), ("cascade", "T")])
def test_the_smoother_bridges_a_gap_that_ends_in_a_re_initialisation(session, scheme, digit):
    """A digit's four markers hidden for 0.4 s where its tip moves most in the grasp (a rule, not a chosen frame):
    the forward pass holds the digit and re-solves it when the markers return (flagged ``reinit:D``, once: in the
    cascade the thumb's own filter restarts with it). The backward pass smooths across that restart, so the gap is
    bridged from both ends. Restarting the backward pass there, as it did, left the gap at the forward pass's error
    (measured 0.98-1.03 of it, seeds 41/42); smoothed across it, 0.18-0.25 (the digit moves 100-130 mm in the gap,
    nonlinearly, so a random walk's bridge is no straight line through it either)."""
    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    pos, _ = _truth(out, "grasp")
    k = POSITION_POINTS.index(f"{digit}_tip")
    n = int(round(0.4 * data.rate_hz))
    moved = np.convolve(np.linalg.norm(np.diff(pos[:, k], axis=0), axis=1), np.ones(n), "valid")
    s = int(np.argmax(moved[30:-30])) + 30
    pts = data.points.copy()
    pts[s : s + n, [MARKER_INDEX[lab] for lab in digit_marker_labels(digit)]] = np.nan
    hidden = MarkerData(data.labels, data.rate_hz, pts, f"{digit} hidden")
    opts = TrackerOptions(scheme=scheme)
    fwd, smoothed = track(model, hidden, opts), track(model, hidden, opts, smooth=True)
    words = fwd.flags[s + n].split(";")
    assert f"reinit:{digit}" in words and len(set(words)) == len(words), fwd.flags[s + n]

    def gap_rmse(result):
        e = np.linalg.norm(result.positions(model)[s : s + n, k] - pos[s : s + n, k], axis=1)
        return float(np.sqrt(np.mean(e**2)))

    assert gap_rmse(fwd) > 20.0  # the gap is a real test: held still, the digit falls far behind
    assert gap_rmse(smoothed) <= 0.4 * gap_rmse(fwd), (gap_rmse(smoothed), gap_rmse(fwd))


def test_full_filter_and_baseline(session):
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    ekf_tips, _ = _errors(track(model, data), model, out, "pinch")
    full_tips, _ = _errors(track(model, data, TrackerOptions(scheme="full")), model, out, "pinch")
    assert full_tips.max() <= 2.0
    # frame-wise least squares on the same model, warm-started frame to frame
    kin = HandKinematics(model)
    solver = FramewiseSolver(kin, *state_bounds())
    vis = data.visible()
    z = np.where(vis[..., None], data.points, 0.0)
    q = track(model, MarkerData(data.labels, data.rate_hz, data.points[:1], "first")).states[0]
    states = np.empty((data.n_frames, len(q)))
    for t in range(data.n_frames):
        q, _ = solver.solve(q, z[t], vis[t])
        states[t] = q
    pos, _ = _truth(out, "pinch")
    lsq_tips = np.sqrt(np.mean(np.sum((kin.points_many(states)[:, 24:][:, TIPS] - pos[:, TIPS]) ** 2, axis=2), axis=0))
    assert ekf_tips.mean() <= lsq_tips.mean(), (ekf_tips, lsq_tips)


def test_step_api_matches_track(session):
    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    tracker = Tracker(model, data.rate_hz)
    stepped = np.array([tracker.step(frame) for frame in data.points[:300]])
    np.testing.assert_array_equal(stepped, track(model, data).states[:300])


def test_whole_digit_dropout_recovers_within_5_frames(session):
    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    pos, _ = _truth(out, "grasp")
    pts = data.points.copy()
    ring = [MARKER_INDEX[lab] for lab in digit_marker_labels("R")]
    start, stop = 600, 600 + int(2 * data.rate_hz)  # 2 s with no ring-finger marker at all
    pts[start:stop, ring] = np.nan
    result = track(model, MarkerData(data.labels, data.rate_hz, pts, "burst"))
    err = np.linalg.norm(result.positions(model)[:, TIPS[3]] - pos[:, TIPS[3]], axis=1)
    baseline = np.sqrt(np.mean(err[:start] ** 2))
    assert err[stop + 5 : stop + 60].max() <= max(3 * baseline, 2.0), err[stop : stop + 10].round(1)
    assert result.reinitialisations >= 1


def test_first_frames_without_markers_start_later(session):
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pts = data.points.copy()
    pts[:30, MARKER_INDEX["WR1"]] = np.nan
    pts[:30, MARKER_INDEX["WR2"]] = np.nan  # only 2 bracelet markers: no root frame
    result = track(model, MarkerData(data.labels, data.rate_hz, pts, "late"))
    vis = np.isfinite(pts).all(axis=2)
    expected = next(t for t in range(len(pts)) if usable_for_init(vis[t]))  # first usable frame
    assert expected >= 30 and result.init_frame == expected
    assert np.isnan(result.states[:expected]).all() and np.isfinite(result.states[expected:]).all()
    assert f"started at frame {expected}" in result.summary()


def test_gate_rejects_a_ghost_marker(session):
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pts = data.points.copy()
    ghost = MARKER_INDEX["I_TIP"]
    pts[1000:1010, ghost] += np.array([0.0, 0.0, 25.0])  # a reflection 25 mm off for 10 frames
    clean = track(model, data)
    dirty = track(model, MarkerData(data.labels, data.rate_hz, pts, "ghost"))
    assert dirty.rejected[1000:1010].sum() >= 9
    k = POSITION_POINTS.index("I_tip")
    drift = np.linalg.norm(dirty.positions(model)[1000:1010, k] - clean.positions(model)[1000:1010, k], axis=1)
    assert drift.max() < 3.0


def test_cli_track_outputs(session, tmp_path, capsys):
    out, model = session
    model.save(tmp_path / "MODEL.json")
    code = main(
        [
            "track",
            str(tmp_path / "MODEL.json"),
            str(out / "pinch.c3d"),
            "-o",
            str(tmp_path / "a.csv"),
            "--positions",
            str(tmp_path / "p.csv"),
        ]
    )
    assert code == 0
    lines = (tmp_path / "a.csv").read_text().splitlines()
    # interfaces.md's columns, then the optional fit_rms_mm and flags it allows after n_missing
    assert lines[0] == ",".join(ANGLE_COLUMNS + ("fit_rms_mm", "flags"))
    assert len(lines) == 1 + read_trial(out / "pinch.c3d").n_frames
    assert (tmp_path / "p.csv").read_text().splitlines()[0] == ",".join(POSITION_COLUMNS)
    summary = capsys.readouterr().out
    assert "rejected samples" in summary and "us per frame" in summary
    api = track(model, read_trial(out / "pinch.c3d").select())
    np.testing.assert_allclose(read_angles_csv(tmp_path / "a.csv")[:, 10], np.degrees(api.states[:, 8]), atol=1e-4)


def test_cli_bad_inputs(session, tmp_path, capsys):
    out, model = session
    model.save(tmp_path / "MODEL.json")
    data = read_trial(out / "pinch.c3d").select()
    # a trial missing a required label
    from handtrack.io import write_trial

    write_trial(MarkerData(data.labels[:-1], data.rate_hz, data.points[:, :-1], "x"), tmp_path / "nolabel.c3d")
    assert (
        main(["track", str(tmp_path / "MODEL.json"), str(tmp_path / "nolabel.c3d"), "-o", str(tmp_path / "a.csv")]) == 2
    )
    assert "missing required marker label(s): L_TIP" in capsys.readouterr().err
    # a model for another protocol
    d = json.loads((tmp_path / "MODEL.json").read_text())
    d["protocol"] = "vicon-hand-26"
    (tmp_path / "other.json").write_text(json.dumps(d))
    assert main(["track", str(tmp_path / "other.json"), str(out / "pinch.c3d"), "-o", str(tmp_path / "a.csv")]) == 2
    assert "marker protocol 'vicon-hand-26'" in capsys.readouterr().err
    assert not (tmp_path / "a.csv").exists()


def test_model_for_the_other_hand_is_refused(session):
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    left = HandModel.from_dict({**model.to_dict(), "hand": "left"})
    with pytest.raises(CalibrationError, match="another hand"):
        track(left, data)


def test_no_usable_frame_is_an_error(session):
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pts = data.points[:50].copy()
    pts[:, :2] = np.nan
    with pytest.raises(TrialFormatError, match="no frame has the markers needed"):
        track(model, MarkerData(data.labels, data.rate_hz, pts, "dead"))


def test_one_step_path_whether_stepped_run_or_smoothed(session):
    """Frame by frame (live), a whole-trial run (track) and the smoother's history-keeping forward pass
    are one compiled step: the same states to the bit, and the same coupling statistics."""
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pts = data.points[:1500]
    for options in (TrackerOptions(), TrackerOptions(scheme="full", process="constant_velocity")):
        live = Tracker(model, data.rate_hz, options)
        a = np.array([live.step(z) for z in pts])
        whole = Tracker(model, data.rate_hz, options)
        log = whole.log(len(pts), history=True)
        whole.run(pts, log)
        np.testing.assert_array_equal(a, log.states)
        np.testing.assert_array_equal(log.hist_x[1:, 1], log.states[1:])  # the history's posteriors
        np.testing.assert_array_equal(live.coupling.stats, whole.coupling.stats)


def test_the_smoother_bridges_a_coupled_gap_from_the_offset_before_it_to_the_one_after(session):
    """Where a coupling held the index DIP (frames 10-19), the bridge's target goes linearly from the smoothed
    residual DIP - a PIP at frame 9 to the one at frame 20; a gap at the start holds the end after it, one at
    the end the end before it; frames no coupling held are left to the line (NaN)."""
    _, model = session
    tracker = Tracker(model, 120.0)
    cp = tracker.coupling
    c = next(k for k in range(len(cp.filt)) if tracker.filters[cp.filt[k]].idx[cp.j[k]] == STATE_INDEX["I_DIP_flex"])
    assert tracker.filters[cp.filt[c]].idx[cp.i[c]] == STATE_INDEX["I_PIP_flex"]
    n = 40
    log = tracker.log(n, history=True)
    log.coupled[0:4, c] = (0.7, -0.3)  # what the forward run applied (its slope, its target)
    log.coupled[10:20, c] = (0.6, 0.05)
    log.coupled[35:, c] = (0.5, 0.0)
    smoothed = np.zeros((n, len(STATE_INDEX)))
    pip = np.linspace(0.2, 1.0, n)
    smoothed[:, STATE_INDEX["I_PIP_flex"]] = pip
    offset = np.linspace(0.0, 0.2, n)  # the smoothed DIP's residual from the gap's slope drifts
    smoothed[:, STATE_INDEX["I_DIP_flex"]] = 0.6 * pip + offset
    bridge = coupling_bridge(log, tracker, smoothed)
    k = np.arange(10, 20)
    np.testing.assert_allclose(bridge[10:20, c, 0], 0.6)
    np.testing.assert_allclose(bridge[10:20, c, 1], offset[9] + (k - 9) / 11 * (offset[20] - offset[9]))
    dip = smoothed[:, STATE_INDEX["I_DIP_flex"]]
    np.testing.assert_allclose(bridge[0:4, c, 1], dip[4] - 0.7 * pip[4])
    np.testing.assert_allclose(bridge[35:, c, 1], dip[34] - 0.5 * pip[34])
    free = np.ones(n, bool)
    free[[*range(4), *range(10, 20), *range(35, n)]] = False
    assert np.isnan(bridge[free, c]).all()
    others = np.delete(np.arange(len(cp.filt)), c)
    assert np.isnan(bridge[:, others]).all()
    log.coupled[:] = np.nan
    assert coupling_bridge(log, tracker, smoothed) is None  # nothing coupled: no second pass


def test_a_hidden_mcp_marker_leaves_the_dip_offset_following_the_nail(session):
    """The offset a coupling keeps for the next gap is read on every frame the coupling does not hold its joint.
    With the index MCP marker hidden, the DIP-PIP coupling's offset still follows the DIP (the nail is seen); when
    the nail goes too, the DIP is held at the line plus the offset of that last frame; while a coupling holds its
    joint (the PIP, once the DIP marker goes as well), its offset stays."""
    _, model = session
    tracker = Tracker(model, 120.0)
    cp, book, cfg, bank = tracker.coupling, tracker.book, tracker.config, tracker.bank

    def coupling(driver, driven):
        return next(k for k in range(len(cp.filt)) if tracker.filters[cp.filt[k]].idx[cp.i[k]] == STATE_INDEX[driver]
                    and tracker.filters[cp.filt[k]].idx[cp.j[k]] == STATE_INDEX[driven])  # fmt: skip

    dip, pip = coupling("I_PIP_flex", "I_DIP_flex"), coupling("I_MCP_flex", "I_PIP_flex")
    i_mcp, i_pip, i_dip = (STATE_INDEX[f"I_{j}_flex"] for j in ("MCP", "PIP", "DIP"))
    x, st = book.x, cp.stats
    book.valid[:], book.accepted[:] = True, True
    x[[i_mcp, i_pip, i_dip]] = 0.3, 0.5, 0.45
    coupling_step(x, book.v, bank, book, cp, cfg, 0)  # every marker seen
    book.valid[MARKER_INDEX["I_MCP"]] = False
    x[i_dip] = 0.6
    a, b, _ = coupling_line(st[dip].copy())
    coupling_step(x, book.v, bank, book, cp, cfg, 1)
    assert st[dip, 6] == pytest.approx(0.6 - a * 0.5 - b)
    book.valid[MARKER_INDEX["I_TIP"]] = False
    x[i_dip] = 0.1  # where the prediction left it: the coupling pulls it back towards the line plus the offset
    coupling_step(x, book.v, bank, book, cp, cfg, 2)
    assert tuple(st[dip, 8:10]) == pytest.approx((a, b + (0.6 - a * 0.5 - b)))
    assert x[i_dip] > 0.1
    assert np.isnan(st[pip, 8])  # the DIP marker is seen: PIP is not coupled
    pip_offset = st[pip, 6]
    book.valid[MARKER_INDEX["I_DIP"]] = False
    x[i_pip] = 0.9
    coupling_step(x, book.v, bank, book, cp, cfg, 3)
    assert np.isfinite(st[pip, 8]) and st[pip, 6] == pip_offset


def test_a_label_swap_is_flagged_and_forgotten_within_10_frames(session):
    """1 s of the index and middle DIP and tip markers swapped: every frame flagged, then back on truth."""
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pos, _ = _truth(out, "pinch")
    pts = data.points.copy()
    a = [MARKER_INDEX[lab] for lab in ("I_DIP", "I_TIP", "M_DIP", "M_TIP")]
    start, stop = 1200, 1200 + int(data.rate_hz)
    pts[start:stop, a] = pts[start:stop][:, [a[2], a[3], a[0], a[1]]]
    result = track(model, MarkerData(data.labels, data.rate_hz, pts, "swapped"))
    assert all("misfit:I" in f or "gated:I_" in f for f in result.flags[start + 3 : stop])
    assert any("reinit:I" in f for f in result.flags[start:stop])

    def tip_error(res):
        return np.linalg.norm(res.positions(model)[:, TIPS[1:3]] - pos[:, TIPS[1:3]], axis=2).max(axis=1)

    err, ref = tip_error(result), tip_error(track(model, data))
    assert err[stop : stop + 11].min() <= 2.0 and err[stop + 10] <= 2.0, err[stop : stop + 12].round(2)
    assert np.abs(err - ref)[stop + 10 : stop + 240].max() < 0.5  # from then on as if nothing had happened
    assert not any("misfit" in f for f in result.flags[stop + 10 :])


def test_fit_rms_is_the_seen_markers_distance_from_the_model(session, tmp_path):
    """``fit_rms_mm`` as written equals a recomputation from the written angles, and the truth's own fit."""
    from handtrack.io.results import read_angle_quality

    out, model = session
    a = tmp_path / "a.csv"
    assert main(["track", _save(model, tmp_path), str(out / "pinch.c3d"), "-o", str(a)]) == 0
    fit, flags = read_angle_quality(a)
    rows = read_angles_csv(a)
    data = read_trial(out / "pinch.c3d").select()
    kin = HandKinematics(model)
    states = rows[:, 2:31].copy()
    states[:, 3:] = np.radians(states[:, 3:])
    err = np.linalg.norm(kin.points_many(states)[:, : kin.n_markers] - data.points, axis=2)
    again = np.sqrt(np.nanmean(err**2, axis=1))
    assert np.abs(fit - again).max() < 0.2 and len(flags) == len(rows)  # 4-decimal degrees in the CSV
    truth = read_angles_csv(out / "truth" / "pinch_angles.csv")[:, 2:31]
    truth[:, 3:] = np.radians(truth[:, 3:])
    true_model = HandModel.load(out / "truth" / "model.json")
    true_kin = HandKinematics(true_model)
    true_fit = np.sqrt(
        np.nanmean(
            np.linalg.norm(true_kin.points_many(truth)[:, : true_kin.n_markers] - data.points, axis=2) ** 2, axis=1
        )
    )
    assert abs(np.median(fit) - np.median(true_fit)) < 0.2  # the estimate fits the markers as the truth does


def _save(model, folder):
    path = folder / "MODEL.json"
    model.save(path)
    return str(path)


def test_sd_csv_has_the_angle_rows_and_widens_while_markers_are_hidden(session, tmp_path):
    """--sd: the same rows and angle columns as the joint-angle CSV, never NaN where the angle is not, and a
    digit's SD is larger while one of its markers is hidden than while all are seen (forward and smoothed)."""
    from handtrack.io.results import SD_COLUMNS, read_sd_csv

    out, model = session
    path = _save(model, tmp_path)
    data = read_trial(out / "grasp.c3d").select()
    for extra in ([], ["--smooth"]):
        a, sd = tmp_path / "a.csv", tmp_path / "sd.csv"
        assert main(["track", path, str(out / "grasp.c3d"), "-o", str(a), "--sd", str(sd), *extra]) == 0
        angles, sds = read_angles_csv(a), read_sd_csv(sd)
        assert sd.read_text().splitlines()[0] == ",".join(SD_COLUMNS) and SD_COLUMNS == ANGLE_COLUMNS[:-1]
        np.testing.assert_array_equal(sds[:, :2], angles[:, :2])  # exactly the rows of the angle CSV
        assert not (np.isnan(sds[:, 2:]) & np.isfinite(angles[:, 2:31])).any()
        assert (sds[:, 2:] > 0).all()
        for d in "IMRL":
            rows = [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]
            hidden = ~data.visible()[:, rows].all(axis=1)
            col = 2 + STATE_INDEX[f"{d}_DIP_flex"]
            assert sds[hidden, col].mean() > sds[~hidden, col].mean(), (extra, d)


@pytest.mark.parametrize("scheme", ["full", "cascade"])
@pytest.mark.parametrize("process", ["constant_velocity", "random_walk"])
@pytest.mark.parametrize("smooth", [False, True])
@pytest.mark.parametrize("step", [1, 2], ids=["120Hz", "60Hz"])
def test_reported_sd_is_the_calibrated_filter_sd(session, scheme, process, smooth, step):
    """sd = sqrt((k sd_filter)^2 + c^2) per joint group, with the scheme's, the motion model's and the pass's own
    (k, c), and k hidden
    in place of k on the frames the joint's digit has a marker hidden (k many where two or more); --raw-sd (sd_calibration=False) gives the
    filter's. All of it times the noise scale of the model's calibration trial (``noise_scale``), the misfit scale
    of the joint's digit (``misfit_scale``) and, for a camera slower than the training population's 120 Hz (here
    every 2nd frame), (120 / rate) ** p of the group."""
    from handtrack.tracking.uncertainty import (
        CALIBRATION,
        GROUPS,
        RATE_EXPONENT,
        calibrated_sd,
        misfit_scale,
        noise_scale,
        sd_scale,
    )

    out, model = session
    data = read_trial(out / "pinch.c3d").select().decimated(step)
    assert data.rate_hz == 120.0 / step
    raw = track(model, data, TrackerOptions(sd_calibration=False, scheme=scheme, process=process), smooth=smooth)
    cal = track(model, data, TrackerOptions(scheme=scheme, process=process), smooth=smooth)
    vis = data.visible()
    hidden = np.stack([(~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]]).sum(axis=1) for d in DIGITS], 1)
    scale = sd_scale(model, data.rate_hz, scheme=scheme, process=process, smoothed=smooth)
    expected = calibrated_sd(raw.sd, scheme=scheme, process=process, smoothed=smooth, hidden=hidden, noise=scale)
    np.testing.assert_allclose(cal.sd, expected, rtol=1e-12)
    passed = "smoothed" if smooth else "forward"
    for group, digit in (("finger PIP", "I"), ("thumb IP", "T")):
        k, c, kh, km = CALIBRATION[scheme][process][passed][group]
        i = STATE_INDEX[GROUPS[group][0]]
        base = noise_scale(model) * misfit_scale(model, scheme=scheme, process=process, smoothed=smooth)[i]
        p = RATE_EXPONENT[scheme][process][passed][group]
        s = base * step**p
        assert (s > base) == (step > 1 and p > 0)  # p 0: 60 Hz covered already (the cascade's smoothed thumb IP)
        h = hidden[:, DIGITS.index(digit)]
        assert 0 < (h > 0).sum() < len(h)  # both kinds of frame are checked
        expected = s * np.sqrt((np.where(h >= 2, km, np.where(h >= 1, kh, k)) * raw.sd[:, i]) ** 2 + np.radians(c) ** 2)
        np.testing.assert_allclose(cal.sd[:, i], expected, rtol=1e-12)
    j = STATE_INDEX["wrist_flex"]  # outside the calibrated groups: the filter's own
    np.testing.assert_array_equal(cal.sd[:, j], raw.sd[:, j])


@pytest.mark.parametrize("smooth", [False, True])
def test_a_digit_with_two_or_more_markers_hidden_reports_the_k_many_sd(session, smooth):
    """Where two or more of a digit's markers are hidden the reported SD takes ``k many`` (at least ``k hidden`` in
    every calibrated group of the full filter; the smoothed finger MCP's came out equal), where one is, ``k hidden``:
    the compiled frame loop (forward) and the smoother's path agree with ``calibrated_sd`` given each digit's count of
    hidden markers. The index's PIP, DIP and nail markers are hidden for 30 frames, its nail alone for 30 more; its
    PIP, whose group's k many differs from its k hidden, tells those frames apart."""
    from handtrack.tracking.uncertainty import CALIBRATION, GROUPS, calibrated_sd, sd_scale

    passed = "smoothed" if smooth else "forward"
    which = {"scheme": TrackerOptions().scheme, "process": TrackerOptions().process}
    for group, (_, _, kh, km) in CALIBRATION[which["scheme"]][which["process"]][passed].items():
        assert km >= kh, group
    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pts = data.points.copy()
    rows = [MARKER_INDEX[lab] for lab in digit_marker_labels("I")]
    pts[300:330, rows[1:]] = np.nan
    pts[400:430, rows[3]] = np.nan
    data = replace(data, points=pts)
    raw = track(model, data, TrackerOptions(sd_calibration=False), smooth=smooth)
    cal = track(model, data, TrackerOptions(), smooth=smooth)
    vis = data.visible()
    hidden = np.stack([(~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]]).sum(axis=1) for d in DIGITS], 1)
    scale = sd_scale(model, data.rate_hz, smoothed=smooth, **which)
    np.testing.assert_allclose(cal.sd, calibrated_sd(raw.sd, smoothed=smooth, hidden=hidden, noise=scale, **which),
                               rtol=1e-12)  # fmt: skip
    i = STATE_INDEX["I_PIP_flex"]
    k, c, kh, km = CALIBRATION[which["scheme"]][which["process"]][passed][
        next(g for g in GROUPS if "I_PIP_flex" in GROUPS[g])
    ]
    assert km != kh  # the PIP's k many differs from its k hidden, so a frame given the wrong one would show
    n = hidden[:, DIGITS.index("I")]
    for frames, factor in ((np.flatnonzero(n >= 2), km), (np.flatnonzero(n == 1), kh), (np.flatnonzero(n == 0), k)):
        assert len(frames) >= 25, factor  # each kind of frame is there (the 30-frame gaps, and the rest)
        expected = scale[i] * np.sqrt((factor * raw.sd[frames, i]) ** 2 + np.radians(c) ** 2)
        np.testing.assert_allclose(cal.sd[frames, i], expected, rtol=1e-12)


def test_the_rate_scale_widens_below_the_training_rate_only():
    """1 at and above the training population's 120 Hz (a faster camera is not taken to make the angles surer),
    (120 / rate) ** p of the group below it (p >= 0), growing as the camera slows where p > 0; 1 outside the
    calibrated groups."""
    from handtrack.tracking.uncertainty import GROUPS, RATE_EXPONENT, RATE_REF_HZ, rate_scale

    assert RATE_REF_HZ == 120.0
    for rate in (120.0, 150.0, 1000.0, float("nan")):
        np.testing.assert_array_equal(rate_scale(rate, scheme="full", process="constant_velocity"), 1.0)
    for scheme, process in [(s, p) for s in RATE_EXPONENT for p in RATE_EXPONENT[s]]:
        for smoothed in (False, True):
            at = {r: rate_scale(r, scheme=scheme, process=process, smoothed=smoothed) for r in (100.0, 60.0, 30.0)}
            for g, p in RATE_EXPONENT[scheme][process]["smoothed" if smoothed else "forward"].items():
                i = STATE_INDEX[GROUPS[g][0]]
                assert at[60.0][i] == pytest.approx(2.0**p) and p >= 0.0
                assert 1.0 < at[100.0][i] < at[60.0][i] < at[30.0][i] if p > 0 else at[30.0][i] == 1.0
            assert at[30.0][STATE_INDEX["wrist_flex"]] == 1.0


def test_the_sd_csv_holds_the_trackers_sd_of_every_frame(session, tmp_path):
    """``handtrack track --sd``: each row is the SD the tracker reports after that frame (mm, deg)."""
    from handtrack.io.results import read_sd_csv

    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    sd_csv = tmp_path / "sd.csv"
    assert main(["track", _save(model, tmp_path), str(out / "grasp.c3d"), "-o", str(tmp_path / "a.csv"),
                 "--sd", str(sd_csv)]) == 0  # fmt: skip
    rows = read_sd_csv(sd_csv)
    tracker = Tracker(model, data.rate_hz)
    expected = np.full((400, 29), np.nan)
    for t in range(400):
        if tracker.step(data.points[t]) is not None:
            expected[t] = tracker.state_sd(degrees=True)[:29]  # a rigid palm: the arch's state is not written
    assert np.isfinite(expected).all(axis=1).sum() > 350
    np.testing.assert_array_equal(rows[:400, 0], np.arange(400) + data.first_frame)
    np.testing.assert_allclose(rows[:400, 2:], expected, atol=0.6e-4)  # the CSV's 4 decimals


def test_a_hidden_digit_grows_wide_and_is_not_falsely_tight_when_it_returns(session):
    """2 s without any ring-finger marker: the SD grows while hidden; on return the digit is re-solved (its
    covariance restarts from the initial, wide one before the frame's update) and its SD is as honest as if it had
    never gone: over the 60 frames back the truth is inside +-1.96 SD as often as in the same frames tracked without
    the gap (one frame of slack: the re-solving frame), and in most of them.

    Against the same frames, not a fixed share alone: how often +-1.96 SD holds in one stretch of 60 autocorrelated
    frames is the SD calibration's (95 % over the population) and the stretch's, 87-92 % here with or without the gap.
    """
    out, model = session
    data = read_trial(out / "grasp.c3d").select()
    _, truth = _truth(out, "grasp")
    pts = data.points.copy()
    ring = [MARKER_INDEX[lab] for lab in digit_marker_labels("R")]
    start, stop = 600, 600 + int(2 * data.rate_hz)
    pts[start:stop, ring] = np.nan
    result = track(model, MarkerData(data.labels, data.rate_hz, pts, "burst"))
    assert any("reinit:R" in f for f in result.flags[stop : stop + 3])
    i = STATE_INDEX["R_PIP_flex"]
    sd = np.degrees(result.sd[:, i])
    typical = np.median(sd[:start])
    assert sd[stop - 1] > 5 * typical  # nothing seen for 2 s: wide
    assert sd[stop] >= 0.9 * typical  # back, but never tighter than a digit tracked all along
    err = np.abs(np.degrees(result.states[:, i]) - truth[:, i])
    back = slice(stop, stop + 60)
    whole = track(model, data)  # the same trial, nothing hidden
    sd0 = np.degrees(whole.sd[:, i])
    err0 = np.abs(np.degrees(whole.states[:, i]) - truth[:, i])
    inside, inside0 = (err[back] <= 1.96 * sd[back]).mean(), (err0[back] <= 1.96 * sd0[back]).mean()
    assert inside >= inside0 - 1 / 60, (inside, inside0)
    assert inside >= 0.85, inside
    assert np.median(sd[back]) >= 0.95 * np.median(sd0[back])


def _thrown_off(session, options: TrackerOptions, at: int = 1200, frames: int = 60):
    """Track the pinch trial, throwing the index 40-60 deg off its pose at frame ``at`` with the filter sure of
    it. Returns the index tip's error against the truth on the ``frames - 1`` frames after, the same for an
    undisturbed run with these options, and the tracker's events of each frame after the throw."""
    from handtrack.model.layout import STATE_INDEX

    out, model = session
    data = read_trial(out / "pinch.c3d").select()
    pos, _ = _truth(out, "pinch")
    tracker = Tracker(model, data.rate_hz, options)
    kin = HandKinematics(model)
    tip = kin.n_markers + TIPS[1]
    err, events = [], []
    for t in range(at + frames):
        x = tracker.step(data.points[t])
        if t == at:
            for s, deg in (("I_MCP_flex", 50), ("I_PIP_flex", 60), ("I_DIP_flex", 40)):
                tracker.x[STATE_INDEX[s]] += np.radians(deg)
            tracker.bank.p3[:] *= 1e-4
        if t > at:
            err.append(np.linalg.norm(kin.points(x)[tip] - pos[t, TIPS[1]]))
            events.append(tracker.events)
    ref = track(model, data, options).positions(model)[at + 1 : at + frames, TIPS[1]]
    ref_err = np.linalg.norm(ref - pos[at + 1 : at + frames, TIPS[1]], axis=1)
    return np.array(err), ref_err, events


@pytest.mark.parametrize("gate", [21.1, 0.0], ids=["gated", "no-gate"])
def test_a_digit_forced_off_its_markers_is_back_within_10_frames(session, gate):
    """The index finger thrown 40-60 deg off its true pose, the filter sure of it: with the gate its markers
    fail it, the digit is lost, re-solved and flagged; without, the updates pull it back. Either way its tip
    is within 2 mm of the truth 10 frames later, and stays within 2 mm or within 1 mm of an undisturbed
    run's error (which itself passes 2 mm at fast moments; the covariances were disturbed too)."""
    err, ref_err, events = _thrown_off(session, TrackerOptions(gate=gate))
    assert err[0] > 30  # it really was off
    assert err[9] < 2.0, err[:12].round(1)
    assert (err[9:] < np.maximum(2.0, ref_err[9:] + 1.0)).all(), (err - ref_err).round(2)
    if gate:
        assert any("reinit:I" in e for e in events[:10])


def test_a_digit_whose_markers_fail_the_gate_together_is_re_solved_on_that_frame(session):
    """Two or more of a digit's markers gated out on one frame say its prediction is wrong (a ghost fails alone):
    by default (``lost_after_frames`` 1) the thrown-off index, gated on the first frame after the throw, is
    re-solved and flagged on the next and within 2 mm there; waiting 3 frames running, as before, it is still off
    then. (On the fast simulated flexion trial the wait let a finger settle 47 deg off; README.)"""
    assert TrackerOptions().lost_after_frames == 1
    err, _, events = _thrown_off(session, TrackerOptions(), frames=12)
    assert "reinit:I" in events[1] and err[1] < 2.0, (events[:3], err[:4].round(1))
    late, _, late_events = _thrown_off(session, TrackerOptions(lost_after_frames=3), frames=12)
    assert "reinit:I" not in late_events[1] and late[1] > 2.0, (late_events[:4], late[:4].round(1))


def test_a_digit_stuck_off_its_markers_is_re_solved_when_it_misfits(session):
    """No gate, and a filter slow to let the fingers move (40 deg/s, the default 250): thrown 40-60 deg off
    with the filter sure of it, the index crawls back (still over 3 mm off 10 frames later without the misfit
    rule). With it, its markers sitting far from the model for ``misfit_after_frames`` frames get the digit
    re-solved and flagged: within 2 mm of the truth by frame 10, and from then on within 2 mm or within 1 mm
    of an undisturbed run's error (this slow filter trails fast moments by more than 2 mm by itself)."""
    slow = TrackerOptions(gate=0.0, finger_velocity_sd=40.0)
    stuck, _, _ = _thrown_off(session, replace(slow, misfit_after_frames=0), frames=40)
    assert stuck[0] > 30 and stuck[9] > 3.0, stuck.round(1)  # without the rule it is still off
    err, ref_err, events = _thrown_off(session, slow, frames=40)
    assert err[9] < 2.0 and any("reinit:I" in e for e in events), (err.round(1), events)
    assert (err[9:] < np.maximum(2.0, ref_err[9:] + 1.0)).all(), (err - ref_err).round(2)


def test_a_misfitting_digit_is_re_solved_on_the_frame_after_it_is_flagged(session):
    """The misfit rule waits as many frames as the ``misfit:D`` flag does (``quality.MISFIT_FRAMES``, 3), so a digit
    the output calls misfitting is re-solved on its next frame, not two frames later (the 5 it was: on the fast
    simulated flexion trial a finger read 22 mm off through those frames; README). The stuck index of the test
    above: its first re-solve on the 4th frame after the throw by default, on the 6th with 5."""
    from handtrack.tracking.quality import MISFIT_FRAMES

    assert TrackerOptions().misfit_after_frames == MISFIT_FRAMES == 3
    slow = TrackerOptions(gate=0.0, finger_velocity_sd=40.0)
    first = {}
    for wait in (3, 5):
        _, _, events = _thrown_off(session, replace(slow, misfit_after_frames=wait), frames=12)
        first[wait] = next(k for k, e in enumerate(events) if "reinit:I" in e)
    assert first == {3: 3, 5: 5}, first


def test_a_finger_moving_faster_than_the_model_expects_gets_a_faster_model_until_it_settles(session):
    """Adaptive process noise: the model's own hand, still but for its index flexing and extending four times
    0-80 deg at the MCP in 0.15 s half-cycles (some 1000 deg/s at peak), its nail hidden after the first second.
    The default random walk (250 deg/s) trails each movement until the gate rejects the markers that show it; with
    the index's process noise following its innovations, its MCP and PIP errors over the moving frames are
    under three quarters of those without (measured 0.57-0.64 on both sessions), and the gate rejects under half
    as many samples (0.21-0.29). Over the still first second the markers' noise alone seldom runs over twice its
    usual level, and the angles move by hundredths of a degree (measured at most 0.07)."""
    out, model = session
    x0 = track(model, read_trial(out / "pinch.c3d").select()).states[200]
    rate = 120.0
    idx = [STATE_INDEX[f"I_{j}_flex"] for j in ("MCP", "PIP", "DIP")]
    lo, hi = np.radians([0.0, 5.0, 3.0]), np.radians([80.0, 85.0, 55.0])
    n_move, n_hold, still = int(0.15 * rate), int(0.2 * rate), int(rate)
    s = np.linspace(0.0, 1.0, n_move)
    jerk = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk
    parts, moving = [np.zeros(still)], [np.zeros(still, dtype=bool)]
    for _ in range(4):
        parts += [jerk, np.ones(n_hold), 1 - jerk, np.zeros(n_hold)]
        moving += [np.ones(n_move, dtype=bool), np.zeros(n_hold, dtype=bool)] * 2
    w, moving = np.concatenate(parts), np.concatenate(moving)
    states = np.repeat(x0[None], len(w), axis=0)
    states[:, idx] = lo + w[:, None] * (hi - lo)
    kin = HandKinematics(model)
    rng = np.random.default_rng(0)
    pts = kin.points_many(states)[:, : kin.n_markers] + rng.normal(0.0, 0.4, (len(w), kin.n_markers, 3))
    pts[still:, model.marker_set.index["I_TIP"]] = np.nan
    data = MarkerData(model.marker_set.labels, rate, pts)
    runs = {on: track(model, data, TrackerOptions(adaptive_noise=on)) for on in (False, True)}
    err = {on: np.degrees(r.states[:, idx] - states[:, idx]) for on, r in runs.items()}
    rmse = {on: np.sqrt(np.mean(e[moving] ** 2, axis=0)) for on, e in err.items()}
    assert TrackerOptions().adaptive_noise
    assert (rmse[True][:2] < 0.75 * rmse[False][:2]).all(), (rmse[True].round(2), rmse[False].round(2))
    assert runs[True].rejected.sum() < 0.5 * runs[False].rejected.sum(), [r.rejected.sum() for r in runs.values()]
    assert np.abs(err[True][:still] - err[False][:still]).max() < 0.2
    exact = MarkerData(model.marker_set.labels, rate, kin.points_many(states)[:, : kin.n_markers])
    assert np.isfinite(track(model, exact).states).all()  # innovations of exactly 0 (a usual level of 0) are no error


def test_a_finger_whose_distal_markers_shift_together_along_it_is_not_read_as_flexion(session):
    """Finger shift: the model's own hand held still, each finger's PIP, DIP and nail markers moved together along its
    proximal phalanx by 0.4 mm SD, slowly (0.25 Hz, each finger in its own phase; real resting fingers' distal markers
    moved 0.2-0.4 mm SD against their models on the Qualisys trials, following the wrist); 0.1 mm marker noise, so
    that the shift, not the noise, decides. Without the shift noise the filter reads the shift as PIP and DIP flexion:
    their errors average over 1.5 times those of the same frames without the shift (measured 3.1). With
    ``finger_shift_sd_mm`` (1 mm, the default) what the shift adds to the error (in quadrature) is under 0.3 of what it
    adds without, at every joint (measured at most 0.19 on both sessions). A finger with one of those markers hidden
    gets no shift (the rest would no longer tell it from the flexion): with the ring's DIP marker hidden its angles
    are the same with its shift as without, to the bit; with it seen they differ (by 1.1-1.3 deg at most)."""
    out, model = session
    x0 = track(model, read_trial(out / "pinch.c3d").select()).states[200]
    rate, n, start = 120.0, 960, 120  # 8 s; errors from the second second on (after initialisation)
    kin = HandKinematics(model)
    ms = model.marker_set
    states = np.repeat(x0[None], n, axis=0)
    still = kin.points_many(states)[:, : kin.n_markers]
    shifted, ring_only = still.copy(), still.copy()
    for k, d in enumerate("IMRL"):
        knuckle, *distal = (ms.index[f"{d}_{j}"] for j in ("MCP", "PIP", "DIP", "TIP"))
        along = still[0, distal[0]] - still[0, knuckle]
        shift = 0.4 * np.sqrt(2.0) * np.sin(2 * np.pi * 0.25 * np.arange(n) / rate + k * np.pi / 2)
        shifted[:, distal] += shift[:, None, None] * along / np.linalg.norm(along)
        if d == "R":
            ring_only[:, distal] = shifted[:, distal]
    noise = np.random.default_rng(3).normal(0.0, 0.1, still.shape)
    idx = [STATE_INDEX[f"{d}_{j}_flex"] for d in "IMRL" for j in ("PIP", "DIP")]

    def errors(points, sd):
        res = track(model, MarkerData(ms.labels, rate, points), TrackerOptions(finger_shift_sd_mm=sd))
        return np.degrees(res.states[start:, idx] - states[start:, idx])

    assert TrackerOptions().finger_shift_sd_mm == 1.0
    rmse = {
        name: np.sqrt(np.mean(errors(pts + noise, sd) ** 2, axis=0))
        for name, pts, sd in (("noise", still, 1.0), ("off", shifted, 0.0), ("on", shifted, 1.0))
    }
    assert (rmse["off"] / rmse["noise"]).mean() > 1.5, (rmse["off"] / rmse["noise"]).round(2)

    def added(name):  # what the shift adds to the noise's error, in quadrature
        return np.sqrt(np.maximum(rmse[name] ** 2 - rmse["noise"] ** 2, 0.0))

    assert (added("on") < 0.3 * added("off")).all(), (added("on") / added("off")).round(2)

    def ring(points, var):  # the ring's PIP and DIP with its shift's variance alone set (the others' none)
        tracker = Tracker(model, rate)
        tracker.bank.shift_var[:] = 0.0
        tracker.bank.shift_var[DIGITS.index("R")] = var
        return np.degrees([tracker.step(z)[ring_idx] for z in points][start:])

    ring_idx = [STATE_INDEX["R_PIP_flex"], STATE_INDEX["R_DIP_flex"]]
    seen = ring_only + noise
    assert np.abs(ring(seen, 1.0) - ring(seen, 0.0)).max() > 0.1  # with its markers seen, the shift counts
    hidden = seen.copy()
    hidden[:, ms.index["R_DIP"]] = np.nan
    np.testing.assert_array_equal(ring(hidden, 1.0), ring(hidden, 0.0))


def test_a_finger_knuckle_marker_has_a_noise_floor_of_its_own_as_far_as_its_finger_misfits(session):
    """Each finger's MCP (knuckle) marker is measured with at least ``knuckle_sd_mm`` (1.8 mm) in place of the marker
    noise (0.6; the skin over a real knuckle slides) where the calibration found that finger misfitting
    (``params.MISFIT_NOTE_MM`` or more), from the marker noise in proportion to the misfit below it, and with the
    whole 1.8 for a model whose meta has no residuals; the calibration's residual still wins where it is larger; the
    thumb's markers, the nails and the other joint markers keep the marker noise; 0 gives the knuckles it too."""
    from handtrack.model.params import MISFIT_NOTE_MM, NOISE_KEY, RESIDUAL_PER_NOISE

    _, model = session
    ms = model.marker_set
    knuckles = {d: ms.index[f"{d}_MCP"] for d in "IMRL"}
    assert all(ms.digit_markers(d)[0].label == f"{d}_MCP" and ms.digit_markers(d)[0].joint == 0 for d in "IMRL")
    noise = 0.4
    misfit = {"T": 0.0, "I": 0.0, "M": 0.5 * MISFIT_NOTE_MM, "R": MISFIT_NOTE_MM, "L": 1.0}
    resid = {lab: ((RESIDUAL_PER_NOISE * noise) ** 2 + misfit[lab[0]] ** 2) ** 0.5 for lab in ms.digit_labels}
    fitted = replace(model, meta=model.meta | {"marker_residual_mm": resid, NOISE_KEY: noise})
    floor = {"I": 0.6, "M": 1.2, "R": 1.8, "L": 1.8}  # 0.6 + 1.2 x min(1, misfit / MISFIT_NOTE_MM)
    expect = [
        max(floor.get(lab[0], 0.6) if r in knuckles.values() else 0.6, resid.get(lab, 0.0) / np.sqrt(3.0)) ** 2
        for r, lab in enumerate(ms.labels)
    ]
    got = Tracker(fitted, 120.0).bank.r_var
    np.testing.assert_allclose(got, expect, rtol=1e-12)
    assert got[knuckles["I"]] == pytest.approx(0.6**2) and got[knuckles["L"]] == pytest.approx(1.8**2)
    old = replace(model, meta={k: v for k, v in model.meta.items() if k != "marker_residual_mm"})
    np.testing.assert_allclose(Tracker(old, 120.0).bank.r_var[list(knuckles.values())], 1.8**2)
    off = Tracker(fitted, 120.0, TrackerOptions(knuckle_sd_mm=0.0)).bank.r_var
    np.testing.assert_allclose(off, [max(0.6, resid.get(lab, 0.0) / np.sqrt(3.0)) ** 2 for lab in ms.labels])


def test_skin_slide_noise_is_the_thumbs_as_far_as_its_calibration_misfits_and_each_digits_own(session):
    """The extra noise along a joint marker's arc: by default none on the fingers' joint markers, and on the thumb's
    ``thumb_skin_slide_sd_mm`` (2 mm) times the calibration's thumb misfit over MISFIT_NOTE_MM, at most
    once (the model misfits real thumbs, 0.3-3.1 mm; a thumb it fits needs none); the whole 2 mm for a model whose
    meta has no residuals. The nail markers never carry it; each option moves only its own digits' markers."""
    from handtrack.model.layout import DIGITS
    from handtrack.model.params import MISFIT_NOTE_MM, NOISE_KEY, RESIDUAL_PER_NOISE, misfit_mm

    _, model = session
    ms = model.marker_set
    joint = {d: [ms.index[m.label] for m in ms.digit_markers(d) if m.joint >= 0] for d in DIGITS}
    nails = [ms.index[m.label] for d in DIGITS for m in ms.digit_markers(d) if m.joint < 0]
    fingers = [r for d in "IMRL" for r in joint[d]]
    noise = 0.4
    floor = RESIDUAL_PER_NOISE * noise  # what noise alone leaves of the residual

    def with_thumb_misfit(m):
        resid = {lab: (floor**2 + (m**2 if lab.startswith("T_") else 0.0)) ** 0.5 for lab in ms.digit_labels}
        return replace(model, meta=model.meta | {"marker_residual_mm": resid, NOISE_KEY: noise})

    for m, want in ((0.0, 0.0), (0.5 * MISFIT_NOTE_MM, 1.0), (MISFIT_NOTE_MM, 2.0), (3.0, 2.0)):
        fitted = with_thumb_misfit(m)
        assert misfit_mm(fitted)[0] == pytest.approx(m, abs=1e-9)
        slide = Tracker(fitted, 120.0).bank.slide_var
        assert np.allclose(slide[joint["T"]], want**2) and np.all(slide[fingers] == 0.0), m
        assert np.all(slide[nails] == 0.0) and np.all(slide[list(ms.root_rows) + list(ms.palm_rows)] == 0.0)
    unknown = replace(model, meta={k: v for k, v in model.meta.items() if k != "marker_residual_mm"})  # an old model
    assert np.allclose(Tracker(unknown, 120.0).bank.slide_var[joint["T"]], 2.0**2)
    both = Tracker(with_thumb_misfit(3.0), 120.0, TrackerOptions(skin_slide_sd_mm=1.5, thumb_skin_slide_sd_mm=0.0))
    assert np.allclose(both.bank.slide_var[fingers], 1.5**2) and np.all(both.bank.slide_var[joint["T"]] == 0.0)
    assert np.all(both.bank.slide_var[nails] == 0.0)


@pytest.mark.parametrize("scheme", ["full", "cascade"])
def test_the_sequential_marker_update_equals_the_batch_kalman_update(scheme, rng):
    """``ekf.update`` takes a filter's markers one after another (each linearly corrected for the state change of those
    before it) and updates the covariance along its rows over the whole square, symmetrising once at the end. With
    the gate, the fingers' common shift and the thumb's skin slide off, that is exactly the batch update
    ``K = P H' (H P H' + R)^-1``, ``x += K (z - h)``, ``P -= K H P``: checked on a dense random covariance (a
    transposed product or a half-written triangle would not match), every filter, every marker seen."""
    model = make_subject(7)
    opts = TrackerOptions(scheme=scheme, gate=0.0, finger_shift_sd_mm=0.0, thumb_skin_slide_sd_mm=0.0)
    tracker = Tracker(model, 120.0, opts)
    bank, book = tracker.bank, tracker.book
    kin = HandKinematics(model)
    q = np.radians(rng.uniform(5.0, 25.0, 29))
    q[:3] = rng.normal(0.0, 20.0, 3)
    pts, jac = (a.copy() for a in kin.markers_and_jacobian(q))
    z = pts + rng.normal(0.0, 2.0, pts.shape)  # a few mm off the model: a real correction
    kernels.read_frame(z, book)
    book.pts[: len(pts)] = pts
    book.jac[:] = jac
    for f in range(len(bank.sizes)):
        n = int(bank.sizes[f])
        idx = bank.idx_flat[bank.idx_off[f] : bank.idx_off[f + 1]]
        rows = bank.rows_flat[bank.rows_off[f] : bank.rows_off[f + 1]]
        a = rng.normal(size=(n, n))
        p = np.radians(3.0) ** 2 * (a @ a.T / n + 0.1 * np.eye(n))  # dense, well conditioned
        bank.p3[f, :n, :n] = p
        x = q.copy()
        ekf.update(x, np.zeros(29), bank.p3[f], idx, rows, book, bank, 0.0, False, False)

        h = jac[rows][:, :, idx].reshape(-1, n)
        s = h @ p @ h.T + np.diag(np.repeat(bank.r_var[rows], 3))
        k = p @ h.T @ np.linalg.inv(s)
        want_x = q[idx] + k @ (z[rows] - pts[rows]).ravel()
        want_p = p - k @ h @ p
        assert np.allclose(x[idx], want_x, rtol=0, atol=1e-9), f"filter {f}: state"
        others = np.setdiff1d(np.arange(29), idx)
        assert np.array_equal(x[others], q[others]), f"filter {f}: states it does not own moved"
        got_p = bank.p3[f, :n, :n]
        assert np.allclose(got_p, want_p, rtol=0, atol=1e-12 * np.abs(p).max()), f"filter {f}: covariance"
        assert np.array_equal(got_p, got_p.T), f"filter {f}: covariance not symmetric"
        assert book.accepted[rows].all()
