"""Label maps: ``{"their label": "our label"}`` JSON files the operator can edit.

Besides a protocol label, a target may be a role: ``forearm`` (the marker is one of 3 or more
rigid on the forearm that carry the root frame instead of the bracelet) or ``palm`` (rigid on the
palm, used as an extra observation of the wrist). Such markers keep their own label.
"""

from __future__ import annotations

from pathlib import Path

from handtrack.disk.jsonfile import read_json
from handtrack.io.markerdata import TrialFormatError
from handtrack.model.layout import MARKER_LABELS, ROLES, marker_set_from_map


def load_label_map(path: str | Path | None) -> dict[str, str]:
    """Read and validate a label map; ``None`` gives the identity (no map)."""
    if path is None:
        return {}
    path = Path(path)
    data = read_json(path, "label map", TrialFormatError)
    if isinstance(data, dict) and isinstance(data.get("labels"), dict):
        data = data["labels"]  # a map file may carry a description beside the mapping
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise TrialFormatError(f'{path}: a label map must be a JSON object of strings {{"their label": "our label"}}')
    unknown = sorted({v for v in data.values() if v not in MARKER_LABELS and v not in ROLES})
    if unknown:
        raise TrialFormatError(
            f"{path}: label map targets unknown protocol label(s): {', '.join(unknown)} "
            f"(allowed: the protocol labels, or the roles {' / '.join(ROLES)})"
        )
    try:
        marker_set_from_map(data)
    except ValueError as exc:
        raise TrialFormatError(f"{path}: {exc}") from None
    return dict(data)
