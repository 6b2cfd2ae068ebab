"""Real exports from other labs (tests/data/realdata, copied unchanged from ../shared/realdata with their
attribution): each loads with the right labels, rate and units without the user naming the format."""

from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
import pytest

from core.io import read_trial
from core.io.labels import load_label_map
from core.model.layout import MARKER_LABELS

DATA = Path(__file__).resolve().parents[1] / "data" / "realdata"
SHARED = Path(__file__).resolve().parents[3] / "shared" / "realdata"
QUALISYS = sorted((DATA / "qualisys-hand-flexion").glob("*.csv"))
QUALISYS_LABELS = (
    tuple(f"FT{i}" for i in range(1, 6))
    + tuple(f"DP{i}" for i in range(2, 6))
    + tuple(f"PP{i}" for i in range(2, 6))
    + ("IP",)
    + tuple(f"MP{i}" for i in range(1, 6))
    + ("CMC1", "CMC2", "CMC5", "RS", "US", "EM", "EL")
)
GLOVE_LABELS = (
    "hand_top", "hand_left", "hand_right", "thumb_tip", "thumb_middle", "little_tip", "little_middle",
    "ring_tip", "ring_middle", "middle_middle", "middle_tip", "index_tip", "index_middle", "right_elbow",
    "back_top", "back_left", "back_right", "right_shoulder", "pillow_top", "pillow_left", "pillow_right",
)  # fmt: skip


def _dist(data, a, b):
    pa, pb = data.points[:, data.labels.index(a)], data.points[:, data.labels.index(b)]
    return float(np.nanmedian(np.linalg.norm(pa - pb, axis=1)))


def test_the_copies_are_the_shared_files():
    if not SHARED.is_dir():
        pytest.skip("../shared/realdata is not beside this clone")
    for sub in ("qualisys-hand-flexion", "qtm-tsv-glove"):
        names = sorted(p.name for p in (SHARED / sub).iterdir())
        assert sorted(p.name for p in (DATA / sub).iterdir()) == names
        assert all(filecmp.cmp(SHARED / sub / n, DATA / sub / n, shallow=False) for n in names)


@pytest.mark.parametrize("path", QUALISYS, ids=lambda p: p.stem)
def test_qualisys_tab_separated_csv(path):
    data = read_trial(path)  # '.csv' that is really tab-separated: sniffed, not named
    assert data.labels == QUALISYS_LABELS
    assert data.rate_hz == pytest.approx(150.0, abs=0.2)  # time column steps 0.00667 s
    assert data.meta["format"] == "table (tab-separated)"
    # units: mm. Index MCP->tip marker distance of an adult hand is 80-110 mm; styloid markers 30-80 mm apart (39-53 seen)
    assert 80 < _dist(data, "MP2", "FT2") < 110
    assert 30 < _dist(data, "RS", "US") < 80
    assert np.isfinite(data.points).all(axis=2).mean() > 0.99
    mapped = data.select(MARKER_LABELS[4:], load_label_map(Path("resources/label_maps/qualisys-ganguly-2021.json")))
    assert mapped.labels == MARKER_LABELS[4:]  # all 20 digit markers of our protocol are there


def test_qtm_tsv_export():
    data = read_trial(DATA / "qtm-tsv-glove" / "recording.tsv")
    assert data.labels == GLOVE_LABELS
    assert data.rate_hz == 100.0 and data.n_frames == 6000 and data.meta["format"] == "qtm-tsv"
    assert data.meta["time_stamp"].startswith("2021-08-26")
    assert int((~np.isfinite(data.points[:, data.labels.index("thumb_tip")]).all(axis=1)).sum()) == 493
    assert 50 < _dist(data, "hand_top", "index_tip") < 250  # mm, not m


def test_format_is_found_by_content_not_ending(tmp_path):
    (tmp_path / "export.dat").write_bytes((DATA / "qtm-tsv-glove" / "recording.tsv").read_bytes())
    assert read_trial(tmp_path / "export.dat").meta["format"] == "qtm-tsv"
    (tmp_path / "trial.txt").write_bytes(QUALISYS[0].read_bytes())
    assert read_trial(tmp_path / "trial.txt").labels == QUALISYS_LABELS
