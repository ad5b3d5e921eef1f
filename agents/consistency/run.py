"""The consistency benchmark's controller: hosts, replicas, workload, faults, checker.

:func:`run` makes the hosts (:mod:`~agents.consistency.hosts`), starts replica 1 (it seeds
the graph) and then the others, tells them all to go, applies the fault schedule
(:mod:`~agents.consistency.faults`) while it shows progress, stops the workload, ends every
fault, waits until every replica holds the same digest, collects what they recorded and
judges it (:mod:`~agents.consistency.checker`). Whatever happens (an exception, Ctrl-C,
SIGTERM) it reaps every process and removes every namespace it made.
"""

from __future__ import annotations

import contextlib
import os
import queue
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agents.consistency import measure
from agents.consistency.checker import Arrivals, Verdict, check
from agents.consistency.faults import (
    NEEDS_NAMESPACES,
    Fault,
    FaultRecord,
    Schedule,
    parse_schedule,
)
from agents.consistency.hosts import (
    LINKS,
    Hosts,
    LoopbackHosts,
    NetnsHosts,
    Unsupported,
    netns_available,
)
from agents.consistency.procs import ROOT, ReplicaProcess, child_env, reap_orphans
from agents.consistency.recorder import read_rows
from agents.consistency.scenarios import SCENARIOS
from agents.consistency.workload import Mix, Write
from agents.heap_freeze import DEFAULT_EVERY_S
from dsr import Graph
from dsr.invariants import registers
from dsr.zenoh.sender import DEFAULT_RATE_HZ

__all__ = ["BenchConfig", "Run", "make_hosts", "run"]


@dataclass
class BenchConfig:
    """What to run. ``hosts``: ``auto`` (namespaces when root, else loopback), ``netns`` or
    ``loopback``; ``faults``: a schedule, a TOML file or a preset (:mod:`.faults`)."""

    replicas: int = 4
    mix: str = "mixed"
    rate: float = 250.0  # ops/s per replica
    duration: float = 20.0
    seed: int = 0
    api: str = "native"
    faults: str = "none"
    hosts: str = "auto"
    plant: dict[int, str] = field(default_factory=dict)  # replica -> planted bug
    settle_timeout: float = 30.0
    anti_entropy_s: float = 0.5
    graph: str = "consistency"
    run_dir: Path | None = None
    zenoh: dict[str, Any] = field(default_factory=dict)  # Zenoh config keys for every replica
    scenario: str | None = None  # one of the reference system's (then duration is a cap)
    topology: str = "mesh"  # mesh: peers connected to each other; router: clients of a router
    history: bool = True  # keep every write in the result (a long run's JSON grows by it)
    sysctl: dict[str, str] = field(default_factory=dict)  # per namespace host, e.g. TCP's
    sample_rate_hz: float = DEFAULT_RATE_HZ  # Zenoh samples per second before writes coalesce
    link: str = "tcp"  # the Zenoh link protocol between the hosts: tcp or udp
    gc_freeze_s: float = DEFAULT_EVERY_S  # each replica freezes its heap this often (0: off)

    def validate(self) -> None:
        if not 2 <= self.replicas <= 8:
            raise ValueError(f"--replicas is 2..8, got {self.replicas}")
        if not self.rate >= 0:
            raise ValueError(f"--rate is >= 0 ops/s, got {self.rate}")
        if not self.duration > 0:
            raise ValueError(f"--duration is > 0 s, got {self.duration}")
        if self.link not in LINKS:
            raise ValueError(f"--link is {' or '.join(LINKS)}, got {self.link!r}")
        if not self.sample_rate_hz > 0:
            raise ValueError(f"--sample-rate is > 0 Hz, got {self.sample_rate_hz}")
        if not self.gc_freeze_s >= 0:
            raise ValueError(f"--gc-freeze is >= 0 s (0: off), got {self.gc_freeze_s}")
        if self.api not in ("native", "pydsr"):
            raise ValueError(f"--api is native or pydsr, got {self.api!r}")
        if self.topology not in ("mesh", "router"):
            raise ValueError(f"--topology is mesh or router, got {self.topology!r}")
        if self.hosts not in ("auto", "netns", "loopback"):
            raise ValueError(f"--hosts is auto, netns or loopback, got {self.hosts!r}")
        Mix.parse(self.mix)
        if self.scenario is not None and self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; known: {', '.join(SCENARIOS)}")


