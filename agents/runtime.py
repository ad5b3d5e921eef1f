"""The agent runtime: lifecycle, the step loop, graceful stop, rejoin after a restart.

Construction touches no network. ``start()`` holds a CPU latency request if
``cpu_latency_us`` asks for one (see :mod:`agents.cpu_latency`), opens Zenoh, joins the graph
(bootstrapping from any live replica; waiting ``join_timeout`` for one), starts anti-entropy
and presence, freezes the heap every ``gc_freeze_s`` (see :mod:`agents.heap_freeze`), then
calls ``on_start()``. ``run()`` calls ``step()`` at ``rate_hz`` until
``stop()`` (SIGINT and SIGTERM stop it when run from the main thread). ``stop()`` is
idempotent: it removes this agent's node, flushes and closes. A restart with the same
``agent.id`` rejoins and its new writes win at once (the hybrid clock moves past everything the
snapshot holds).
"""

from __future__ import annotations

import json
import logging
import random
import signal
import sys
import threading
import time
from typing import Any, ClassVar

from agents.cpu_latency import CpuLatencyRequest, request_cpu_latency
from agents.heap_freeze import HeapFreezer
from agents.params import NoParams, parse_params
from dsr import Graph, JoinTimeout
from dsr.presence import Presence
from dsr.world import load_world, packaged_worlds
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["Agent"]

log = logging.getLogger("agents.runtime")


class Agent:
    """Base class of every agent; subclasses override ``on_start``, ``step``, ``on_stop``."""

    kind: ClassVar[str] = "agent"
    default_rate_hz: ClassVar[float] = 10.0
    Params: ClassVar[type[Any]] = NoParams
    """The frozen dataclass of this kind's ``params.*`` (:mod:`agents.params`)."""
    params: Any

    def __init__(self, config: dict[str, Any], *, session: Any = None) -> None:
        self.config = config
        self.params = parse_params(self.Params, config.get("params") or {}, self.kind)
        aid = config["agent"].get("id")
        self.agent_id: int = aid if aid is not None else random.randrange(1000, 2**31)
        self.name: str = config["agent"].get("name") or self.kind
        self.rate_hz = float(config.get("rate_hz") or self.default_rate_hz)
        self.graph_name: str = config["graph"]
        self.zenoh = ZenohSettings.from_mapping(config.get("zenoh", {}))  # env already layered
        self._session = session
        self._owns_session = session is None
        self.graph: Graph | None = None
        self.presence: Presence | None = None
        self._stop = threading.Event()
        self._stopped = False
        self._gave_up_waiting = False
        self._lock = threading.Lock()
        self.steps = 0
        self.cpu_latency: CpuLatencyRequest | None = None
        self.heap_freezer: HeapFreezer | None = None

    # --- hooks ----------------------------------------------------------------------------

    def on_start(self) -> None:
        """Called once the graph is joined."""

    def step(self) -> None:
        """Called at ``rate_hz``; must not block on I/O it does not own."""

    def on_stop(self) -> None:
        """Called once, before this agent leaves the graph."""

    # --- lifecycle --------------------------------------------------------------------------

    @property
    def g(self) -> Graph:
        if self.graph is None:
            raise RuntimeError(f"agent {self.name!r} is not started")
        return self.graph

    def start(self) -> None:
        cfg = self.config
        if cfg.get("cpu_latency_us") is not None and self.cpu_latency is None:
            self.cpu_latency = request_cpu_latency(cfg["cpu_latency_us"])
        if self._session is None:
            self._session = open_session(self.zenoh)
        transport = ZenohTransport(
            self._session,
            self.graph_name,
            max_message_bytes=int(float(cfg["max_message_mb"]) * (1 << 20)),
            sample_rate_hz=float(cfg["sample_rate_hz"]),
        )
        self.graph = Graph(
            self.agent_id,
            self.graph_name,
            transport=transport,
            max_attr_bytes=int(float(cfg["max_attr_mb"]) * (1 << 20)),
            max_clock_drift=float(cfg["max_clock_drift_s"]),
            history_s=float(cfg["pose_history_s"]),
        )
        try:
            peer = self._join(float(cfg["join_timeout"]), cfg["alone"] == "wait")
            log.info(
                "%s joined graph %r from agent %d (%d nodes)",
                self.name,
                self.graph_name,
                peer,
                len(self.graph),
            )
        except JoinTimeout:
            if cfg["alone"] != "create":
                self.stop()
                raise
            seed = cfg.get("seed_world") or ""
            if seed:
                path = packaged_worlds().get(seed) or seed
                load_world(self.graph, path, register_types=True)
                log.info("%s seeded graph %r from %s", self.name, self.graph_name, path)
            else:
                log.info("%s starts graph %r: nobody else is there", self.name, self.graph_name)
        self.graph.start_anti_entropy(float(cfg["anti_entropy_s"]))
        self.presence = Presence(self.graph, self.name, grace=float(cfg["presence_grace_s"]))
        self.presence.start()
        if cfg.get("gc_freeze_s") and self.heap_freezer is None:
            self.heap_freezer = HeapFreezer(float(cfg["gc_freeze_s"])).start()
        self.on_start()

    def _join(self, timeout: float, wait: bool) -> int:
        """Join the graph; with ``wait``, ask again every ``timeout`` s until a replica
        answers or the agent is told to stop (then JoinTimeout)."""
        g = self.g
        asked = 0
        while True:
            try:
                return g.join(timeout=timeout)
            except JoinTimeout:
                if wait and self._stop.is_set():
                    self._gave_up_waiting = True
                if not wait or self._stop.is_set():
                    raise
                asked += 1
                if asked == 1 or asked % 10 == 0:
                    log.warning(
                        "%s: no replica of graph %r yet; waiting (alone = 'wait')",
                        self.name,
                        self.graph_name,
                    )

    def run(self, ready_line: bool = False) -> int:
        """Start, step until stopped, stop. Returns a process exit code."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self._stop.set())
        try:
            self.start()
        except JoinTimeout as exc:
            if self._gave_up_waiting:  # told to stop while it waited for a replica
                return 0
            print(f"cortex: {exc}", file=sys.stderr)
            return 3
        if ready_line:
            print(
                json.dumps(
                    {
                        "event": "ready",
                        "agent": self.name,
                        "agent_id": self.agent_id,
                        "graph": self.graph_name,
                    }
                ),
                flush=True,
            )
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        try:
            while not self._stop.is_set():
                try:
                    self.step()
                except Exception:
                    log.exception("%s: step failed", self.name)
                self.steps += 1
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:  # running late: do not try to catch up in a burst
                    next_t = time.monotonic()
                    delay = 0.0
                self._stop.wait(max(0.0, delay))
        finally:
            self.stop()
        return 0

    def request_stop(self) -> None:
        self._stop.set()

    def stop(self) -> None:
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        self._stop.set()
        try:
            if self.graph is not None:
                try:
                    self.on_stop()
                finally:
                    if self.presence is not None:
                        self.presence.leave()
                    self.graph.close()
        finally:
            if self._owns_session and self._session is not None:
                self._session.close()
                self._session = None
            if self.cpu_latency is not None:
                self.cpu_latency.close()
                self.cpu_latency = None
            if self.heap_freezer is not None:
                self.heap_freezer.close()
                self.heap_freezer = None
