"""Terminal inspection of a live graph (``cortex graph ...``, ``cortex agents``).

Each command opens a short-lived replica that joins the live graph from any peer, with no agent
node. A command that only reads declares no liveliness token, so inspecting never changes who is
alive; one that writes holds a token while it lives, so that the anti-entropy it offers before
it exits is answered.
"""

from __future__ import annotations

import json
import random
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from agents.treeview import render_tree
from dsr import ChangeEvent, Graph
from dsr.world import dump_world, load_world
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["agents_table", "agreed", "inspector", "linger", "print_agents", "settle"]


@contextmanager
def inspector(
    cfg: dict[str, Any],
    timeout: float,
    join: bool = True,
    read_only: bool = False,
    wrap: Callable[[ZenohTransport], Any] | None = None,
    token: bool | None = None,
) -> Iterator[Graph]:
    """A replica for one command (no agent node). ``read_only``: it will not write, so it
    joins without making itself reachable (no HELLO) and, unless ``token``, holds no
    liveliness token, so inspecting never changes who is alive. A replica that writes (or
    records) holds one: anti-entropy answers live peers only, and what its deltas did not
    bring to a peer comes by anti-entropy (:func:`linger`). ``wrap``: what the replica's
    transport goes through (a recorder's tap)."""
    settings = ZenohSettings.from_mapping(cfg.get("zenoh", {}))
    session = open_session(settings)
    aid = cfg["agent"].get("id") or random.randrange(2**31, 2**32)
    transport = ZenohTransport(
        session, cfg["graph"], presence=not read_only if token is None else token
    )
    g = Graph(
        aid,
        cfg["graph"],
        transport=wrap(transport) if wrap is not None else transport,
        max_attr_bytes=int(float(cfg["max_attr_mb"]) * (1 << 20)),
        max_clock_drift=float(cfg["max_clock_drift_s"]),
    )
    try:
        if join:
            g.join(timeout=timeout, reach=not read_only)
        yield g
    finally:
        g.close()
        session.close()


def settle(g: Graph, timeout: float) -> None:
    """Wait, up to ``timeout`` s, until every agent the graph lists is seen alive. A replica
    that has just joined has heard the token of the peer it joined from, and the others'
    only once its links to them are up (Zenoh meshes the peers behind the first one); an
    agent that died is taken off the graph by the others within a grace of a second's
    fraction, so this rarely waits for nothing."""
    deadline = time.monotonic() + timeout
    while g.transport is not None and time.monotonic() < deadline:
        listed = {n.get("agent_id") for n in g.nodes("agent")}
        if listed <= set(g.transport.peers()):
            return
        time.sleep(0.02)


def linger(g: Graph, timeout: float = 2.0) -> None:
    """Wait until every live peer holds what this short-lived replica holds (bounded by
    ``timeout``), offering its digest again while one does not (what a peer lacks of the
    entries it did not write comes by anti-entropy)."""
    caps = g.caps
    deadline = time.monotonic() + timeout
    seen: set[int] = set()
    digest = g.state_digest()
    while caps is not None and caps.snapshots is not None and time.monotonic() < deadline:
        peers = caps.transport.peers()
        if peers and seen >= peers:
            return
        for p in peers - seen:
            blob = caps.snapshots.fetch_snapshot(p, 1.0)
            if blob is not None:
                other = Graph(0)
                other.receive(blob)
                if other.state_digest() == digest:
                    seen.add(p)
        if seen < peers:
            g.anti_entropy()
        time.sleep(0.02)


def agents_table(g: Graph, digests: bool = False) -> list[dict[str, Any]]:
    """The agents the graph lists, whether each is alive, and with ``digests`` the state
    digest of each live agent's own replica (None: it did not answer in time)."""
    live = set(g.transport.peers()) if g.transport is not None else set()
    rows = []
    for n in g.nodes("agent"):
        aid = n.get("agent_id")
        row = {
            "agent_id": aid,
            "name": n.get("agent_name"),
            "host": n.get("agent_host"),
            "pid": n.get("agent_pid"),
            "start_time_ns": n.get("agent_start_time"),
            "node": n.name,
            "alive": aid in live,
        }
        if digests:
            row["digest"] = _replica_digest(g, aid) if aid in live else None
        rows.append(row)
    return sorted(rows, key=lambda r: (r["agent_id"] is None, r["agent_id"]))


def _replica_digest(g: Graph, agent_id: int, timeout: float = 2.0) -> str | None:
    caps = g.caps
    blob = caps.snapshots.fetch_snapshot(agent_id, timeout) if caps and caps.snapshots else None
    if blob is None:
        return None
    replica = Graph(0)
    replica.receive(blob)
    return replica.state_digest()


def agreed(rows: list[dict[str, Any]]) -> bool:
    """Whether every live agent of an :func:`agents_table` (with digests) answered with the
    same replica digest."""
    seen = {r.get("digest") for r in rows if r["alive"]}
    return len(seen) == 1 and None not in seen


def print_agents(rows: list[dict[str, Any]], as_json: bool, digests: bool = False) -> None:
    """Print an :func:`agents_table`; with ``digests`` also whether the replicas agree."""
    if as_json:
        print(json.dumps(rows, indent=2))
        return
    if not rows:
        print("no agents")
    for r in rows:
        d = f"  {(r['digest'] or 'no answer')[:12]}" if digests and r["alive"] else ""
        print(
            f"{r['agent_id']:>10}  {r['name'] or '?':<20} {r['host'] or '?':<16} "
            f"pid {r['pid']}  {'alive' if r['alive'] else 'gone'}{d}"
        )
    if digests:
        live = sum(r["alive"] for r in rows)
        same = agreed(rows)
        print(f"every live replica ({live}) holds the same graph" if same else "replicas differ")


def print_graph(g: Graph, as_json: bool, attrs: bool) -> None:
    if as_json:
        print(json.dumps(dump_world(g), indent=2))
    else:
        print(render_tree(g, attrs=attrs))


def event_record(g: Graph, ev: ChangeEvent) -> dict[str, Any]:
    rec: dict[str, Any] = {"kind": ev.kind.value, "agent_id": ev.agent_id}
    if ev.node is not None:
        rec["node"] = ev.node
        rec["name"] = g.name_of(ev.node)
    if ev.edge is not None:
        rec["edge"] = list(ev.edge)
    if ev.attrs:
        rec["attrs"] = list(ev.attrs)
    return rec


def watch(g: Graph, as_json: bool, max_events: int | None, seconds: float | None) -> int:
    done = threading.Event()
    count = [0]

    def on_event(ev: ChangeEvent) -> None:
        if done.is_set():
            return
        rec = event_record(g, ev)
        if as_json:
            print(json.dumps(rec), flush=True)
        else:
            what = rec.get("name") or rec.get("node") or rec.get("edge")
            extra = f" {rec['attrs']}" if "attrs" in rec else ""
            print(f"{rec['kind']:<18} {what}{extra}  (agent {ev.agent_id})", flush=True)
        count[0] += 1
        if max_events is not None and count[0] >= max_events:
            done.set()

    g.subscribe(on_event)
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: done.set())
    done.wait(seconds)
    return 0


def set_attr(g: Graph, node: str, attr: str, raw: str) -> None:
    try:
        value: Any = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    ref: int | str = int(node) if node.isdigit() else node
    g.set_attr(ref, attr, value)


def load(g: Graph, path: str, register: bool) -> int:
    n = load_world(g, path, register_types=register)
    print(f"loaded {n} nodes into graph {g.name!r}", file=sys.stderr)
    return n
