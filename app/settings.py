"""The one place that makes QSettings."""

from __future__ import annotations

from PySide6.QtCore import QSettings

ORGANISATION = "HandTrack"
APPLICATION = "HandTrack"


def settings() -> QSettings:
    return QSettings(QSettings.Format.IniFormat, QSettings.Scope.UserScope, ORGANISATION, APPLICATION)


def recent_sessions() -> list[str]:
    value = settings().value("recent_sessions", [])
    if isinstance(value, str):
        return [value]
    return [str(v) for v in (value or [])]


def remember_session(path: str, keep: int = 8) -> None:
    items = [path] + [p for p in recent_sessions() if p != path]
    settings().setValue("recent_sessions", items[:keep])
