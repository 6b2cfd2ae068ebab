"""Calibration and tracking on the population simulator: hands whose markers sit off the digit's midline.

A fast subset of ``benchmarks/eval_population.py`` (which runs 20 subjects, both hands): the first two
population subjects, right and left, calibrated from their own 30 s trial. The tolerance is the
generalisation issue's acceptance figure for the worst subject.
"""

from __future__ import annotations

import numpy as np
import pytest

from handtrack.calibration.calibrate import calibrate
from handtrack.calibration.subject import Subject
from handtrack.io import read_trial
from handtrack.io.results import read_angles_csv, read_positions_csv
from handtrack.model.layout import MARKER_INDEX, POSITION_POINTS, STATE_INDEX, digit_marker_labels
from handtrack.model.params import HandModel
from handtrack.simulate.population import OFFSET_MM, along_rng, lateral_sizes, placement_rng
from handtrack.simulate.session import simulate_session
from handtrack.tracking import smoother
from handtrack.tracking.api import track
from handtrack.tracking.options import TrackerOptions

TIPS = [POSITION_POINTS.index(f"{d}_tip") for d in "TIMRL"]
CASES = [(0, "right"), (1, "left")]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"seed{c[0]}-{c[1]}")
def population_case(request, tmp_path_factory):
    seed, hand = request.param
    out = tmp_path_factory.mktemp(f"pop{seed}{hand}")
    simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True)
    cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
    return seed, hand, out, cal


def _truth_offsets(seed: int, hand: str) -> np.ndarray:
    """The simulator's signed offsets across the digit, in the model's terms (its frame's x; mirrored on a left)."""
    sizes = lateral_sizes(placement_rng(seed), 20, OFFSET_MM)
    return sizes if hand == "right" else -sizes


def test_marker_offsets_across_the_digit_are_recovered(population_case):
    """Within each digit, the fitted offsets follow the true ones; their common part is the digit's base
    (the same markers either way), so it is compared after removing each digit's mean."""
    seed, hand, _, cal = population_case
    fitted = np.array(list(cal.model.marker_lateral_mm.values()))
    truth = _truth_offsets(seed, hand)
    f = fitted.reshape(5, 4) - fitted.reshape(5, 4).mean(axis=1, keepdims=True)
    t = truth.reshape(5, 4) - truth.reshape(5, 4).mean(axis=1, keepdims=True)
    assert np.sqrt(np.mean((f - t) ** 2)) < 0.4 * np.sqrt(np.mean(t**2)), (f.round(2), t.round(2))


def test_marker_depths_the_subject_file_does_not_carry_are_recovered(population_case):
    """The population's markers sit 0.5-2.5 mm deeper than the subject file's thickness/2 + marker height (per
    digit, as the real hands' calibrations found): the fit recovers each digit's to within 0.3 mm, a seventh of the
    drawn range (population subjects 0-3 came out within 0.1 mm; a depth left at the subject file's is 0.5-2.5 off)."""
    _, _, out, cal = population_case
    truth = HandModel.load(out / "truth" / "model.json")
    for d in "TIMRL":
        lab = f"{d}_TIP"
        assert abs(cal.model.marker_depth_mm[lab] - truth.marker_depth_mm[lab]) < 0.3, (
            d, cal.model.marker_depth_mm[lab], truth.marker_depth_mm[lab])  # fmt: skip


def test_fingertips_within_1_5_mm_on_markers_placed_off_the_midline(population_case):
    """Without the offsets in the model these subjects' worst tips were 2.2 and 1.8 mm (thumb)."""
    _, _, out, cal = population_case
    pos = read_positions_csv(out / "truth" / "pinch_positions.csv")
    res = track(cal.model, read_trial(out / "pinch.c3d").select(), TrackerOptions())
    err = np.linalg.norm(res.positions(cal.model)[:, TIPS] - pos[:, TIPS], axis=2)
    rmse = np.sqrt(np.nanmean(err**2, axis=0))
    assert rmse.max() <= 1.5, rmse.round(2)
    assert np.isfinite(res.states[res.init_frame :]).all()


