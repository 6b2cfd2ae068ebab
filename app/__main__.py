"""Entry point: ``handtrack-gui [SESSION_FOLDER]`` or ``python -m handtrack_app``."""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    from PySide6.QtWidgets import QApplication

    from handtrack_app.main_window import MainWindow

    args = list(sys.argv[1:] if argv is None else argv)
    app = QApplication.instance() or QApplication([sys.argv[0]])
    app.setApplicationName("HandTrack")
    window = MainWindow(args[0] if args else None)
    window.show()
    return app.exec()


if __name__ == "__main__":
    sys.exit(main())
