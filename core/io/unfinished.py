"""Outputs that a run left unfinished: find them, keep them under a name no later run takes.

A writer that streams rows (``handtrack live``) writes ``<name>.partial`` and renames it to
``<name>`` when it stops; a run that was killed leaves the ``.partial``. Nothing here ever
deletes or overwrites data: a cut-short output is moved to ``<stem>.recovered-<time><suffix>``
(the time it was last written, ``-2``, ``-3``, ... if that name is taken), its torn last line, if
any, dropped. The operator is told each new name.
"""

from __future__ import annotations

import errno
import fcntl
import os
import time
from pathlib import Path

PARTIAL = ".partial"
RECOVERED_TAG = ".recovered-"


class _PlainOSError(OSError):
    """An OSError whose text is its message alone (no ``[Errno N]`` for the operator to decode)."""

    code = errno.EIO

    def __init__(self, message: str) -> None:
        super().__init__(self.code, message)

    def __str__(self) -> str:
        return str(self.strerror)


class OutputExistsError(_PlainOSError):
    """A run would replace a file that holds data the operator already has (refused unless asked)."""

    code = errno.EEXIST


class DiskFullError(_PlainOSError):
    """A write failed for want of space; the message says what was kept and where."""

    code = errno.ENOSPC


def recovered_name(path: str | Path, when_s: float | None = None) -> Path:
    """A free name ``<stem>.recovered-<YYYYmmdd-HHMMSS>[-k]<suffix>`` beside ``path``."""
    path = Path(path)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(time.time() if when_s is None else when_s))
    base = f"{path.stem}{RECOVERED_TAG}{stamp}"
    candidate = path.with_name(base + path.suffix)
    k = 2
    while candidate.exists() or _partial_of(candidate).exists():
        candidate = path.with_name(f"{base}-{k}{path.suffix}")
        k += 1
    return candidate


def _partial_of(path: Path) -> Path:
    return path.with_name(path.name + PARTIAL)


def is_recovered(path: str | Path) -> bool:
    """True for a file that recovery made (its name carries ``.recovered-``)."""
    return RECOVERED_TAG in Path(path).name


def recover_partial_rows(partial: str | Path) -> tuple[Path, int]:
    """Move a cut-short row file ``X.csv.partial`` to ``X.recovered-<time>.csv``; (new path, data rows).

    A last line without its newline (the write the kill interrupted) is dropped; every whole row
    is kept byte for byte. A file killed before its first row holds no data and is removed (returns its own path and 0).
    """
    partial = Path(partial)
    final = partial.with_name(partial.name.removesuffix(PARTIAL))
    target = recovered_name(final, partial.stat().st_mtime)
    with partial.open("rb+") as fh:
        data = fh.read()
        whole = data.rfind(b"\n") + 1
        if whole < len(data):
            fh.truncate(whole)
    rows = max(data[:whole].count(b"\n") - 1, 0)  # the header line is not a row
    if rows == 0:
        partial.unlink()
        return partial, 0
    os.replace(partial, target)
    return target, rows


def refuse_existing(paths: list[Path | None], overwrite: bool, what: str = "--overwrite") -> None:
    """Raise :class:`OutputExistsError` naming the first of ``paths`` that exists (unless ``overwrite``)."""
    if overwrite:
        return
    for p in paths:
        if p is not None and Path(p).exists():
            raise OutputExistsError(
                f"{p} already exists and holds an earlier run's data: choose another name, move it away, "
                f"or pass {what} to replace it",
            )


def is_disk_full(exc: BaseException) -> bool:
    """True when ``exc`` (or what it wraps) says the disk or the user's quota is full."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def hold(fh) -> None:
    """Mark an open file as being written (an advisory lock the OS drops when the writer dies)."""
    fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def in_use(path: str | Path) -> bool:
    """True while a live writer (this process or another) holds ``path``: recovery leaves it alone."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing drops the probe's own lock
    return False