ALONG_MM = 1.5  # SD of the joint markers' placement along the digit, off their joints (a by-eye placement)
FLEX = [f"{d}_{j}_flex" for d in "IMRL" for j in ("PIP", "DIP")] + ["T_IP_flex"]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"seed{c[0]}-{c[1]}")
def along_case(request, tmp_path_factory):
    """The same subjects with every joint marker placed ``ALONG_MM`` SD off its joint along the digit."""
    seed, hand = request.param
    out = tmp_path_factory.mktemp(f"along{seed}{hand}")
    simulate_session(out, seed, hand=hand, offset_mm=OFFSET_MM, population=True, along_mm=ALONG_MM)
    cal = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()])
    return seed, hand, out, cal


def test_joint_markers_placed_off_their_joints_along_the_digit_are_found(along_case):
    """The fitted offsets along the digit follow the simulator's (``population.along_offsets``, drawn per joint
    marker in marker order): within 0.4 of their RMS (measured 0.13 and 0.22; a model without them is off by all
    of it, 1.0)."""
    seed, _, _, cal = along_case
    rng = along_rng(seed)
    labels = [m.label for d in "TIMRL" for m in cal.model.marker_set.digit_markers(d) if m.joint >= 0]
    truth = np.array([rng.normal(0.0, ALONG_MM) for _ in labels])
    fitted = np.array([cal.model.marker_along_mm.get(lab, 0.0) for lab in labels])
    assert np.sqrt(np.mean((fitted - truth) ** 2)) < 0.4 * np.sqrt(np.mean(truth**2)), (fitted.round(2), truth.round(2))


def test_flexion_within_2_5_deg_with_joint_markers_off_their_joints(along_case):
    """The grasp's PIP, DIP and thumb IP flexion within the generalisation issue's 2.5 deg (measured 1.30 and 1.55
    deg; with every joint taken to lie under its marker these subjects' worst were 2.74 and 2.02 deg)."""
    _, _, out, cal = along_case
    truth = read_angles_csv(out / "truth" / "grasp_angles.csv")[:, 2:-1]
    res = track(cal.model, read_trial(out / "grasp.c3d").select(), TrackerOptions())
    rmse = [
        np.sqrt(np.nanmean((np.degrees(res.states[:, STATE_INDEX[n]]) - truth[:, STATE_INDEX[n]]) ** 2)) for n in FLEX
    ]
    assert max(rmse) <= 2.5, dict(zip(FLEX, np.round(rmse, 2)))


def test_smoothing_bridges_the_coupled_gaps_with_what_follows_them(population_case, monkeypatch):
    """Over the grasp's frames where a digit has a marker hidden, the smoother's bridged coupling
    (``smoother.coupling_bridge``) brings the tips nearer the truth than smoothing without it, and removes at
    least a fifth of the error hiding adds to the forward pass (hidden-frame error with the seen-frame error
    taken off in quadrature: what a calibration bias leaves, smoothing cannot remove). Measured: bridged 0.79 and
    0.84 mm against 0.80 and 0.88 without the bridge; 0.70 and 0.65 of the forward pass's added error (0.76 and 0.78
    without the bridge, so the first assertion is the one that fails without it)."""
    _, _, out, cal = population_case
    data = read_trial(out / "grasp.c3d").select()
    pos = read_positions_csv(out / "truth" / "grasp_positions.csv")
    vis = data.visible()
    hidden = np.stack([~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]].all(axis=1) for d in "TIMRL"], 1)

    def hidden_and_seen(res):
        err = np.linalg.norm(res.positions(cal.model)[:, TIPS] - pos[:, TIPS], axis=2)
        return np.sqrt(np.nanmean(err[hidden] ** 2)), np.sqrt(np.nanmean(err[~hidden] ** 2))

    forward = hidden_and_seen(track(cal.model, data))
    bridged = hidden_and_seen(track(cal.model, data, smooth=True))
    monkeypatch.setattr(smoother, "coupling_bridge", lambda *args: None)
    plain = hidden_and_seen(track(cal.model, data, smooth=True))
    assert bridged[0] < plain[0], (bridged, plain)

    def added(hs):
        return np.sqrt(max(hs[0] ** 2 - hs[1] ** 2, 0.0))

    assert added(bridged) <= 0.8 * added(forward), (bridged, forward)


