"""The benchmark's replica processes, seen from the controller: start, command, signal, reap."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["ReplicaProcess", "child_env", "reap_orphans"]

ROOT = Path(__file__).resolve().parents[2]
MARK = "CXBENCH_CONTROLLER"  # in every child's environment: the pid of the run that made it


def child_env() -> dict[str, str]:
    """The environment of the run's children: this checkout on the path, and the mark that
    lets a later run find them if this one was killed with SIGKILL."""
    return {**os.environ, "PYTHONPATH": str(ROOT), MARK: str(os.getpid())}


def reap_orphans() -> list[int]:
    """Kill the children of runs whose controller is gone (a SIGKILLed run leaves them, a
    SIGSTOPped replica for ever); the pids killed."""
    killed = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            env = Path(f"/proc/{entry}/environ").read_bytes().split(b"\0")
        except OSError:
            continue
        mark = next((e[len(MARK) + 1 :] for e in env if e.startswith(MARK.encode() + b"=")), None)
        if mark is None or not mark.isdigit() or os.path.exists(f"/proc/{int(mark)}"):
            continue
        pid = int(entry)
        for sig in (signal.SIGCONT, signal.SIGKILL):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                break
        killed.append(pid)
    return killed


class ReplicaProcess:
    """One incarnation of replica ``agent``: a child process in a session of its own, speaking
    JSON lines (see :mod:`agents.consistency.replica`). Statuses go to ``on_status``; other
    lines wait in :attr:`replies` for :meth:`ask`."""

    def __init__(
        self,
        agent: int,
        cfg: dict[str, Any],
        wrap: Callable[[list[str]], list[str]],
        on_status: Callable[[dict[str, Any]], None],
        log: Path,
    ) -> None:
        self.agent = agent
        self.incarnation = int(cfg["incarnation"])
        self.replies: queue.Queue[dict[str, Any]] = queue.Queue()
        self.stopped = False  # SIGSTOPped
        argv = wrap([sys.executable, "-m", "agents.consistency.replica", json.dumps(cfg)])
        self.log = log
        self._err = open(log, "ab")  # noqa: SIM115 - closed in reap()
        self.p = subprocess.Popen(
            argv,
            cwd=ROOT,
            env=child_env(),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._err,
            text=True,
            start_new_session=True,
        )
        self.started = time.monotonic_ns()
        self._on_status = on_status
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("type") == "status":
                self._on_status(msg)
            else:
                self.replies.put(msg)
        self.replies.put({"type": "eof"})

    def _exit(self) -> str:
        """How the process ended (it closed its output: it is exiting), with the last line
        of its log, where its error is."""
        try:
            code: int | None = self.p.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            code = None
        self._err.flush()
        try:
            lines = self.log.read_text(errors="replace").strip().splitlines()
        except OSError:
            lines = []
        last = f": {lines[-1].strip()}" if lines else ""
        return ("closed its output" if code is None else f"exited (code {code})") + last

    @property
    def alive(self) -> bool:
        return self.p.poll() is None

    def send(self, cmd: dict[str, Any]) -> bool:
        if not self.alive or self.p.stdin is None:
            return False
        try:
            self.p.stdin.write(json.dumps(cmd) + "\n")
            self.p.stdin.flush()
        except (BrokenPipeError, OSError):
            return False
        return True

    def expect(self, kind: str, timeout: float) -> dict[str, Any]:
        """The next reply of type ``kind`` (RuntimeError after ``timeout`` s or at exit)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                msg = self.replies.get(timeout=max(0.0, left))
            except queue.Empty:
                raise RuntimeError(
                    f"replica {self.agent} did not answer {kind!r} within {timeout:g} s"
                ) from None
            if msg.get("type") == kind:
                return msg
            if msg.get("type") == "eof":
                raise RuntimeError(f"replica {self.agent} {self._exit()}")

    def ask(self, cmd: dict[str, Any], kind: str, timeout: float = 30.0) -> dict[str, Any]:
        if not self.send(cmd):
            raise RuntimeError(f"replica {self.agent} is not running")
        return self.expect(kind, timeout)

    def signal(self, sig: int) -> None:
        if self.alive:
            os.killpg(self.p.pid, sig)
            if sig == signal.SIGSTOP:
                self.stopped = True
            elif sig == signal.SIGCONT:
                self.stopped = False

    def reap(self, timeout: float = 10.0) -> None:
        """End the process (asked first, then TERM, then KILL) and wait for it."""
        if self.alive:
            if self.stopped:
                self.signal(signal.SIGCONT)
            self.send({"cmd": "exit"})
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                for sig in (signal.SIGTERM, signal.SIGKILL):
                    try:
                        os.killpg(self.p.pid, sig)
                    except ProcessLookupError:
                        break
                    try:
                        self.p.wait(timeout=3)
                        break
                    except subprocess.TimeoutExpired:
                        continue
        if self.p.stdin is not None:
            with contextlib.suppress(OSError):  # (a pipe the dead child broke)
                self.p.stdin.close()
        self._reader.join(timeout=5)
        if self.p.stdout is not None:
            self.p.stdout.close()
        self._err.close()
