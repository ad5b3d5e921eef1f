"""The benchmark's replica processes, seen from the controller: start, command, signal, reap."""

from __future__ import annotations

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

__all__ = ["ReplicaProcess"]

ROOT = Path(__file__).resolve().parents[2]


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
        self._err = open(log, "ab")  # noqa: SIM115 - closed in reap()
        self.p = subprocess.Popen(
            argv,
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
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
                raise RuntimeError(f"replica {self.agent} exited (code {self.p.poll()})")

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
        for f in (self.p.stdin,):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        self._reader.join(timeout=5)
        if self.p.stdout is not None:
            self.p.stdout.close()
        self._err.close()
