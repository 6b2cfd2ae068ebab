"""Batch tracking on a process pool: a folder of trials, per-trial rows, a bad file among them, export."""

from __future__ import annotations

import shutil

import numpy as np

from handtrack.io import read_trial
from handtrack.io.mot import read_mot
from handtrack.io.results import read_angle_quality, read_angles_csv
from handtrack.tracking.api import track
from tests.app.test_flow import _calibrated_window
from tests.conftest import SAMPLE


def test_a_folder_of_trials_tracks_on_a_pool_with_a_row_per_trial(qtbot, session, tmp_path, no_dialogs):
    window = _calibrated_window(qtbot, session)
    trk = window.tracking_page
    study = tmp_path / "study"
    study.mkdir()
    for name in ("pinch.c3d", "grasp.c3d"):
        shutil.copy(SAMPLE / name, study / name)
    (study / "broken.csv").write_text("frame,time_s,A_x,A_y\n0,0,1,2\n")  # not a trial: a row says why
    (study / "old_angles.csv").write_text("frame,time_s,root_tx_mm\n")  # HandTrack's own output: not added
    trk.files.clear()
    assert trk.add_folder(study) == 3 and trk.add_folder(study) == 0  # once each, however often added
    with qtbot.waitSignal(trk.batchFinished, timeout=180_000):
        trk.run()
    rows = {trk.summary.row_texts(r)[0]: trk.summary.row_texts(r) for r in range(trk.summary.rowCount())}
    assert rows["pinch.c3d"][1] == "done" and rows["grasp.c3d"][1] == "done"
    assert rows["broken.csv"][1].startswith("failed:") and "broken.csv" in rows["broken.csv"][1]
    for name in ("pinch.c3d", "grasp.c3d"):
        data = read_trial(study / name).select()
        alone = track(window.model, data)  # the pool gives what one trial at a time gives
        result = trk.results[str(study / name)]
        np.testing.assert_array_equal(result.states, alone.states)
        assert rows[name][2] == str(data.n_frames)
        assert float(rows[name][5]) == round(float(np.nanmedian(alone.fit_rms_mm)), 2)
    out = tmp_path / "export"
    out.mkdir()
    written = trk.export(out)
    assert sorted(p.name for p in written) == sorted(
        f"{s}_{k}" for s in ("pinch", "grasp") for k in ("angles.csv", "positions.csv", "angles.mot")
    )
    fit, flags = read_angle_quality(out / "pinch_angles.csv")
    assert (
        len(fit)
        == len(read_angles_csv(out / "pinch_angles.csv"))
        == int(read_mot(out / "pinch_angles.mot")[0]["nRows"])
    )
    assert not no_dialogs


def test_the_pool_counts_native_threads_before_it_forks():
    """A thread Python's ``threading`` does not know of (here a QThread; in the app Qt's and LSL's) still counts:
    with it running, the batch pool is not forked from this process."""
    from PySide6.QtCore import QCoreApplication, QThread

    from handtrack.tracking import files

    _app = QCoreApplication.instance() or QCoreApplication([])  # held while the thread runs
    before = files._threads()
    th = QThread()
    th.start()
    try:
        assert files._threads() == before + 1
        assert files.pool_context().get_start_method() == "forkserver"
    finally:
        th.quit()
        th.wait()
