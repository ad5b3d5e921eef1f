"""One replica of the consistency benchmark: an agent process of its own.

Run by the benchmark as ``python -m agents.consistency.replica CONFIG_JSON`` (inside the
replica's network namespace when there is one). It opens a Zenoh session on the endpoints it
is given, joins the graph (or seeds it), and then obeys one JSON command per line on stdin:

``go`` start the workload (``rate`` ops/s for ``duration`` s) · ``skew`` shift this
replica's wall clock by ``ns`` · ``halt`` stop writing · ``digest`` answer the canonical
digest · ``dump`` write the replica's snapshot and answer its checks · ``exit``.

It answers on stdout, one JSON object per line, and every ``status_s`` prints its status.
Everything the checker needs is written to files of the run directory as it happens (so a
``kill -9`` loses at most the last flush): ``r{agent}.{incarnation}.hist``, the writes it
issued (:class:`~agents.consistency.workload.Write` rows), and ``.vis``, when each remote
register value arrived here (:mod:`~agents.consistency.probe`; what a join's snapshot brought
arrives at join time).
"""

from __future__ import annotations

import json
import logging
import os
import resource
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.consistency.bugs import plant
from agents.consistency.probe import record_arrivals
from agents.consistency.recorder import Recorder
from agents.consistency.scenarios import SCENARIOS, Scenario
from agents.consistency.workload import Api, Mix, PydsrApi, Workload, Write, seed_world
from agents.heap_freeze import HeapFreezer
from dsr import ChangeEvent, EventKind, Graph
from dsr.invariants import registers, violations
from dsr.world import save_world
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["main"]

_ATTR_EVENTS = (EventKind.UPDATE_NODE_ATTR, EventKind.UPDATE_NODE)


