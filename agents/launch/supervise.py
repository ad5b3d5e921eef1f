"""Keeping one host's processes running: start, restart with backoff, give up, stop in order.

Each child is a command line (a router, an agent). The supervisor starts them in order and,
for a child marked ``wait_ready``, waits for its ``{"event": "ready"}`` line before the next
one starts (the router before its clients). A child that exits is restarted as its policy says
(``on-failure``: a non-zero status or a signal; ``always``; ``never``): at once after a run
that lasted ``fast_s`` or more, else after ``backoff_s``, doubling up to ``backoff_max_s``;
after ``give_up_after`` fast crashes in a row it is left down. Every start, ready, exit,
restart and give-up is one log line. :meth:`Supervisor.stop` (SIGINT/SIGTERM in
``cortex launch``) stops the children in the reverse order of their start - the agents, then
the router - each with SIGTERM, then SIGKILL after ``stop_deadline_s``.

Children run in a session of their own (a Ctrl-C in the terminal reaches only the launcher,
which stops them in order) and receive SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``).
Their output is forwarded line by line, prefixed with their name.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

from agents.launch.model import Supervision

__all__ = ["Child", "ChildState", "Supervisor"]


@dataclass(frozen=True)
class Child:
    """A process to keep running. ``wait_ready``: the next child starts once it is ready."""

    name: str
    argv: tuple[str, ...]
    restart: str = "on-failure"
    wait_ready: bool = False
    env: dict[str, str] = field(default_factory=dict)


@dataclass
class ChildState:
    child: Child
    proc: subprocess.Popen[str] | None = None
    started: float = 0.0
    starts: int = 0
    fast_crashes: int = 0
    restart_at: float | None = None
    ready: threading.Event = field(default_factory=threading.Event)
    gave_up: bool = False
    done: bool = False  # exited and not to be restarted
    last_status: int | None = None
    reader: threading.Thread | None = None


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class Supervisor:
    """Runs ``children`` as ``policy`` says; :meth:`run` returns an exit status."""

    def __init__(
        self,
        children: Sequence[Child],
        policy: Supervision,
        *,
        log: Callable[[str], None] | None = None,
        events: IO[str] | None = None,
        output: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.states = [ChildState(c) for c in children]
        self.policy = policy
        self.log = log or (lambda line: print(f"launch: {line}", file=sys.stderr, flush=True))
        self.events = events
        self.output = output if output is not None else sys.stderr
        self.clock = clock
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._out_lock = threading.Lock()
        self.all_ready_s: float | None = None

    # --- events ------------------------------------------------------------------------------

    def _event(self, **rec: Any) -> None:
        if self.events is not None:
            with self._out_lock:
                print(json.dumps(rec), file=self.events, flush=True)

    def _forward(self, st: ChildState, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("{") and '"ready"' in line:
                try:
                    ready = json.loads(line).get("event") == "ready"
                except json.JSONDecodeError:
                    ready = False
                if ready and proc is st.proc:
                    self.log(f"{st.child.name} ready (pid {proc.pid})")
                    self._event(event="ready", name=st.child.name, pid=proc.pid, start=st.starts)
                    st.ready.set()
                    self._wake.set()
                    continue
            with self._out_lock:
                self.output.write(f"[{st.child.name}] {line}")
                self.output.flush()
        # its output ended: it is exiting. Wake the supervisor once it has: the end of the
        # pipe comes a moment before the exit status, and a poll() in between would see a
        # running process and sleep until the next round (a 0.5 s later restart)
        proc.wait()
        self._wake.set()

    # --- the loop ----------------------------------------------------------------------------

    def _start(self, st: ChildState) -> None:
        st.starts += 1
        st.ready.clear()
        st.restart_at = None
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **st.child.env}
        try:
            proc = subprocess.Popen(
                list(st.child.argv),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=env,
                start_new_session=True,
                preexec_fn=_die_with_parent if sys.platform == "linux" else None,
            )
        except OSError as exc:
            self.log(f"{st.child.name} cannot start: {exc}")
            st.proc = None
            st.last_status = 127
            self._exited(st, 127, 0.0)
            return
        st.proc = proc
        st.started = self.clock()
        again = f" (start {st.starts})" if st.starts > 1 else ""
        self.log(f"started {st.child.name}{again}: pid {proc.pid}")
        self._event(event="started", name=st.child.name, pid=proc.pid, start=st.starts)
        st.reader = threading.Thread(target=self._forward, args=(st, proc), daemon=True)
        st.reader.start()

    def _exited(self, st: ChildState, status: int, ran: float) -> None:
        p = self.policy
        how = f"signal {-status}" if status < 0 else f"status {status}"
        failed = status != 0
        restart = st.child.restart == "always" or (st.child.restart == "on-failure" and failed)
        self._event(event="exit", name=st.child.name, status=status, ran_s=round(ran, 3))
        if not restart:
            self.log(f"{st.child.name} exited with {how} after {ran:.1f} s; not restarted")
            st.done = True
            return
        st.fast_crashes = st.fast_crashes + 1 if ran < p.fast_s else 0
        if st.fast_crashes >= p.give_up_after:
            self.log(
                f"{st.child.name} exited with {how} after {ran:.1f} s: {st.fast_crashes} fast "
                f"exits in a row (each within {p.fast_s:g} s); giving up on it"
            )
            self._event(event="gave-up", name=st.child.name, status=status)
            st.gave_up = st.done = True
            return
        delay = (
            0.0
            if st.fast_crashes == 0
            else min(p.backoff_max_s, p.backoff_s * 2 ** (st.fast_crashes - 1))
        )
        self.log(f"{st.child.name} exited with {how} after {ran:.1f} s; restart in {delay:g} s")
        st.restart_at = self.clock() + delay

    def _reap(self, st: ChildState) -> None:
        proc = st.proc
        if proc is None or proc.poll() is None:
            return
        if st.reader is not None:
            st.reader.join(timeout=2)
        if proc.stdout is not None:
            proc.stdout.close()
        st.proc = None
        st.last_status = int(proc.returncode)
        self._exited(st, int(proc.returncode), self.clock() - st.started)

    def _service(self, st: ChildState) -> None:
        """Note ``st``'s exit if it exited; start it again if its restart is due."""
        self._reap(st)
        if st.restart_at is not None and self.clock() >= st.restart_at:
            self._start(st)

    def _pause(self) -> None:
        """Until something happens (an exit, a ready line, stop) or the next restart is due."""
        waits = [s.restart_at - self.clock() for s in self.states if s.restart_at is not None]
        self._wake.wait(max(0.0, min([0.5, *waits])))
        self._wake.clear()

    def run(self) -> int:
        """Start everything, supervise until :meth:`stop` (or until every child is done), stop
        everything; 0 if every child ran (none gave up or ended in failure), else 1."""
        t0 = self.clock()
        try:
            for st in self.states:
                if self._stop.is_set():
                    break
                self._start(st)
                while st.child.wait_ready and not (
                    st.ready.is_set() or st.done or self._stop.is_set()
                ):
                    self._pause()
                    self._service(st)
            while not self._stop.is_set():
                if self.all_ready_s is None and all(s.ready.is_set() for s in self.states):
                    self.all_ready_s = self.clock() - t0
                    self.log(f"every child is ready ({self.all_ready_s:.2f} s)")
                    self._event(event="all-ready", seconds=round(self.all_ready_s, 3))
                for st in self.states:
                    self._service(st)
                if all(s.done for s in self.states):
                    break
                self._pause()
        finally:
            self._stop_all()
        failed = [
            s.child.name
            for s in self.states
            if s.gave_up or (s.done and s.last_status not in (0, None, -signal.SIGTERM))
        ]
        if failed:
            self.log(f"stopped; these did not run to the end: {', '.join(failed)}")
        return 1 if failed else 0

    def stop(self) -> None:
        """Ask :meth:`run` to stop everything and return (safe from a signal handler)."""
        self._stop.set()
        self._wake.set()

    def _stop_all(self) -> None:
        """The agents together, then the routers (each group: SIGTERM, a common deadline,
        SIGKILL for what is left)."""
        live = [s for s in self.states if s.proc is not None]
        for group in (
            [s for s in live if not s.child.wait_ready],
            [s for s in reversed(live) if s.child.wait_ready],
        ):
            self._stop_group(group)

    def _stop_group(self, group: list[ChildState]) -> None:
        deadline_s = self.policy.stop_deadline_s
        for st in group:
            assert st.proc is not None
            if st.proc.poll() is None:
                self.log(f"stopping {st.child.name} (pid {st.proc.pid})")
                st.proc.terminate()
        deadline = time.monotonic() + deadline_s
        for st in group:
            proc = st.proc
            assert proc is not None
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.log(f"{st.child.name} did not stop within {deadline_s:g} s: SIGKILL")
                proc.kill()
                proc.wait(timeout=10)
            if st.reader is not None:
                st.reader.join(timeout=2)
            if proc.stdout is not None:
                proc.stdout.close()
            status = int(proc.returncode)
            st.last_status = status
            st.done = True
            st.proc = None
            ok = status in (0, -signal.SIGTERM)
            self.log(f"{st.child.name} stopped ({'ok' if ok else f'status {status}'})")
            self._event(event="stopped", name=st.child.name, status=status)
