"""HandTrack desktop app (PySide6). The only package that knows about widgets."""
