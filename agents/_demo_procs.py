"""Agent processes for the demo's live parts: started through the CLI on a rendezvous port,
ready when they say so, stopped with a bounded wait."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dsr import Graph
from dsr.zenoh.ports import free_port
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["DemoProc", "DemoRun", "free_port", "wait_for"]

ROOT = Path(__file__).resolve().parents[1]


def wait_for(pred: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


class DemoProc:
    """``cortex agent run ARGS`` (or ``cortex COMMAND ARGS``) on the rendezvous ``port``."""

    def __init__(self, port: int, *args: str, command: tuple[str, ...] = ("agent", "run")) -> None:
        env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
        self.lines: list[str] = []
        # its log, for when it fails (closed by stop())
        self._err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115
        self.p = subprocess.Popen(
            [sys.executable, "-m", "agents.cli", *command, *args],
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=self._err,
            text=True,
        )

    def ready(self, timeout: float = 60.0) -> bool:
        assert self.p.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.p.stdout.readline()
            if not line:
                return False
            self.lines.append(line)
            try:
                if json.loads(line).get("event") == "ready":
                    return True
            except json.JSONDecodeError:
                continue
        return False

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)
        if self.p.stdout is not None:
            self.p.stdout.close()
        self._err.close()

    def log_tail(self, lines: int = 20) -> str:
        """The last lines the process wrote to stderr (why it did not start, say)."""
        if self._err.closed:
            return ""
        self._err.seek(0)
        return "".join(self._err.readlines()[-lines:])


class DemoRun:
    """One demo's agent processes on a rendezvous port of its own, and the observer replica
    it reads them through; :meth:`close` stops everything (idempotent)."""

    def __init__(self) -> None:
        self.port = free_port()
        self.procs: list[DemoProc] = []
        self.session: Any = None  # (a Zenoh session: only dsr.zenoh names its type)
        self.graph: Graph | None = None

    def start(self, *args: str, command: tuple[str, ...] = ("agent", "run")) -> DemoProc | None:
        """``cortex agent run ARGS`` (or ``cortex COMMAND ARGS``); the process once it is
        ready, None if it never was."""
        p = DemoProc(self.port, *args, command=command)
        self.procs.append(p)
        return p if p.ready() else None

    def keeper(self, graph: str = "demo", world: str = "kinova_table") -> DemoProc | None:
        """An idle agent (id 1) that starts ``graph`` seeded with ``world``, if nobody has it."""
        return self.start(
            "idle",
            "--id",
            "1",
            "--graph",
            graph,
            "--set",
            "join_timeout=0.5",
            "--set",
            f"seed_world={world}",
        )

    def observe(self, agent_id: int, graph: str = "demo") -> Graph:
        """A replica of ``graph`` joined to the agents', with anti-entropy running."""
        session = self.session = open_session(
            ZenohSettings(rendezvous=f"tcp/127.0.0.1:{self.port}")
        )
        g = self.graph = Graph(agent_id, graph, transport=ZenohTransport(session, graph))
        g.join(timeout=10)
        g.start_anti_entropy(0.5)
        return g

    def close(self) -> None:
        if self.graph is not None:
            self.graph.close()
            self.graph = None
        if self.session is not None:
            self.session.close()
            self.session = None
        for p in self.procs:
            p.stop()
        self.procs = []