@dataclass
class Run:
    """A finished run: its verdict and everything measured."""

    config: dict[str, Any]
    hosts: str
    verdict: Verdict
    faults: list[FaultRecord]
    timeline: list[dict[str, Any]]
    wire: list[dict[str, Any]]
    figures: dict[str, Any]
    history: list[list[Any]]
    t0_ns: int

    def to_json(self) -> dict[str, Any]:
        return {
            "config": self.config,
            "hosts": self.hosts,
            "consistent": self.verdict.consistent,
            "verdict": asdict(self.verdict),
            "figures": self.figures,
            "faults": [asdict(f) for f in self.faults],
            "timeline": self.timeline,
            "wire": self.wire,
            "t0_ns": self.t0_ns,
            "history": self.history,
        }


class _Controller:
    def __init__(self, cfg: BenchConfig, schedule: Schedule, hosts: Hosts, run_dir: Path) -> None:
        self.cfg = cfg
        self.hosts = hosts
        self.dir = run_dir
        self.procs: dict[int, ReplicaProcess] = {}
        self.incarnation: dict[int, int] = {}
        self.killed: set[tuple[int, int]] = set()
        self.timeline: list[dict[str, Any]] = []
        self.wire: list[dict[str, Any]] = []
        self.last: dict[int, dict[str, Any]] = {}
        self.records: list[FaultRecord] = []
        self.heals: list[tuple[str, int]] = []
        self.waiting_go: set[int] = set()
        self.router: subprocess.Popen[str] | None = None
        self._faults: dict[str, Fault] = {}
        self.t_go = 0
        self.t_end = 0
        self.t_stop = 0  # when the workload's time (or a scenario's work) was over
        self.schedule = schedule
        skews = [abs(float(f.value or 0)) for f in schedule.faults if f.kind == "skew"]
        # the documented bound: clocks within max_clock_drift; two replicas skewed by +-S
        # are 2S apart
        self.drift_s = max(60.0, 2 * max(skews, default=0.0) / 1e9 + 60.0)

    # --- replicas -----------------------------------------------------------------------------

    def _on_status(self, msg: dict[str, Any]) -> None:
        a = int(msg["agent"])
        self.last[a] = msg
        # lag: how far behind this replica is on the others' heartbeats (the median over them,
        # so that one replica cut off shows as that one lagging, not as everyone)
        behind = []
        for b, other in list(self.last.items()):  # (readers of other replicas add to it)
            if b == a or self.procs.get(b) is None or not self.procs[b].alive:
                continue
            seen = int(msg.get("beats", {}).get(str(b), 0))
            newest = int(other.get("beat", 0))
            if seen and newest:
                behind.append(max(0.0, (newest - seen) / 1e6))
        lag = float(statistics.median(behind)) if behind else 0.0
        msg["lag_ms"] = lag
        self.timeline.append(
            {
                k: msg[k]
                for k in (
                    "agent",
                    "t",
                    "written",
                    "rss_mb",
                    "bytes_out",
                    "bytes_in",
                    "sync_bytes",
                    "peers",
                )
            }
            | {"lag_ms": lag}
        )

    def start(self, agent: int, seed: bool = False) -> ReplicaProcess:
        inc = self.incarnation.get(agent, -1) + 1
        self.incarnation[agent] = inc
        cfg = {
            "agent": agent,
            "graph": self.cfg.graph,
            "incarnation": inc,
            "mode": self.hosts.mode(agent),
            "listen": self.hosts.listen(agent),
            "connect": self.hosts.connect(agent),
            "api": self.cfg.api,
            "mix": Mix.parse(self.cfg.mix).weights,
            "seed": self.cfg.seed,
            "run_dir": str(self.dir),
            "seed_world": seed,
            "join_timeout": 15.0,
            "max_clock_drift_s": self.drift_s,
            "anti_entropy_s": self.cfg.anti_entropy_s,
            "sample_rate_hz": self.cfg.sample_rate_hz,
            "gc_freeze_s": self.cfg.gc_freeze_s,
            "plant": self.cfg.plant.get(agent),
            "zenoh": self.cfg.zenoh,
        }
        p = ReplicaProcess(
            agent,
            cfg,
            lambda argv: self.hosts.wrap(agent, argv),
            self._on_status,
            self.dir / f"r{agent}.log",
        )
        self.procs[agent] = p
        return p

    def start_router(self) -> None:
        """The Zenoh router on host 0 (the wheel's own, through ``cortex router``)."""
        argv = [sys.executable, "-m", "agents.cli", "router", "--listen", self.hosts.endpoint(0)]
        with (self.dir / "router.log").open("ab") as log:
            self.router = subprocess.Popen(
                self.hosts.wrap(0, argv),
                cwd=ROOT,
                env=child_env(),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=log,
                text=True,
                start_new_session=True,
            )
        assert self.router.stdout is not None
        line = self.router.stdout.readline()
        if '"ready"' not in line:
            tail = (self.dir / "router.log").read_text(errors="replace")[-2000:]
            raise RuntimeError(f"the router did not start: {line!r}; its log ends:\n{tail}")

    def stop_router(self, sig: int = signal.SIGTERM) -> None:
        r, self.router = self.router, None
        if r is not None and r.poll() is None:
            os.killpg(r.pid, sig)
            try:
                r.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(r.pid, signal.SIGKILL)
                r.wait(timeout=10)
        if r is not None and r.stdout is not None:
            r.stdout.close()

    def go(self, agent: int) -> None:
        left = (self.t_end - time.monotonic_ns()) / 1e9
        if left > 0.05:
            self.procs[agent].send(
                {"cmd": "go", "rate": self.cfg.rate, "duration": left,
                 "scenario": self.cfg.scenario}
            )  # fmt: skip

    def poll_ready(self) -> None:
        """Send ``go`` to a restarted or late replica as soon as it is ready."""
        for agent in list(self.waiting_go):
            p = self.procs[agent]
            try:
                msg = p.replies.get_nowait()
            except queue.Empty:  # not ready yet
                if not p.alive:
                    raise RuntimeError(self._died(agent)) from None
                continue
            if msg.get("type") == "ready":
                self.waiting_go.discard(agent)
                self.heals.append((f"replica {agent} ready", int(msg["t"])))
                self.go(agent)

    def _died(self, agent: int) -> str:
        log = (self.dir / f"r{agent}.log").read_text(errors="replace")[-2000:]
        return f"replica {agent} exited (code {self.procs[agent].p.poll()}):\n{log}"

    # --- faults -------------------------------------------------------------------------------

    def apply(self, f: Fault, rec: FaultRecord, begin: bool) -> None:
        now = time.monotonic_ns()
        try:
            getattr(self, "_" + f.kind)(f, begin)
        except Unsupported as exc:
            rec.skipped = str(exc)
            return
        if begin:
            rec.start_ns = now
        else:
            rec.end_ns = now
            if f.kind not in ("kill", "late", "skew"):
                self.heals.append((f.describe(), now))

    def _partition(self, f: Fault, begin: bool) -> None:
        if begin:
            self.hosts.partition(list(map(set, f.groups)))
        else:
            self.hosts.heal()

    _split = _partition

    def _loss(self, f: Fault, begin: bool) -> None:
        for r in f.replicas:
            self.hosts.loss(r, float(f.value or 0) if begin else 0.0)

    def _bandwidth(self, f: Fault, begin: bool) -> None:
        for r in f.replicas:
            self.hosts.bandwidth(r, str(f.value) if begin else None)

    def _stop(self, f: Fault, begin: bool) -> None:
        for r in f.replicas:
            self.procs[r].signal(signal.SIGSTOP if begin else signal.SIGCONT)

    def _kill(self, f: Fault, begin: bool) -> None:
        for r in f.replicas:
            if begin:
                self.procs[r].signal(signal.SIGKILL)
                self.killed.add((r, self.incarnation[r]))
            else:  # restarted with the same agent id
                self.procs[r].reap()
                self.start(r)
                self.waiting_go.add(r)

    def _late(self, f: Fault, begin: bool) -> None:
        if begin:
            for r in f.replicas:
                self.start(r)
                self.waiting_go.add(r)

    def _router(self, f: Fault, begin: bool) -> None:
        if not self.hosts.router:
            raise Unsupported("needs --topology router")
        if begin:
            self.stop_router(signal.SIGKILL)
        else:
            self.start_router()

    def _skew(self, f: Fault, begin: bool) -> None:
        for r in f.replicas:
            self.procs[r].send({"cmd": "skew", "ns": int(f.value or 0) if begin else 0})

    # --- the run ------------------------------------------------------------------------------

    def execute(self, view: Callable[[_Controller, float], None]) -> Run:
        cfg = self.cfg
        events = self._boot()
        self.t_go = time.monotonic_ns()
        self.t_end = self.t_go + int(cfg.duration * 1e9)
        for a in list(self.procs):
            self.go(a)
        next_wire = 0.0
        while True:
            now = time.monotonic_ns()
            elapsed = (now - self.t_go) / 1e9
            while events and events[0][0] <= elapsed:
                _, _, f, rec, begin = events.pop(0)
                self.apply(f, rec, begin)
            self.poll_ready()
            for a, p in self.procs.items():
                if not p.alive and (a, self.incarnation[a]) not in self.killed:
                    raise RuntimeError(self._died(a))
            if elapsed >= next_wire:
                self.wire.append({"t": now, "bytes": self.hosts.wire_bytes()})
                next_wire = elapsed + 0.5
            view(self, self._progress(elapsed))
            if (elapsed >= cfg.duration or self._all_done()) and not events:
                self.t_stop = now
                break
            time.sleep(0.05)
        self._wind_down(events)
        return self._judge()

    def _all_done(self) -> bool:
        """A scenario's replicas all finished their operations."""
        return (
            self.cfg.scenario is not None
            and not self.waiting_go
            and all(int(self.last.get(a, {}).get("done_t", 0)) > 0 for a in self.procs)
        )

    def _progress(self, elapsed: float) -> float:
        if self.cfg.scenario is None:
            return min(1.0, elapsed / self.cfg.duration)
        sc = SCENARIOS[self.cfg.scenario]
        written = sum(int(s.get("written", 0)) for s in self.last.values())
        return min(1.0, written / (sc.ops * self.cfg.replicas))

    def _boot(self) -> list[tuple[float, int, Fault, FaultRecord, bool]]:
        """Start the replicas but the late ones (replica 1 first: it seeds the graph); the
        schedule's start and end events, in time order."""
        cfg = self.cfg
        schedule = self.schedule
        late = {r for f in schedule.faults if f.kind == "late" for r in f.replicas}
        if self.hosts.router:
            self.start_router()
        self.start(1, seed=True).expect("ready", 60)
        rest = [a for a in range(2, cfg.replicas + 1) if a not in late]
        for a in rest:
            self.start(a)
        for a in rest:
            self.procs[a].expect("ready", 60)
        events: list[tuple[float, int, Fault, FaultRecord, bool]] = []
        for i, f in enumerate(schedule.faults):
            rec = FaultRecord(f.describe(), f.kind)
            self._faults[rec.fault] = f
            if f.kind in NEEDS_NAMESPACES and not self.hosts.namespaced:
                rec.skipped = "needs network namespaces (run as root on Linux)"
            if f.kind == "router" and not self.hosts.router:
                rec.skipped = "needs --topology router"
            self.records.append(rec)
            if rec.skipped:
                continue
            events.append((f.at, 2 * i, f, rec, True))
            if f.end is not None:
                events.append((min(f.end, cfg.duration), 2 * i + 1, f, rec, False))
        events.sort(key=lambda e: (e[0], e[1]))
        return events

    def _wind_down(self, events: list[Any]) -> None:
        for _, _, f, rec, begin in events:  # faults still open: end them now
            if not begin:
                self.apply(f, rec, False)
        for p in self.procs.values():
            if p.stopped:
                p.signal(signal.SIGCONT)
        deadline = time.monotonic() + 30
        while self.waiting_go and time.monotonic() < deadline:
            self.poll_ready()
            time.sleep(0.05)
        for p in self.procs.values():
            p.ask({"cmd": "halt"}, "halted", 30)
        t_halt = time.monotonic_ns()
        self.settle_ms: float | None = None
        self.t_settled: int | None = None
        deadline = time.monotonic() + self.cfg.settle_timeout
        while time.monotonic() < deadline:
            ds = {p.ask({"cmd": "digest"}, "digest", 10)["digest"] for p in self.procs.values()}
            if len(ds) == 1:
                self.t_settled = time.monotonic_ns()
                self.settle_ms = (self.t_settled - t_halt) / 1e6
                break
            time.sleep(0.05)

    def _judge(self) -> Run:
        dumps = {a: p.ask({"cmd": "dump"}, "dump", 60) for a, p in self.procs.items()}
        for p in self.procs.values():
            p.reap()
        finals = {}
        for a, d in dumps.items():
            g = Graph(0, self.cfg.graph, max_clock_drift=self.drift_s)
            g.receive(Path(d["snapshot"]).read_bytes())
            finals[a] = registers(g)
        writes: list[tuple[int, Write]] = []
        arrivals: dict[int, Arrivals] = {}
        for a in self.procs:
            rows: list[Any] = []
            for inc in range(self.incarnation[a] + 1):
                stem = self.dir / f"r{a}.{inc}"
                writes += [(inc, Write.from_row(r)) for r in read_rows(Path(f"{stem}.hist"))]
                rows += read_rows(Path(f"{stem}.vis"))
            arrivals[a] = Arrivals(rows)
        windows = [
            (r.start_ns, r.end_ns or self.t_end)
            for r in self.records
            if r.start_ns is not None and r.kind != "skew"
        ]
        verdict = check(
            writes,
            finals,
            {a: d["digest"] for a, d in dumps.items()},
            {a: d["violations"] for a, d in dumps.items()},
            arrivals,
            self.killed,
            windows,
            self.heals,
            {a: set(d.get("collected", ())) for a, d in dumps.items()},
        )
        verdict.extra["stats"] = {a: d["stats"] for a, d in dumps.items()}
        acked = sum(1 for _, w in writes if w.ok)
        figures: dict[str, Any] = {
            "acknowledged_writes": acked,
            "ops_per_s": acked / max(1e-9, (self.t_stop - self.t_go) / 1e9),
            "settle_ms": self.settle_ms,
            "lost": verdict.counts.get("lost", 0),
            "divergent_replicas": len(verdict.divergent),
            "dangling_or_tree_violations": sum(len(v) for v in verdict.violations.values()),
            "latency_ms": verdict.latency_ms,
            "quiet_latency_ms": verdict.quiet_latency_ms,
            "heal_convergence_ms": [h["converged_ms"] for h in verdict.heals],
            "rss_mb": measure.rss_growth(self.timeline),
            "max_clock_drift_s": self.drift_s,
            # broadcasts the replicas found lost on the way (gaps in their numbers; each loss
            # starts an exchange with its publisher, so none waits for the random pick)
            "broadcasts_lost": sum(int(d["stats"].get("lost_in", 0)) for d in dumps.values()),
        }
        agents = list(self.procs)
        figures["resync"] = measure.resync(
            self.records, verdict, writes, self.timeline, agents, self.t_end
        )
        figures["restarts"] = measure.restarts(self.records, self._faults, self.heals, verdict)
        if self.cfg.scenario is not None:
            done = [int(self.last.get(a, {}).get("done_t", 0)) for a in agents]
            figures["scenario"] = measure.scenario(
                self.cfg.scenario, done, self.t_go, self.t_settled, verdict.digests
            )
        return Run(
            config={**asdict(self.cfg), "run_dir": self.cfg.run_dir and str(self.cfg.run_dir)},
            hosts="netns" if self.hosts.namespaced else "loopback",
            verdict=verdict,
            faults=self.records,
            timeline=self.timeline,
            wire=self.wire,
            figures=figures,
            history=[[inc, *w.row()] for inc, w in writes] if self.cfg.history else [],
            t0_ns=self.t_go,
        )

    def close(self) -> None:
        for p in self.procs.values():
            with contextlib.suppress(Exception):
                p.reap(timeout=3)
        with contextlib.suppress(Exception):
            self.stop_router()


