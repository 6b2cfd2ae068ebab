"""The C3D header check shared by the whole-file reader and the streaming reader/writer."""

from __future__ import annotations

import struct
from pathlib import Path

from handtrack.io.markerdata import TrialFormatError

UNIT_SCALE = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


def check_header(path: Path) -> None:
    """Validate the 512-byte header and the file length before ezc3d sees the file."""
    size = path.stat().st_size
    if size == 0:
        raise TrialFormatError(f"{path}: empty file")
    with path.open("rb") as fh:
        head = fh.read(512)
        if len(head) < 512 or head[1] != 0x50:
            raise TrialFormatError(f"{path}: not a C3D file (bad header)")
        param_block = head[0]
        fh.seek((param_block - 1) * 512)
        phead = fh.read(4)
    if len(phead) < 4:
        raise TrialFormatError(f"{path}: truncated C3D file (parameter section missing)")
    if phead[3] != 84:  # not Intel byte order: leave the length check to ezc3d
        return
    n_points, n_analog, first, last = struct.unpack_from("<HHHH", head, 2)
    scale = struct.unpack_from("<f", head, 12)[0]
    data_block = struct.unpack_from("<H", head, 16)[0]
    n_frames = max(0, last - first + 1)
    word = 4 if scale < 0 else 2
    need = (data_block - 1) * 512 + n_frames * (4 * n_points + n_analog) * word
    if size < need:
        raise TrialFormatError(
            f"{path}: truncated C3D file ({size} bytes, the header announces {n_frames} frames needing {need})"
        )
