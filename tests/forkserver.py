"""A fork server for the kill tests: import HandTrack once, then fork a real child process per run.

A kill test needs hundreds of real processes that each do a writer's work and die by SIGKILL at
a chosen moment. Starting Python, numpy, numba's kernels and Qt afresh costs 1-3 s a process;
forking a server that has already imported them costs milliseconds, and the child is an
ordinary process that the kernel kills like any other. Nothing touches LSL or creates a
QApplication before the fork (both start threads), so a child begins single-threaded.

Protocol (JSON lines on stdin/stdout):
``{"op": "run", "call": "module:function", "args": [...], "log": path}`` -> ``{"pid": N}``: the child
runs ``function(*args)`` with stdout and stderr going to ``log`` (line-buffered) and exits with
its return value; ``{"op": "wait", "pid": N}`` -> ``{"code": exit code or null, "signal": N or null}``.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _child(req: dict) -> None:
    code = 1
    try:
        fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)  # the server's request pipe is not the child's to read
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        module, name = req["call"].split(":")
        result = getattr(importlib.import_module(module), name)(*req.get("args", []))
        code = int(result or 0)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 (the child reports everything and exits)
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def serve(preload: list[str]) -> None:
    for spec in preload:
        module, _, name = spec.partition(":")
        mod = importlib.import_module(module)
        if name:
            getattr(mod, name)()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        req = json.loads(line)
        if req["op"] == "run":
            pid = os.fork()
            if pid == 0:
                _child(req)
            print(json.dumps({"pid": pid}), flush=True)
        elif req["op"] == "wait":
            _, status = os.waitpid(req["pid"], 0)
            sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
            code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else None
            print(json.dumps({"code": code, "signal": sig}), flush=True)


def _finished(pid: int) -> bool:
    """True once ``pid`` (the server's child, so not ours to wait for) has exited: a zombie or gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat[stat.rindex(")") + 2] in "ZX"


class ForkServer:
    """The test side: ``run(call, args, log) -> pid``, ``wait(pid) -> (code, signal)``, ``close()``."""

    def __init__(self, preload: list[str], env: dict[str, str] | None = None) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, __file__, *preload],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=env,
        )
        self._read()  # ready

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the fork server died (exit {self.proc.wait()})")
        return json.loads(line)

    def _ask(self, req: dict) -> dict:
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def run(self, call: str, args: list, log: Path) -> int:
        return self._ask(
            {"op": "run", "call": call, "args": [str(a) if isinstance(a, Path) else a for a in args], "log": str(log)}
        )["pid"]

    def wait(self, pid: int) -> tuple[int | None, int | None]:
        r = self._ask({"op": "wait", "pid": pid})
        return r["code"], r["signal"]

    def run_and_kill(
        self, call: str, args: list, log: Path, after_s: float, word: str | None = None, limit_s: float = 30.0
    ) -> tuple[int | None, int | None, float]:
        """Run, SIGKILL after ``after_s`` (if still running); (code, signal, seconds it ran). With ``word``, the
        ``after_s`` count from when the child first prints it (a moment inside the part of the run that matters,
        however long this run's start-up took; waiting for it gives up after ``limit_s``)."""
        t0 = time.monotonic()
        pid = self.run(call, args, log)
        if word is not None:
            while not (log.exists() and word in log.read_text(errors="replace")) and not _finished(pid):
                if time.monotonic() - t0 > limit_s:
                    break
                time.sleep(0.005)
        deadline = (t0 if word is None else time.monotonic()) + after_s
        while time.monotonic() < deadline and not _finished(pid):
            time.sleep(min(0.005, max(deadline - time.monotonic(), 0)))
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
        code, sig = self.wait(pid)
        return code, sig, time.monotonic() - t0

    def time_to(self, call: str, args: list, log: Path, word: str, limit_s: float = 30.0) -> float:
        """Seconds from fork until the child prints ``word`` (it is then killed): how long a run's start-up
        takes on this machine, so that kill moments can be drawn over the part of the run that matters."""
        t0 = time.monotonic()
        pid = self.run(call, args, log)
        while not (log.exists() and word in log.read_text(errors="replace")):
            if time.monotonic() - t0 > limit_s:
                os.kill(pid, 9)
                self.wait(pid)
                raise TimeoutError(f"{call} did not print {word!r} within {limit_s:g} s: {log.read_text()}")
            time.sleep(0.01)
        took = time.monotonic() - t0
        os.kill(pid, 9)
        self.wait(pid)
        return took

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(10)
        self.proc.stdout.close()


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    serve(sys.argv[1:])
