"""Write files so that a reader never sees a partial one."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

_TMP = ".part-"


@contextlib.contextmanager
def atomic_path(path: str | Path, durable: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); rename it over ``path`` on success.

    On any exception the temporary file is removed and ``path`` is left untouched. With
    ``durable`` the data is synced to the disk before the rename, so even a power cut leaves
    either the old file or the whole new one (an autosave on every keystroke passes False).
    Temporary files that killed processes left beside ``path`` are removed first.
    """
    path = Path(path)
    _remove_stale(path)
    tmp = path.with_name(f".{path.stem}{_TMP}{os.getpid()}{path.suffix}")
    try:
        yield tmp
        if durable:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _remove_stale(path: Path) -> None:
    """Delete ``.<stem>.part-<pid><suffix>`` siblings whose process no longer exists."""
    prefix = f".{path.stem}{_TMP}"
    try:
        siblings = list(path.parent.glob(f"{glob_escape(prefix)}*{glob_escape(path.suffix)}"))
    except OSError:
        return
    for p in siblings:
        pid = p.name[len(prefix) : len(p.name) - len(path.suffix)]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            with contextlib.suppress(OSError):
                p.unlink()


def glob_escape(text: str) -> str:
    return "".join(f"[{c}]" if c in "*?[" else c for c in text)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
