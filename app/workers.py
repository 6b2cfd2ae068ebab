"""Heavy work off the GUI thread: a QThread running one function, talking only through queued signals."""

from __future__ import annotations

import traceback
from collections.abc import Callable

from PySide6.QtCore import QObject, QThread, Signal


class _Runner(QObject):
    finished = Signal(object)
    failed = Signal(str)
    progressed = Signal(int, int)
    notified = Signal(object)

    def __init__(self, fn: Callable, thread: QThread, notify: bool) -> None:
        super().__init__()
        self._fn = fn
        self._thread = thread
        self._notify = notify

    def run(self) -> None:
        try:
            extra = (self.notified.emit,) if self._notify else ()
            result = self._fn(self.progressed.emit, self._thread.isInterruptionRequested, *extra)
        except InterruptedError as exc:
            self.failed.emit(f"cancelled: {exc}")
        except Exception as exc:  # shown to the operator as a dialog, never a crash
            self.failed.emit(
                f"{exc}" if isinstance(exc, ValueError | OSError) else f"{exc}\n\n{traceback.format_exc(limit=3)}"
            )
        else:
            self.finished.emit(result)


class Job(QObject):
    """Runs ``fn(report_progress, should_stop)`` (with ``notify``: ``fn(report_progress, should_stop, notify)``)
    in its own thread.

    Signals (delivered in the GUI thread): ``jobFinished(result)``, ``jobFailed(message)``,
    ``jobProgressed(done, total)``, ``jobNotified(object)`` for each ``notify(object)``. ``cancel()`` asks the function to stop (it polls ``should_stop``).
    """

    jobFinished = Signal(object)
    jobFailed = Signal(str)
    jobProgressed = Signal(int, int)
    jobNotified = Signal(object)

    def __init__(self, fn: Callable, parent: QObject | None = None, notify: bool = False) -> None:
        super().__init__(parent)
        self._thread = QThread()
        self._runner = _Runner(fn, self._thread, notify)
        self._runner.notified.connect(self.jobNotified)
        self._runner.moveToThread(self._thread)
        self._thread.started.connect(self._runner.run)
        self._runner.finished.connect(self.jobFinished)
        self._runner.failed.connect(self.jobFailed)
        self._runner.progressed.connect(self.jobProgressed)
        self._runner.finished.connect(self._thread.quit)
        self._runner.failed.connect(self._thread.quit)

    def start(self) -> None:
        self._thread.start()

    def cancel(self) -> None:
        self._thread.requestInterruption()

    def running(self) -> bool:
        return self._thread.isRunning()

    def wait(self, ms: int = 10000) -> bool:
        return self._thread.wait(ms)
