"""Agent processes for integration tests: started through the CLI, read through Zenoh."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from dsr import Graph
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.testing import loopback_settings
from dsr.zenoh.transport import ZenohTransport

ROOT = Path(__file__).resolve().parents[2]


def cortex(
    *args: str, timeout: float = 120, port: int | None = None
) -> subprocess.CompletedProcess[str]:
    """``cortex ARGS`` run to its end from the repository, output captured, no stdin; with
    ``port``, meeting on that rendezvous port (as :func:`spawn`)."""
    return subprocess.run(
        [sys.executable, "-m", "agents.cli", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        env=None if port is None else _env(port),
    )


def reap(p: subprocess.Popen[Any], *, kill: bool = True) -> int:
    """Stop ``p`` (SIGKILL, or SIGTERM with ``kill=False``) if it still runs, wait for it and
    close its pipes; its exit status."""
    if p.poll() is None:
        (p.kill if kill else p.terminate)()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)
    for stream in (p.stdin, p.stdout, p.stderr):
        if stream is not None:
            stream.close()
    return int(p.returncode)


def _env(port: int) -> dict[str, str]:
    return {
        **os.environ,
        "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}",
        "PYTHONUNBUFFERED": "1",
    }


def spawn(port: int, *args: str) -> subprocess.Popen[str]:
    """``cortex ARGS`` started from the repository, meeting on rendezvous ``port``; its output
    piped (text, unbuffered), no stdin."""
    return subprocess.Popen(
        [sys.executable, "-m", "agents.cli", *args],
        cwd=ROOT,
        env=_env(port),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


class AgentProc:
    """``cortex agent run`` in a child process; its stdout lines are read on a thread."""

    def __init__(self, kind: str, agent_id: int, graph: str, port: int, *sets: str) -> None:
        cmd = ["agent", "run", kind, "--id", str(agent_id), "--graph", graph]
        for s in sets:
            cmd += ["--set", s]
        self.agent_id = agent_id
        self.proc = spawn(port, *cmd)
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        self._readers = [
            threading.Thread(target=self._read, daemon=True),
            threading.Thread(target=self._read_err, daemon=True),
        ]
        for t in self._readers:
            t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.stderr.append(line)

    def wait_ready(self, timeout: float = 30.0) -> dict[str, Any]:
        while True:
            try:
                line = self.lines.get(timeout=timeout)
            except queue.Empty:
                raise AssertionError(
                    f"agent {self.agent_id} not ready after {timeout} s; stderr: "
                    + "".join(self.stderr[-20:])
                ) from None
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            if msg.get("event") == "ready":
                return dict(msg)

    def kill9(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._close()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._close()
        return int(self.proc.returncode)

    def _close(self) -> None:
        """Close the pipes once the readers saw their end (the process is gone)."""
        for t in self._readers:
            t.join(timeout=5)
        reap(self.proc)


class Launcher:
    """``cortex launch`` (``argv``) in a child process; its JSON events on a queue."""

    def __init__(self, argv: list[str]) -> None:
        self.proc = subprocess.Popen(
            argv,
            cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self.seen: list[dict[str, Any]] = []
        self.log: list[str] = []
        self._threads = [
            threading.Thread(target=self._read, daemon=True),
            threading.Thread(target=self._read_log, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.events.put(json.loads(line))

    def _read_log(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.log.append(line)

    def expect(self, timeout: float = 60.0, **match: Any) -> dict[str, Any]:
        """The next event with these fields (events before it are kept in ``seen``)."""
        while True:
            try:
                ev = self.events.get(timeout=timeout)
            except queue.Empty:
                raise AssertionError(
                    f"no event {match} within {timeout} s; log:\n" + "".join(self.log[-30:])
                ) from None
            self.seen.append(ev)
            if all(ev.get(k) == v for k, v in match.items()):
                return ev

    def close(self) -> int:
        status = reap(self.proc, kill=False)
        for t in self._threads:
            t.join(timeout=5)
        return status


def launch_argv(file: Path, host: str) -> list[str]:
    return [sys.executable, "-m", "agents.cli", "launch", str(file), "--host", host]


class Observer:
    """An in-process replica (no presence token) plus direct reads of agents' replicas."""

    def __init__(
        self,
        graph: str,
        port: int,
        max_message_bytes: int = 64 << 20,
        anti_entropy_s: float | None = 0.2,
        presence: bool = False,
        settings: ZenohSettings | None = None,
    ) -> None:
        self.session = open_session(settings or loopback_settings(port))
        self.transport = ZenohTransport(
            self.session, graph, presence=presence, max_message_bytes=max_message_bytes
        )
        self.graph = Graph(2**31 + 7, graph, transport=self.transport)
        if anti_entropy_s is not None:
            self.graph.start_anti_entropy(anti_entropy_s)

    def replica_of(self, agent_id: int, timeout: float = 2.0) -> Graph | None:
        """What agent ``agent_id``'s own process holds right now (its snapshot)."""
        blob = self.transport.fetch_snapshot(agent_id, timeout)
        if blob is None:
            return None
        g = Graph(0)
        g.receive(blob)
        return g

    def close(self) -> None:
        self.graph.close()
        self.session.close()