class Replica:
    """The replica process: graph, workload, recorder, heartbeat and status."""

    def __init__(self, cfg: dict[str, Any]) -> None:
        self.cfg = cfg
        self.agent = int(cfg["agent"])
        self.skew_ns = 0
        if cfg.get("plant"):
            plant(cfg["plant"])
        stem = Path(cfg["run_dir"]) / f"r{self.agent}.{cfg['incarnation']}"
        self.rec = Recorder(stem)
        record_arrivals(self.rec.arrivals)
        settings = ZenohSettings(
            mode=cfg.get("mode", "peer"),
            listen=tuple(cfg["listen"]),
            connect=tuple(cfg["connect"]),
            rendezvous=None,
            extra=cfg.get("zenoh", {}),
        )
        self.session = open_session(settings)
        self.transport = ZenohTransport(
            self.session, cfg["graph"], sample_rate_hz=float(cfg["sample_rate_hz"])
        )
        self.lock = threading.Lock()  # stdout
        self.beats: dict[int, int] = {}  # agent -> the newest beat value seen here
        self.workload: Workload | None = None
        self.written = self.failed = 0
        self._count = threading.Lock()
        self.done_t = 0  # when the workload ended
        self.works: list[Workload] = []  # every workload thread's (fed by the events)
        self._work: threading.Thread | None = None
        self._halt = threading.Event()
        drift = float(cfg.get("max_clock_drift_s", 60.0))
        t0 = time.monotonic_ns()
        self.pg: Any = None
        self.freezer: HeapFreezer | None = None
        if cfg.get("api") == "pydsr":
            self.pg = self._pydsr(drift)
            self.graph = self.pg.graph
        else:
            self.graph = Graph(
                self.agent,
                cfg["graph"],
                transport=self.transport,
                clock=self._wall,
                max_clock_drift=drift,
            )
            if cfg.get("seed_world"):
                seed_world(self.graph)
            else:
                self.graph.join(timeout=float(cfg.get("join_timeout", 10.0)))
            self.graph.start_anti_entropy(float(cfg.get("anti_entropy_s", 0.5)))
        self.graph.subscribe(self._on_event, per_update=False)
        self.t_ready = time.monotonic_ns()
        self.join_ms = (self.t_ready - t0) / 1e6
        if cfg.get("gc_freeze_s"):  # (as agents do: agents.heap_freeze)
            self.freezer = HeapFreezer(float(cfg["gc_freeze_s"])).start()
        # what the snapshot brought: arrived at join time
        self.rec.arrivals.extend(
            [self.t_ready, list(k), s[0], s[1]] for k, s in registers(self.graph).items()
        )
        api: Api = PydsrApi(self.pg) if self.pg is not None else Api(self.graph)
        self.workload = Workload(
            api,
            Mix(cfg["mix"]),
            int(cfg["seed"]),
            int(cfg["incarnation"]),
        )
        self.works = [self.workload]

    def _pydsr(self, drift: float) -> Any:
        """A pydsr graph, as a ported CORTEX agent opens one: the seeder from a world file."""
        import pydsr

        world = ""
        if self.cfg.get("seed_world"):
            local = Graph(self.agent, self.cfg["graph"])
            seed_world(local)
            path = Path(self.cfg["run_dir"]) / "world.json"
            save_world(local, path)
            world = str(path)
        return pydsr.DSRGraph(
            0,
            self.cfg["graph"],
            self.agent,
            world,
            transport=self.transport,
            join_timeout=float(self.cfg.get("join_timeout", 10.0)),
            clock=self._wall,
            max_clock_drift=drift,
        )

    def _wall(self) -> int:
        return time.time_ns() + self.skew_ns

    # --- events -------------------------------------------------------------------------------

    def _on_event(self, ev: ChangeEvent) -> None:
        """Heartbeats (for the lag) and the workload's targets; arrivals are the probe's."""
        k = ev.kind
        works = self.works
        if k in _ATTR_EVENTS:
            nid = ev.node
            if not ev.local:
                for name, a in zip(ev.attrs, ev.values, strict=True):
                    if name == "beat":
                        self.beats[a.agent_id] = a.value
            if k is EventKind.UPDATE_NODE and nid is not None:
                for w in works:
                    w.node_seen(nid, ev.node_type)
        elif k is EventKind.UPDATE_EDGE:
            key = ev.edge
            assert key is not None
            for w in works:
                w.edge_seen(key[0], key[1])
        elif k is EventKind.DELETE_NODE:
            if ev.node is not None:
                for w in works:
                    w.node_gone(ev.node)
        elif k is EventKind.DELETE_EDGE:
            key = ev.edge
            assert key is not None
            for w in works:
                w.edge_gone(key[0], key[1])

    # --- the workload -------------------------------------------------------------------------

    def _run(self, rate: float, duration: float, beat_s: float, scenario: str | None) -> None:
        try:
            if scenario is None:
                assert self.workload is not None
                self._loop(self.workload, rate, duration, beat_s)
            else:
                self._scenario(SCENARIOS[scenario], duration, beat_s)
            self.done_t = time.monotonic_ns()
        except BaseException:  # noqa: BLE001 - the run is void: say why, end the process
            traceback.print_exc()
            sys.stderr.flush()
            os._exit(3)

    def _scenario(self, sc: Scenario, duration: float, beat_s: float) -> None:
        """``sc.ops`` operations flat out on ``sc.threads`` threads (thread 0 also beats)."""
        assert self.workload is not None
        per = sc.ops // sc.threads
        works = self.works = [self.workload] + [
            Workload(self.workload.api, self.workload.mix, int(self.cfg["seed"]),
                     int(self.cfg["incarnation"]), stream=t)
            for t in range(1, sc.threads)
        ]  # fmt: skip
        threads = [
            threading.Thread(target=self._loop, args=(w, 0.0, duration, beat_s if t == 0 else 0.0,
                             per, sc.op), name=f"workload-{t}", daemon=True)
            for t, w in enumerate(works)
        ]  # fmt: skip
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def _loop(
        self,
        w: Workload,
        rate: float,
        duration: float,
        beat_s: float,
        ops: int | None = None,
        pattern: Callable[[int], str | None] | None = None,
    ) -> None:
        """Operations at ``rate`` per second (0: flat out) for ``duration`` s or ``ops``
        operations, a heartbeat every ``beat_s`` s (0: none)."""
        period = 1e9 / rate if rate > 0 else 0.0
        start = time.monotonic_ns()
        end = start + int(duration * 1e9)
        next_beat = start
        i = 0
        while not self._halt.is_set():
            now = time.monotonic_ns()
            if now >= end or (ops is not None and i >= ops):
                break
            if beat_s and now >= next_beat:
                self._record(w.beat())
                next_beat = now + int(beat_s * 1e9)
            if period:
                due = start + int(i * period)
                if due > now:
                    time.sleep(min((due - now) / 1e9, 0.01))
                    continue
                if now - due > 1e9:  # more than a second behind: skip, do not burst
                    i += int((now - due) / period)
            op = pattern(i) if pattern is not None else None
            i += 1
            self._record(w.step(op))

    def _record(self, w: Write) -> None:
        self.rec.writes.append(w.row())
        with self._count:
            if w.ok:
                self.written += 1
            else:
                self.failed += 1

    # --- output -------------------------------------------------------------------------------

    def say(self, obj: dict[str, Any]) -> None:
        line = json.dumps(obj)
        with self.lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def status(self) -> dict[str, Any]:
        return {
            "type": "status",
            "agent": self.agent,
            "t": time.monotonic_ns(),
            "written": self.written,
            "failed": self.failed,
            "beat": self._own_beat(),
            "beats": {str(a): v for a, v in self.beats.items()},
            "rss_mb": _rss_mb(),
            "bytes_out": self.transport.bytes_out,
            "bytes_in": self.transport.bytes_in,
            "sync_bytes": dict(self.graph.sync.bytes_sent),
            "peers": sorted(self.transport.peers()),
            "done_t": self.done_t,
        }

    def _own_beat(self) -> int:
        a = self.graph.get_node(self.workload.me).attrs.get("beat") if self.workload else None
        return int(a.value) if a is not None and a.value is not None else 0

    def _status_loop(self, every: float, stop: threading.Event) -> None:
        while not stop.wait(every):
            self.say(self.status())

    def serve(self) -> None:
        stop = threading.Event()
        threading.Thread(
            target=self._status_loop,
            args=(float(self.cfg.get("status_s", 0.25)), stop),
            daemon=True,
        ).start()
        self.say({"type": "ready", "agent": self.agent, "join_ms": self.join_ms, "t": self.t_ready})
        for line in sys.stdin:
            cmd = json.loads(line)
            if self.command(cmd):
                break
        stop.set()

    def command(self, cmd: dict[str, Any]) -> bool:
        """Obey one command; True: exit."""
        c = cmd.get("cmd")
        if c == "go":
            self._halt.clear()
            self.done_t = 0
            self._work = threading.Thread(
                target=self._run,
                args=(
                    float(cmd["rate"]),
                    float(cmd["duration"]),
                    float(cmd.get("beat_s", 0.1)),
                    cmd.get("scenario"),
                ),
                name="workload",
                daemon=True,
            )
            self._work.start()
        elif c == "skew":
            self.skew_ns = int(cmd["ns"])
        elif c == "halt":
            self._halt.set()
            if self._work is not None:
                self._work.join()
            self.rec.flush()
            self.say({"type": "halted", "agent": self.agent})
        elif c == "digest":
            self.say(
                {
                    "type": "digest",
                    "agent": self.agent,
                    "digest": self.graph.state_digest(),
                    "t": time.monotonic_ns(),
                }
            )
        elif c == "dump":
            path = Path(self.cfg["run_dir"]) / f"r{self.agent}.snap"
            path.write_bytes(self.graph.snapshot())
            self.rec.flush()
            self.say(
                {
                    "type": "dump",
                    "agent": self.agent,
                    "digest": self.graph.state_digest(),
                    "violations": violations(self.graph),
                    "stats": self.graph.stats(),
                    "collected": sorted(self.graph.sync.graves.collected),
                    "snapshot": str(path),
                }
            )
        elif c == "exit":
            return True
        return False

    def close(self) -> None:
        if self.freezer is not None:
            self.freezer.close()
        self._halt.set()
        if self._work is not None:
            self._work.join(timeout=5)
        if self.pg is not None:
            self.pg.close()
        self.graph.close()
        self.rec.close()
        self.session.close()


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e6


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m agents.consistency.replica CONFIG_JSON", file=sys.stderr)
        return 2
    if os.environ.get("CORTEX_DEBUG_SYNC"):  # anti-entropy message by message, in its log
        logging.basicConfig(format="%(created).3f %(name)s: %(message)s")
        logging.getLogger("dsr.graph").setLevel(logging.DEBUG)
    r = Replica(json.loads(args[0]))
    try:
        r.serve()
    finally:
        r.close()
    os._exit(0)  # Zenoh's threads must not hold the exit (the files are closed)


if __name__ == "__main__":
    sys.exit(main())
