"""``handtrack track`` of several trials: a process pool, the same files as one at a time."""

from __future__ import annotations

import shutil

from handtrack.cli import main
from tests.conftest import SAMPLE


def test_several_trials_on_a_pool_write_what_one_at_a_time_writes(tmp_path, capsys):
    trials = []
    for name in ("pinch", "grasp"):
        trials.append(tmp_path / f"{name}.c3d")
        shutil.copy(SAMPLE / f"{name}.c3d", trials[-1])
    bad = tmp_path / "broken.c3d"
    bad.write_bytes(b"not a c3d")
    model = str(SAMPLE / "truth" / "model.json")
    code = main(["track", model, *map(str, trials), str(bad), "-o", str(tmp_path / "out"), "--sd", str(tmp_path / "sd"),
                 "-j", "2"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 2  # one trial failed ...
    assert captured.err.count("\n") == 1 and "broken.c3d" in captured.err  # ... in one line naming it
    assert "2 of 3 trials tracked" in captured.out
    for t in trials:  # ... and the others are exactly what tracking them alone writes
        alone = tmp_path / f"{t.stem}_alone.csv"
        assert main(["track", model, str(t), "-o", str(alone), "--sd", str(tmp_path / f"{t.stem}_sd_alone.csv")]) == 0
        assert (tmp_path / "out" / f"{t.stem}_angles.csv").read_bytes() == alone.read_bytes()
        assert (tmp_path / "sd" / f"{t.stem}_sd.csv").read_bytes() == (tmp_path / f"{t.stem}_sd_alone.csv").read_bytes()
    assert not (tmp_path / "out" / "broken_angles.csv").exists()


def test_two_trials_with_one_name_are_refused(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        shutil.copy(SAMPLE / "grasp.c3d", tmp_path / d / "grasp.c3d")
    code = main(["track", str(SAMPLE / "truth" / "model.json"), str(tmp_path / "a" / "grasp.c3d"),
                 str(tmp_path / "b" / "grasp.c3d"), "-o", str(tmp_path / "out")])  # fmt: skip
    assert code == 2 and "would overwrite each other" in capsys.readouterr().err


def _dies(*_args):
    import os

    os._exit(3)  # as a worker killed mid-trial (out of memory, a crash in a library) ends


def test_a_batch_whose_worker_dies_reports_each_trial_failed_and_returns(monkeypatch, tmp_path):
    """``track_batch``: a worker process that dies does not hang the batch or raise past it; every trial it left
    unfinished is reported failed with the reason, and the batch returns (the app then shows the rows)."""
    import multiprocessing as mp

    from handtrack.model.params import HandModel
    from handtrack.tracking import batch

    model = HandModel.load(SAMPLE / "truth" / "model.json")
    paths = [str(SAMPLE / "pinch.c3d"), str(SAMPLE / "grasp.c3d")]
    monkeypatch.setattr(batch, "_track_one", _dies)  # a forked child sees the patched module
    monkeypatch.setattr(batch, "pool_context", lambda: mp.get_context("fork"))
    failed = {}
    results = batch.track_batch(model, paths, workers=2, on_failed=lambda k, msg: failed.setdefault(k, msg))
    assert results == {}
    assert sorted(failed) == [0, 1]
    assert "pinch.c3d" in failed[0] and "died" in failed[0] and "grasp.c3d" in failed[1]
