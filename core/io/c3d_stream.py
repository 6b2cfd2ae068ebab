"""Stream the points of a float C3D file frame-chunk by frame-chunk (bounded memory).

ezc3d reads whole files, and stops at 65,535 frames (the 16-bit header field) even where the
file holds more. For long trials (an hour at 120 Hz is 432,000 frames) the header and parameter
section are parsed here and the data block is read a chunk at a time, so only the frames being
processed are in memory. Only Intel-order float C3D files are streamed; others are read whole
by :func:`core.io.c3d.read_c3d`.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handtrack.io.c3d_header import UNIT_SCALE, check_header
from handtrack.io.markerdata import TrialFormatError


@dataclass(frozen=True)
class C3DLayout:
    labels: tuple[str, ...]
    rate_hz: float
    units_scale: float
    n_frames: int
    first_frame: int
    n_points: int
    n_analog_words: int
    data_offset: int


def _parameters(raw: bytes, start: int) -> dict[tuple[str, str], object]:
    """Parse the parameter section into {(GROUP, NAME): value} (numbers as arrays, text as strings)."""
    groups: dict[int, str] = {}
    params: dict[tuple[int, str], object] = {}
    pos = start + 4
    while pos + 2 <= len(raw):
        nchar = abs(struct.unpack_from("<b", raw, pos)[0])
        gid = struct.unpack_from("<b", raw, pos + 1)[0]
        if nchar == 0:
            break
        name = raw[pos + 2 : pos + 2 + nchar].decode("latin-1").strip().upper()
        off_pos = pos + 2 + nchar
        offset = struct.unpack_from("<h", raw, off_pos)[0]
        body = off_pos + 2
        if gid < 0:
            groups[-gid] = name
        else:
            dtype = struct.unpack_from("<b", raw, body)[0]
            ndims = raw[body + 1]
            dims = list(raw[body + 2 : body + 2 + ndims])
            data = body + 2 + ndims
            count = int(np.prod(dims)) if dims else 1
            size = abs(dtype)
            chunk = raw[data : data + count * size]
            if dtype == -1:
                if len(dims) >= 2:
                    width = dims[0]
                    params[(gid, name)] = (
                        [chunk[i : i + width].decode("latin-1").strip() for i in range(0, len(chunk), width)]
                        if width
                        else [""] * int(np.prod(dims[1:]))
                    )
                else:
                    params[(gid, name)] = chunk.decode("latin-1").strip()
            elif dtype == 4:
                params[(gid, name)] = np.frombuffer(chunk, "<f4").astype(float)
            elif dtype == 2:
                params[(gid, name)] = np.frombuffer(chunk, "<i2").astype(int)
            else:
                params[(gid, name)] = np.frombuffer(chunk, "u1").astype(int)
        if offset == 0:
            break
        pos = off_pos + offset
    return {(groups.get(g, "?"), n): v for (g, n), v in params.items()}


def _first(par: dict, key: tuple[str, str], default: float) -> float:
    """The first value of a numeric parameter, or ``default`` when it is absent or empty."""
    values = np.atleast_1d(par.get(key, [default]))
    return float(values[0]) if values.size else default


def layout(path: str | Path) -> C3DLayout | None:
    """The layout of a streamable (Intel float) C3D, or None if it must be read whole."""
    path = Path(path)
    check_header(path)
    with path.open("rb") as fh:
        head = fh.read(512)
        pblock = head[0]
        fh.seek((pblock - 1) * 512)
        phead = fh.read(4)
        if len(phead) < 4 or pblock == 0:
            raise TrialFormatError(f"{path}: corrupt C3D header (parameter section at block {pblock})")
        if phead[3] != 84:
            return None
        fh.seek((pblock - 1) * 512)
        raw = fh.read(phead[2] * 512)
    n_points, n_analog, first, last = struct.unpack_from("<HHHH", head, 2)
    scale = struct.unpack_from("<f", head, 12)[0]
    data_block = struct.unpack_from("<H", head, 16)[0]
    if scale >= 0:
        return None
    try:
        par = _parameters(raw, 0)
    except (struct.error, IndexError, ValueError) as exc:
        raise TrialFormatError(f"{path}: corrupt C3D parameter section ({exc})") from None
    labels = par.get(("POINT", "LABELS"), [])
    labels = [labels] if isinstance(labels, str) else list(labels)
    labels += list(par.get(("POINT", "LABELS2"), []) or [])
    rate = _first(par, ("POINT", "RATE"), np.nan)
    if not np.isfinite(rate) or rate <= 0:
        raise TrialFormatError(f"{path}: POINT:RATE is missing or zero")
    units = str(par.get(("POINT", "UNITS"), "mm") or "mm").strip().lower()
    if units not in UNIT_SCALE:
        raise TrialFormatError(f"{path}: unknown POINT:UNITS {units!r} (expected mm or m)")
    used = int(_first(par, ("POINT", "USED"), n_points))
    start = int(_first(par, ("POINT", "DATA_START"), data_block))
    labels = [s.strip() for s in labels][:used]
    if len(labels) != used:
        raise TrialFormatError(f"{path}: {used} points but {len(labels)} labels")
    n_frames = last - first + 1
    frame_bytes = 4 * (4 * used + n_analog)
    frames_par = int(_first(par, ("POINT", "FRAMES"), n_frames))
    if last == 65535 or frames_par < 0:  # the 16-bit header cannot count them: the file length does
        n_frames = (path.stat().st_size - (start - 1) * 512) // frame_bytes
        # the file is padded to whole 512-byte blocks: trailing frames of exact zeros are padding
        with path.open("rb") as fh:
            tail = min(n_frames, 512 // frame_bytes + 1)
            fh.seek((start - 1) * 512 + (n_frames - tail) * frame_bytes)
            block = np.fromfile(fh, "<f4", count=tail * (4 * used + n_analog)).reshape(tail, -1)
        zero = ~block.any(axis=1)
        while tail and zero[tail - 1]:
            tail -= 1
            n_frames -= 1
    # the header counts frames from 1; MarkerData (like ezc3d) from 0
    return C3DLayout(
        tuple(labels), rate, UNIT_SCALE[units], int(n_frames), first - 1, used, n_analog, (start - 1) * 512
    )


def iter_chunks(path: str | Path, lay: C3DLayout, chunk: int = 4096) -> Iterator[np.ndarray]:
    """Yield (k, points, 3) mm arrays, NaN where the residual is negative."""
    width = 4 * lay.n_points + lay.n_analog_words
    with Path(path).open("rb") as fh:  # explicit reads (not a memory map): resident memory stays one chunk
        fh.seek(lay.data_offset)
        for s in range(0, lay.n_frames, chunk):
            k = min(chunk, lay.n_frames - s)
            raw = np.fromfile(fh, "<f4", count=k * width)
            if raw.size < k * width:
                raise TrialFormatError(f"{path}: truncated C3D data at frame {s + raw.size // width}")
            block = raw.reshape(k, width)[:, : 4 * lay.n_points].astype(np.float64).reshape(k, lay.n_points, 4)
            pts = block[:, :, :3] * lay.units_scale
            pts[block[:, :, 3] < 0] = np.nan
            yield pts
