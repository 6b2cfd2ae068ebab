"""Readers under fire: 600 seeded corruptions of trial files in every format HandTrack reads.

Each corrupted file must either load as a valid trial or fail with one line that names the file and
the problem (``TrialFormatError``) — never a traceback, a crash of the C3D library, or a hang. The
files are read in a child process, one after another, so a crash or a hang is caught and pinned on
the file it happened in. A sample of them then goes through ``handtrack track``: exit 0 with a
complete output, or exit 2 with one line on stderr and no output file at all.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from handtrack.cli import main
from handtrack.io import read_trial, write_trial
from handtrack.io.markerdata import MarkerData
from tests.conftest import SAMPLE
from tests.core.test_vendor_csv import motive_text, nexus_text

PER_BASE = 100  # corruptions per base file; 6 bases
READER = """
import json, sys, traceback
from handtrack.io import read_trial
from handtrack.io.markerdata import TrialFormatError
import numpy as np
for path in sys.argv[1:]:
    print(json.dumps({"start": path}), flush=True)
    try:
        d = read_trial(path)
        ok = d.points.ndim == 3 and d.points.shape[1:] == (len(d.labels), 3) and d.points.shape[0] > 0
        ok = ok and len(set(d.labels)) == len(d.labels) and np.isfinite(d.rate_hz) and d.rate_hz > 0
        ok = ok and not np.isinf(d.points).any()
        print(json.dumps({"path": path, "loaded": bool(ok), "frames": int(d.points.shape[0])}), flush=True)
    except TrialFormatError as exc:
        print(json.dumps({"path": path, "error": str(exc)}), flush=True)
    except BaseException:
        print(json.dumps({"path": path, "crash": traceback.format_exc()}), flush=True)
"""


def _bases(tmp: Path) -> list[Path]:
    data = read_trial(SAMPLE / "pinch.c3d")
    short = MarkerData(data.labels, data.rate_hz, data.points[:40], "pinch-head")
    out = []
    for suffix in (".c3d", ".csv", ".trc"):
        p = tmp / f"base{suffix}"
        write_trial(short, p)
        out.append(p)
    for name, text in (("motive", motive_text(short, "1.23", "Meters", 0.001)), ("nexus", nexus_text(short))):
        p = tmp / f"{name}.csv"
        p.write_text(text)
        out.append(p)
    tsv = Path(__file__).parents[1] / "data" / "realdata" / "qtm-tsv-glove" / "recording.tsv"
    p = tmp / "qtm.tsv"
    p.write_text("".join(tsv.read_text().splitlines(keepends=True)[:60]))
    out.append(p)
    return out


def _text_corruption(text: str, rng: np.random.Generator) -> str:
    lines = text.splitlines()
    op = rng.integers(7)
    if op == 0:  # truncated
        return text[: int(rng.integers(0, len(text)))]
    if op == 1:  # characters flipped
        chars = list(text)
        for i in rng.integers(0, len(chars), size=int(rng.integers(1, 30))):
            chars[i] = chr(int(rng.integers(32, 127)))
        return "".join(chars)
    sep = "\t" if "\t" in text else ","
    if op in (2, 3):  # a column dropped, or duplicated, on every line that has it
        col = int(rng.integers(0, 60))
        out = []
        for line in lines:
            cells = line.split(sep)
            if col < len(cells):
                cells = cells[:col] + cells[col + 1 :] if op == 2 else cells[: col + 1] + cells[col:]
            out.append(sep.join(cells))
        return "\n".join(out) + "\n"
    if op == 4:  # metres where millimetres are expected: every number over 1 divided by 1000
        out = []
        for line in lines:
            cells = [_scaled(c) for c in line.split(sep)]
            out.append(sep.join(cells))
        return "\n".join(out) + "\n"
    if op == 5:  # text in number cells
        out = []
        for line in lines:
            cells = line.split(sep)
            if rng.random() < 0.3 and len(cells) > 3:
                cells[int(rng.integers(0, len(cells)))] = str(rng.choice(["abc", "1,5", "--", "NaN?", "1e999", "+-3"]))
            out.append(sep.join(cells))
        return "\n".join(out) + "\n"
    keep = rng.random(len(lines)) > 0.15  # lines lost
    return "\n".join(line for line, k in zip(lines, keep) if k) + "\n"


def _scaled(cell: str) -> str:
    try:
        v = float(cell)
    except ValueError:
        return cell
    return f"{v / 1000:.6g}" if abs(v) > 1 else cell


def _binary_corruption(raw: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(raw)
    op = rng.integers(4)
    if op == 0:
        return bytes(b[: int(rng.integers(0, len(b)))])
    if op == 1:  # bytes flipped anywhere
        for i in rng.integers(0, len(b), size=int(rng.integers(1, 20))):
            b[i] = int(rng.integers(0, 256))
        return bytes(b)
    if op == 2:  # bytes flipped in the header and parameter sections
        for i in rng.integers(0, min(len(b), 3 * 512), size=int(rng.integers(1, 8))):
            b[i] = int(rng.integers(0, 256))
        return bytes(b)
    start = int(rng.integers(0, len(b)))  # a block zeroed
    b[start : start + 512] = bytes(len(b[start : start + 512]))
    return bytes(b)


@pytest.fixture(scope="module")
def corrupted(tmp_path_factory) -> list[Path]:
    tmp = tmp_path_factory.mktemp("fuzz")
    rng = np.random.default_rng(20261215)
    files = []
    for base in _bases(tmp):
        for k in range(PER_BASE):
            p = tmp / f"{base.stem}-{k:03d}{base.suffix}"
            if base.suffix == ".c3d":
                p.write_bytes(_binary_corruption(base.read_bytes(), rng))
            else:
                p.write_text(_text_corruption(base.read_text(), rng))
            files.append(p)
    return files


def test_every_corrupted_file_loads_or_fails_in_one_line_naming_it(corrupted):
    assert len(corrupted) >= 500
    proc = subprocess.run(
        [sys.executable, "-c", READER, *map(str, corrupted)], capture_output=True, text=True, timeout=300
    )
    events = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    started = [e["start"] for e in events if "start" in e]
    results = {e["path"]: e for e in events if "path" in e}
    assert proc.returncode == 0, f"the reader died in {started[-1] if started else '?'}: {proc.stderr[-2000:]}"
    assert len(results) == len(corrupted)
    crashes = {p: r["crash"] for p, r in results.items() if "crash" in r}
    assert not crashes, next(iter(crashes.items()))
    invalid = [p for p, r in results.items() if r.get("loaded") is False]
    assert not invalid, f"loaded but not a valid trial: {invalid[:5]}"
    for p, r in results.items():
        if "error" in r:
            assert "\n" not in r["error"] and Path(p).name in r["error"], r["error"]
    errors = sum("error" in r for r in results.values())
    assert 100 < errors < len(corrupted)  # the corruptions are neither all harmless nor all fatal


def test_track_on_corrupted_files_gives_a_whole_output_or_none(corrupted, tmp_path, capsys):
    model = SAMPLE / "truth" / "model.json"
    for k, path in enumerate(corrupted[::20]):
        out = tmp_path / f"a{k}.csv"
        code = main(["track", str(model), str(path), "-o", str(out)])
        err = capsys.readouterr().err.strip()
        leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(f"a{k}.")]
        if code == 0:
            assert out.exists() and len(out.read_text().splitlines()) > 1
        else:
            assert code == 2 and len(err.splitlines()) == 1 and path.name in err, (path, err)
            assert leftovers == [], leftovers
