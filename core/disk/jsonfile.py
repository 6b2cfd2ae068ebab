"""Reading the project's JSON files (subject, model, label map) with messages that name the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def read_json(path: str | Path, what: str, error: type[Exception] = ValueError) -> Any:
    """Parse ``path``; a missing file or invalid JSON raises ``error`` naming the file and ``what`` it is."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except json.JSONDecodeError as exc:
        raise error(f"{path}: {what} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