def test_noisier_markers_widen_the_reported_sd_so_that_it_still_covers_the_truth(tmp_path):
    """A lab whose markers carry twice the noise of the population the SD factors were fitted on (0.8 mm SD per
    axis against 0.4): calibration reads it from its trial and the reported SDs widen with it, so the true flexion
    of each joint group stays within +-1.96 SD on >= 90 % of the pinch trial's frames (the target is 95 %; single
    subject-trials of the population benchmark read 90-94 % at 0.4 mm; measured here 96.3-97.3 %). Without the
    widening the same frames are covered 70.8-73.9 %, under 90 % in every group."""
    from handtrack.io.results import read_angles_csv
    from handtrack.model.layout import DIGITS, STATE_INDEX
    from handtrack.model.params import NOISE_KEY, misfit_mm
    from handtrack.tracking.uncertainty import GROUPS, calibrated_sd, noise_scale

    simulate_session(tmp_path, 2, hand="right", noise_mm=0.8, offset_mm=OFFSET_MM, population=True)
    cal = calibrate(Subject.load(tmp_path / "subject.json"), [read_trial(tmp_path / "calibration.c3d").select()])
    model = cal.model
    assert model.meta[NOISE_KEY] == pytest.approx(0.8, rel=0.05)
    assert noise_scale(model) == pytest.approx(2.0, rel=0.05)
    assert any("marker noise 0.8" in n for n in cal.report.notes)
    # noise is not misfit: the residual it leaves grows with it (markers fixed on their segments: nothing misfits)
    assert (misfit_mm(model) < 0.2).all(), misfit_mm(model)
    assert not any(n.startswith("markers miss the calibrated model") for n in cal.report.notes)
    assert not any(n.startswith("captured at") for n in cal.report.notes)  # 120 Hz: no rate note
    data = read_trial(tmp_path / "pinch.c3d").select()
    truth = read_angles_csv(tmp_path / "truth" / "pinch_angles.csv")[:, 2:-1]
    res = track(model, data)
    raw = track(model, data, TrackerOptions(sd_calibration=False))
    vis = data.visible()
    hidden = np.stack([(~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]]).sum(axis=1) for d in DIGITS], 1)
    unwidened = calibrated_sd(
        raw.sd, scheme=TrackerOptions().scheme, process=TrackerOptions().process, hidden=hidden, noise=1.0
    )
    for group, joints in GROUPS.items():
        idx = [STATE_INDEX[j] for j in joints]
        err = np.abs(np.degrees(res.states[:, idx]) - truth[:, idx])
        ok = np.isfinite(err)
        covered = (err <= 1.96 * np.degrees(res.sd[:, idx]))[ok].mean()
        covered_before = (err <= 1.96 * np.degrees(unwidened[:, idx]))[ok].mean()
        assert covered >= 0.90, (group, covered)
        assert covered_before < 0.90, (group, covered_before)  # the case where it matters


def test_a_slower_camera_widens_the_reported_sd_so_that_it_still_covers_the_truth(tmp_path):
    """The same population subject as the noise test, its calibration and pinch taken at 60 Hz (every 2nd frame;
    the SD factors were fitted at 120 Hz): the reported SDs widen by (120 / 60) ** p per group
    (``uncertainty.rate_scale``), so the true flexion of the joint groups, pooled, stays within +-1.96 SD on
    >= 93 % of the frames (target 95 %; measured 94.7 %, groups 94.0-95.5 %), and no group falls below 90 %.
    Without the widening the same frames are covered 91.7 % (groups 89.4-92.8 %): asserted 2 points lower at least.
    The calibration report says the trial was captured below the 120 Hz."""
    from handtrack.io.results import read_angles_csv
    from handtrack.tracking.uncertainty import noise_scale

    simulate_session(tmp_path, 2, hand="right", offset_mm=OFFSET_MM, population=True)
    cal_data = read_trial(tmp_path / "calibration.c3d").select().decimated(2)
    cal = calibrate(Subject.load(tmp_path / "subject.json"), [cal_data])
    model = cal.model
    assert any(n.startswith("captured at 60 Hz, below the 120 Hz") for n in cal.report.notes), cal.report.notes
    data = read_trial(tmp_path / "pinch.c3d").select().decimated(2)
    truth = read_angles_csv(tmp_path / "truth" / "pinch_angles.csv")[::2, 2:-1]
    res = track(model, data)
    groups, covered, covered_before = _coverage(model, data, truth, res, noise_scale(model))
    assert min(groups.values()) >= 0.90, groups
    assert covered >= 0.93, covered
    assert covered_before < covered - 0.02, (covered_before, covered)


