"""Record a marker stream so that nothing that arrived is lost, even if the process dies.

While recording, samples are appended to ``<name>.recording/samples.bin`` (float64 rows:
LSL timestamp then x, y, z in mm per marker) and flushed as they arrive; the header
(``header.json``: labels, rate, stream) is written before the first sample. When the
recording stops it becomes ``<name>.c3d`` plus ``<name>.timestamps.txt`` (CSV text: the LSL time of each
frame), and the ``.recording`` folder is removed. A ``.recording`` folder found later is a
recording that was cut short; :func:`recover` turns every complete row it holds into a C3D under
a name no later run takes (``<name>.recovered-<time>.c3d``), so a new recording to the same path
can never overwrite it. Recovery is idempotent: the folder names its target before the C3D is
written, so a recovery that is itself killed is finished by the next one, to the same file.

Gaps (a lost stream, dropped samples) appear in the C3D as NaN frames, so its time axis stays
true; the timestamps file says which frames were received.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtrack.disk.atomic import atomic_path
from handtrack.io.c3d import write_c3d
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.io.unfinished import PARTIAL, hold, in_use, recover_partial_rows, recovered_name

FORMAT = "handtrack.recording/1"
_FSYNC_EVERY_S = 1.0


def partial_dir(c3d_path: str | Path) -> Path:
    p = Path(c3d_path)
    return p.with_name(p.stem + ".recording")


@dataclass(frozen=True)
class RecordingInfo:
    """What a finished (or recovered) recording holds."""

    c3d: Path
    timestamps: Path
    samples: int
    frames: int
    gaps: int


class Recorder:
    """Append samples of one stream to disk as they come; :meth:`finish` writes the C3D.

    Parameters
    ----------
    c3d_path : where the C3D goes when the recording stops.
    labels : marker labels of the stream (all of them, in stream order).
    rate_hz : nominal sampling rate.
    stream : stream name and anything else worth keeping, stored in the header.
    """

    def __init__(self, c3d_path: str | Path, labels: tuple[str, ...], rate_hz: float, stream: dict | None = None):
        self.c3d_path = Path(c3d_path)
        self.dir = partial_dir(self.c3d_path)
        if self.dir.exists():
            raise FileExistsError(f"{self.dir} holds an unfinished recording: recover it first")
        if rate_hz <= 0:
            raise TrialFormatError(f"stream {stream}: nominal rate {rate_hz} Hz; cannot record an irregular stream")
        self.labels = tuple(labels)
        self.rate_hz = float(rate_hz)
        self.samples = 0
        self.dir.mkdir(parents=True)
        header = {
            "format": FORMAT,
            "labels": list(self.labels),
            "rate_hz": self.rate_hz,
            "units": "mm",
            "stream": stream or {},
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        with atomic_path(self.dir / "header.json") as tmp:
            tmp.write_text(json.dumps(header, indent=2))
        self._fh = open(self.dir / "samples.bin", "ab", buffering=0)  # noqa: SIM115 (kept open while recording)
        hold(self._fh)  # a recording in progress is never "recovered" by another window on the session
        self._last_sync = time.monotonic()
        self.width = 1 + 3 * len(self.labels)

    def append(self, timestamps: np.ndarray, points_mm: np.ndarray) -> None:
        """Append ``k`` samples: ``timestamps`` (k,) LSL seconds, ``points_mm`` (k, markers, 3)."""
        k = len(timestamps)
        if k == 0:
            return
        rows = np.empty((k, self.width))
        rows[:, 0] = timestamps
        rows[:, 1:] = np.asarray(points_mm, dtype=float).reshape(k, -1)
        try:
            _write_all(self._fh, rows.tobytes())  # unbuffered: in the OS as soon as this returns
        except OSError:  # a full disk mid-block: the whole rows that reached it are kept (and recovered)
            self.samples = os.fstat(self._fh.fileno()).st_size // (8 * self.width)
            raise
        self.samples += k
        now = time.monotonic()
        if now - self._last_sync > _FSYNC_EVERY_S:
            os.fsync(self._fh.fileno())
            self._last_sync = now

    def finish(self) -> RecordingInfo | None:
        """Stop and write the C3D (and timestamps); the partial folder is then removed.

        Returns None (and removes the folder) when no sample was recorded.
        """
        if not self._fh.closed:
            os.fsync(self._fh.fileno())
            self._fh.close()
        if self.samples == 0:
            _remove(self.dir)
            return None
        return recover(self.dir, self.c3d_path)

    def close_for_recovery(self) -> None:
        """Close after a failure (a full disk): every whole row stays in the folder for :func:`recover`."""
        if not self._fh.closed:
            try:
                os.fsync(self._fh.fileno())
            except OSError:
                pass
            self._fh.close()

    def abandon(self) -> None:
        """Close without converting (the partial folder stays and will be recovered next time)."""
        if not self._fh.closed:
            self._fh.close()


def read_partial(folder: str | Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """(header, timestamps (k,), points (k, markers, 3) mm) of every complete row in a partial recording."""
    folder = Path(folder)
    try:
        header = json.loads((folder / "header.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise TrialFormatError(f"{folder}: recording header unreadable ({exc})") from None
    if header.get("format") != FORMAT:
        raise TrialFormatError(f"{folder}: not a HandTrack recording (format {header.get('format')!r})")
    n_m = len(header["labels"])
    width = 1 + 3 * n_m
    path = folder / "samples.bin"
    raw = np.fromfile(path, dtype=np.float64) if path.exists() else np.empty(0)
    rows = raw[: (len(raw) // width) * width].reshape(-1, width)  # a torn last row is dropped
    return header, rows[:, 0].copy(), rows[:, 1:].reshape(-1, n_m, 3)


def frames_from_timestamps(timestamps: np.ndarray, rate_hz: float) -> tuple[np.ndarray, int]:
    """Frame number of each sample (received samples stay consecutive; a gap > 1.5 periods skips frames)."""
    if len(timestamps) == 0:
        return np.zeros(0, dtype=np.int64), 0
    dt = np.diff(timestamps) * rate_hz
    steps = np.where(dt > 1.5, np.rint(dt), 1).astype(np.int64)
    frames = np.concatenate([[0], np.cumsum(steps)])
    return frames, int((steps > 1).sum())


def _write_all(fh, data: bytes) -> None:
    """Write every byte (an unbuffered write may be short on a nearly full disk; the rest must follow)."""
    view = memoryview(data)
    while len(view):
        n = fh.write(view)
        if not n:
            raise OSError(f"could not write to {fh.name}")
        view = view[n:]


def _target(folder: Path, c3d_path: str | Path | None) -> Path:
    """Where ``folder`` becomes a C3D: the name it already chose, else ``c3d_path``, else a recovered name."""
    chosen = folder / "target.json"
    if chosen.exists():
        try:
            return folder.with_name(json.loads(chosen.read_text())["c3d"])
        except (OSError, ValueError, KeyError, TypeError):
            pass  # unreadable: choose again (the rows are untouched)
    if c3d_path is not None:
        target = Path(c3d_path)
    else:
        samples = folder / "samples.bin"
        when = samples.stat().st_mtime if samples.exists() else None
        target = recovered_name(folder.with_suffix(".c3d"), when)
    with atomic_path(chosen) as tmp:
        tmp.write_text(json.dumps({"c3d": target.name}))
    return target


def recover(folder: str | Path, c3d_path: str | Path | None = None) -> RecordingInfo:
    """Turn a partial recording folder into its C3D and timestamps CSV; the folder is then removed.

    ``c3d_path`` is given only by the recorder that owns the folder (:meth:`Recorder.finish`);
    a cut-short recording goes to ``<name>.recovered-<time>.c3d`` beside the folder, never over a file.
    """
    folder = Path(folder)
    header, ts, pts = read_partial(folder)
    if len(ts) == 0:
        raise TrialFormatError(f"{folder}: the recording holds no complete sample")
    rate = float(header["rate_hz"])
    c3d_path = _target(folder, c3d_path)
    frames, gaps = frames_from_timestamps(ts, rate)
    grid = np.full((frames[-1] + 1, len(header["labels"]), 3), np.nan)
    grid[frames] = pts
    name = header.get("stream", {}).get("name", "stream")
    write_c3d(MarkerData(tuple(header["labels"]), rate, grid, f"LSL stream {name}"), c3d_path)
    stamps = c3d_path.with_suffix(".timestamps.txt")
    full = np.full(len(grid), np.nan)
    full[frames] = ts
    with atomic_path(stamps) as tmp:
        with tmp.open("w") as fh:
            fh.write("frame,lsl_time_s\n")
            for f, t in enumerate(full):
                fh.write(f"{f},{t:.6f}\n" if np.isfinite(t) else f"{f},\n")
    _remove(folder)
    return RecordingInfo(c3d_path, stamps, len(ts), len(grid), gaps)


def _remove(folder: Path) -> None:
    """Remove a converted folder: renamed first (atomic), so a kill mid-way never leaves half a recording."""
    done = folder.with_name(f".{folder.name}.done-{os.getpid()}")
    os.replace(folder, done)
    for p in done.iterdir():
        p.unlink()
    done.rmdir()


def _holds_no_sample(folder: Path) -> bool:
    """True for a folder killed before its first whole sample (nothing in it to lose)."""
    samples = folder / "samples.bin"
    if not samples.exists():
        return not any(p.name == "target.json" for p in folder.iterdir())
    try:
        width = 8 * (1 + 3 * len(json.loads((folder / "header.json").read_text())["labels"]))
    except (OSError, ValueError, KeyError, TypeError):
        return False  # samples without a readable header: keep them for a person to look at
    return samples.stat().st_size < width


def recover_recording(part: str | Path) -> str:
    """Recover one cut-short recording folder; the line that tells the operator where it went."""
    part = Path(part)
    if _holds_no_sample(part):
        _remove(part)
        return f"removed {part.name}: a recording stopped before its first sample (it held no data)"
    try:
        info = recover(part)
    except (TrialFormatError, OSError, ValueError) as exc:
        return f"could not recover {Path(part).name}: {exc} (left as it is; nothing was deleted)"
    return f"recovered {info.samples} samples of an unfinished recording into {info.c3d.name}"


def recover_rows(partial: str | Path) -> str:
    """Recover one cut-short row file (``*.csv.partial``); the line for the operator."""
    partial = Path(partial)
    try:
        target, rows = recover_partial_rows(partial)
    except OSError as exc:
        return f"could not recover {partial.name}: {exc} (left as it is; nothing was deleted)"
    if rows == 0:
        return f"removed {partial.name}: a run stopped before its first row (it held no data)"
    return f"recovered {rows} rows of an unfinished run into {target.name}"


def recover_unfinished(folder: str | Path) -> list[str]:
    """Recover every cut-short recording and row file in ``folder`` (and its ``live/``); a line for each.

    Files that a running recorder or tracker still holds (a live run of this or another window) are left
    alone: they are not unfinished, only not finished yet.
    """
    return [recover_recording(p) for p in unfinished_recordings(folder) if not in_use(p / "samples.bin")] + [
        recover_rows(p) for p in unfinished_rows(folder) if not in_use(p)
    ]


def unfinished_recordings(folder: str | Path) -> list[Path]:
    """Partial recordings (``*.recording`` folders) left in ``folder`` by a recording that was cut short."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.is_dir() and p.suffix == ".recording")


def unfinished_rows(folder: str | Path) -> list[Path]:
    """Row files (``*.partial``) that a killed run left in ``folder`` or ``folder/live``."""
    folder = Path(folder)
    found: list[Path] = []
    for d in (folder, folder / "live"):
        if d.is_dir():
            found += sorted(p for p in d.iterdir() if p.is_file() and p.name.endswith(PARTIAL))
    return found