@contextlib.contextmanager
def _signals_raise() -> Iterator[None]:
    """SIGTERM (and SIGHUP) raise like Ctrl-C does, so that the cleanup runs."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    old = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _shielded() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP ignored meanwhile (the cleanup runs to its end)."""
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    old = {s: signal.signal(s, signal.SIG_IGN) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def make_hosts(
    kind: str,
    n: int,
    router: bool = False,
    sysctl: dict[str, str] | None = None,
    link: str = "tcp",
) -> Hosts:
    why = netns_available()
    if kind == "netns" and why:
        raise RuntimeError(f"--hosts netns: {why}")
    if kind == "netns" or (kind == "auto" and why is None):
        return NetnsHosts(n, router, sysctl, link)
    if sysctl:
        raise RuntimeError("--sysctl sets the kernel of namespace hosts: it needs --hosts netns")
    return LoopbackHosts(n, router, link)


def run(cfg: BenchConfig, view: Callable[[Any, float], None] | None = None) -> Run:
    """Run the benchmark of ``cfg``; ``view(controller, progress)`` is called as it runs."""
    cfg.validate()
    schedule = parse_schedule(cfg.faults, cfg.replicas, cfg.duration)  # errors before any start
    own_dir = cfg.run_dir is None  # (a directory of its own goes with the run; a given one stays)
    run_dir = cfg.run_dir or Path(tempfile.mkdtemp(prefix="cortex-consistency-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    if any(run_dir.glob("r*.hist")):  # (the replicas append: an old run's writes would mix in)
        raise ValueError(f"the run directory {run_dir} holds another run's records")
    reap_orphans()
    with _signals_raise():
        hosts = make_hosts(cfg.hosts, cfg.replicas, cfg.topology == "router", cfg.sysctl, cfg.link)
        ctl = None
        try:
            ctl = _Controller(cfg, schedule, hosts, run_dir)
            return ctl.execute(view or (lambda c, p: None))
        finally:
            with _shielded():  # a second Ctrl-C must not cut the cleanup short
                if ctl is not None:
                    ctl.close()
                hosts.close()
                if own_dir:  # (the result holds what the records said)
                    shutil.rmtree(run_dir, ignore_errors=True)