def test_a_hand_whose_skin_slides_widens_the_reported_sd_so_that_it_still_covers_the_truth(tmp_path):
    """Population subject 2 with its markers sliding on the skin as much as the real hands' misfit says
    (``simulate_session(soft_tissue=1)``; the SD factors were fitted on markers fixed on their segments):
    calibration finds every digit's markers missing the model beyond their noise (0.7-1.0 mm; a hand without the
    slide reads 0-0.03), says so, and the reported SDs widen by ``1 + gain x misfit`` per digit
    (``uncertainty.misfit_scale``), so the true flexion of every joint group stays within +-1.96 SD on >= 90 % of
    the pinch trial's frames, pooled >= 93 % (measured 97.4-100 %, pooled 99.6 %). Without the widening the same
    frames are covered 33.5-80.2 % (pooled 68.3 %): asserted under 80 % pooled.

    Calibration also holds those digits' marker offsets across the digit to their prior harder (the slide would
    otherwise move them, and with them the tips): every fingertip within 3 mm RMS of the truth (measured 0.59-1.55
    mm; without the harder prior this subject's thumb tip was 5.04 mm off)."""
    from handtrack.io.results import read_angles_csv
    from handtrack.model.params import misfit_mm
    from handtrack.tracking.uncertainty import noise_scale

    simulate_session(tmp_path, 2, hand="right", offset_mm=OFFSET_MM, population=True, soft_tissue=1.0)
    cal = calibrate(Subject.load(tmp_path / "subject.json"), [read_trial(tmp_path / "calibration.c3d").select()])
    model = cal.model
    misfit = misfit_mm(model)
    assert (misfit > 0.4).all() and (misfit < 2.0).all(), misfit
    assert any(n.startswith("markers miss the calibrated model beyond their noise") for n in cal.report.notes)
    data = read_trial(tmp_path / "pinch.c3d").select()
    truth = read_angles_csv(tmp_path / "truth" / "pinch_angles.csv")[:, 2:-1]
    res = track(model, data)
    assert any(n.startswith("markers' offsets across the digit held") for n in cal.report.notes)
    pos = read_positions_csv(tmp_path / "truth" / "pinch_positions.csv")
    tip = np.sqrt(np.nanmean(np.linalg.norm(res.positions(model)[:, TIPS] - pos[:, TIPS], axis=2) ** 2, axis=0))
    assert (tip <= 3.0).all(), tip
    groups, covered, covered_before = _coverage(model, data, truth, res, noise_scale(model))
    assert min(groups.values()) >= 0.90, groups
    assert covered >= 0.93, covered
    assert covered_before < 0.80, covered_before


def _coverage(model, data, truth, res, noise_before) -> tuple[dict[str, float], float, float]:
    """The share of frames whose true flexion lies within +-1.96 reported SD of ``res``, per joint group and pooled,
    and pooled within +-1.96 of the SD calibrated with only ``noise_before`` as its scale (the same frames)."""
    from handtrack.model.layout import DIGITS, STATE_INDEX
    from handtrack.tracking.uncertainty import GROUPS, calibrated_sd

    raw = track(model, data, TrackerOptions(sd_calibration=False))
    vis = data.visible()
    hidden = np.stack([(~vis[:, [MARKER_INDEX[lab] for lab in digit_marker_labels(d)]]).sum(axis=1) for d in DIGITS], 1)
    before = calibrated_sd(
        raw.sd, scheme=TrackerOptions().scheme, process=TrackerOptions().process, hidden=hidden, noise=noise_before
    )
    inside, inside_before = {}, {}
    for group, joints in GROUPS.items():
        idx = [STATE_INDEX[j] for j in joints]
        err = np.abs(np.degrees(res.states[:, idx]) - truth[:, idx])
        ok = np.isfinite(err)
        inside[group] = (err <= 1.96 * np.degrees(res.sd[:, idx]))[ok]
        inside_before[group] = (err <= 1.96 * np.degrees(before[:, idx]))[ok]
    pooled = np.concatenate(list(inside.values())).mean()
    return (
        {g: float(v.mean()) for g, v in inside.items()},
        float(pooled),
        float(np.concatenate(list(inside_before.values())).mean()),
    )
