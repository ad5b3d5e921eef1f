"""``cortex replay FILE.mcap``: a recording played into a live graph, at its recorded pace.

The player is a replica of the target graph (a new name by default: ``<recorded>_replay``;
never a graph that is live, so a replay never mixes into a running robot's memory). It starts
from the recorded graph at ``--from`` (the keyframe before it, then the messages after), and
then hands itself each recorded replication message when its time comes (recorded log times,
scaled by ``--speed``), checked as the recording's replica checked it: the replica's wall clock
is the recorded instant it has reached (:class:`dsr.recording.RecordedClock`).

What the player holds goes to the other replicas of the graph the way any replica's entries
do that the others lack: by anti-entropy. A replica that joins (a viewer, ``cortex graph
watch``) gets the graph as it stands from the player's snapshot; after each batch the player
offers its digest to the graph, and each replica asks for the entries it lacks, which come with
their recorded stamps and authors. So the replayed graph ends with the recorded graph's digest,
and every entry is checked by every receiver as any relayed entry is. The player declares a
liveliness token (joiners find it) but no agent node: it is no agent of the recorded graph.

The player takes no writes: its clock is the recorded instant, so a write made now into the
replayed graph is stamped past its horizon and refused there (the writer keeps it). On the
recorded clock it stays faithful: what the recording's replica refused as stale, it refuses,
and its graves ripen as they did then.

It exits once played (after a linger for the live peers to catch up), or with ``hold`` keeps
serving the graph until Ctrl-C / SIGTERM. A recording damaged or cut short is played up to
the damage, with a warning, and ends there cleanly.
"""

from __future__ import annotations

import random
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from agents.inspect import linger
from dsr import Graph
from dsr.recording import RecordedClock, Recording, feed
from dsr.zenoh.keys import check_graph_name
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = ["BATCH_MAX", "OFFER_S", "PROGRESS_S", "replay", "replay_name"]

# the digest is offered at most this often while messages are due (a replica lags the player
# by about this plus a round trip), and once whenever the player waits for the next message
OFFER_S = 0.02
PROGRESS_S = 5.0
BATCH_MAX = 2000  # messages handed at once when the player is behind (a faster --speed)
SUFFIX = "_replay"


def replay_name(recorded: str) -> str:
    """The graph a recording of ``recorded`` plays into by default."""
    return recorded[: 64 - len(SUFFIX)] + SUFFIX


def replay(
    cfg: dict[str, Any],
    path: Path,
    *,
    timeout: float,
    into: str | None = None,
    speed: float = 1.0,
    t_from: float | None = None,
    t_to: float | None = None,
    hold: bool = False,
    stop: threading.Event | None = None,
    on_ready: Callable[[Graph], None] | None = None,
) -> dict[str, Any]:
    """Play the recording at ``path`` into graph ``into`` (default :func:`replay_name`) from
    ``t_from`` to ``t_to`` (seconds from the recording's start; default: all of it) at
    ``speed`` times the recorded pace. ``on_ready(graph)`` is called once the player holds the
    graph at ``t_from`` and serves it. Returns the figures of the replay."""
    if not speed > 0 or speed == float("inf"):
        raise ValueError(f"--speed must be a finite number > 0, got {speed}")
    done = stop or threading.Event()
    with Recording(path) as rec:
        span = (rec.end_ns - rec.start_ns) / 1e9
        a, b = _window(t_from, t_to, span)
        target = check_graph_name(into or replay_name(rec.graph or "world"))
        settings = ZenohSettings.from_mapping(cfg.get("zenoh", {}))
        session = open_session(settings)
        try:
            transport = ZenohTransport(session, target, presence=True)
            live = transport.discover_peers(timeout)
            if live:
                raise SystemExit(
                    f"cortex replay: graph {target!r} is live ({len(live)} replicas): a replay "
                    "goes into a graph nobody runs; choose another with --graph"
                )
            clock = RecordedClock()
            g = Graph(
                cfg["agent"].get("id") or random.randrange(2**31, 2**32),
                target,
                transport=transport,
                clock=clock,
                max_attr_bytes=int(float(cfg["max_attr_mb"]) * (1 << 20)),
                max_clock_drift=rec.max_clock_drift_s,
            )
            try:
                return _play(rec, g, clock, a, b, speed, done, hold, on_ready, target)
            finally:
                g.close()
        finally:
            session.close()


def _window(t_from: float | None, t_to: float | None, span: float) -> tuple[float, float]:
    a = 0.0 if t_from is None else t_from
    b = span if t_to is None else t_to
    for flag, v in (("--from", a), ("--to", b)):
        if not 0 <= v <= span:
            raise ValueError(f"{flag} {v} is outside the recording (0 to {span:.3f} s)")
    if b < a:
        raise ValueError(f"--to {b} is before --from {a}")
    return a, b


def _play(
    rec: Recording,
    g: Graph,
    clock: RecordedClock,
    a: float,
    b: float,
    speed: float,
    done: threading.Event,
    hold: bool,
    on_ready: Callable[[Graph], None] | None,
    target: str,
) -> dict[str, Any]:
    t0 = rec.start_ns + round(a * 1e9)
    t1 = rec.start_ns + round(b * 1e9)
    rec.replica(t0, g, clock)
    g.start_anti_entropy(1.0)
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: done.set())
    print(
        f"cortex replay: playing {rec.path} (graph {rec.graph!r}, {a:.3f} to {b:.3f} s) into "
        f"graph {target!r} at x{speed:g}",
        file=sys.stderr,
        flush=True,
    )
    if on_ready is not None:
        on_ready(g)
    mono0 = time.monotonic()
    played = _timed(rec.messages(t0, t1), g, clock, t0, mono0, speed, done, (a, b))
    stopped = done.is_set()
    clock.t = max(clock.t, t1) if not stopped and rec.damaged is None else clock.t
    g.anti_entropy()
    if rec.damaged:
        print(f"cortex replay: {rec.path}: {rec.damaged}; stopped there", file=sys.stderr)
    reached = (clock.t - rec.start_ns) / 1e9
    out = {
        "file": str(rec.path),
        "graph": rec.graph,
        "into": target,
        "from_s": a,
        "to_s": b,
        "reached_s": reached,
        "messages": played,
        "seconds": time.monotonic() - mono0,
        "speed": speed,
        "digest": g.state_digest(),
        "damaged": rec.damaged,
        "stopped": stopped,
    }
    print(
        f"cortex replay: {played:,} messages in {out['seconds']:.1f} s, up to {reached:.3f} s; "
        f"graph {target!r} digest {out['digest'][:12]}",
        file=sys.stderr,
        flush=True,
    )
    if hold and not stopped:
        print(f"cortex replay: holding graph {target!r} (Ctrl-C to end)", file=sys.stderr)
        done.wait()
    elif g.transport is not None and g.transport.peers():
        linger(g)
    else:
        print(
            f"cortex replay: no other replica holds graph {target!r}: it ends with the player "
            "(--hold keeps serving it)",
            file=sys.stderr,
        )
    return out


def _timed(
    items: Iterator[tuple[int, bytes]],
    g: Graph,
    clock: RecordedClock,
    t0: int,
    mono0: float,
    speed: float,
    done: threading.Event,
    window: tuple[float, float],
) -> int:
    """Hand ``g`` each item when its recorded time comes (scaled by ``speed``); the digest
    offered at most every OFFER_S while messages are due, and before each wait."""
    n = 0
    dirty = False
    last_offer = next_progress = mono0
    nxt = next(items, None)
    while nxt is not None and not done.is_set():
        now = time.monotonic()
        due = mono0 + (nxt[0] - t0) / 1e9 / speed
        if due > now:
            if dirty:
                g.anti_entropy()
                last_offer, dirty = now, False
            if done.wait(min(due - now, PROGRESS_S)):
                break
            now = time.monotonic()
        batch: list[tuple[int, bytes]] = []
        while nxt is not None and len(batch) < BATCH_MAX:
            if mono0 + (nxt[0] - t0) / 1e9 / speed > now:
                break
            batch.append(nxt)
            nxt = next(items, None)
        n += feed(g, clock, batch)
        dirty = dirty or bool(batch)
        if dirty and now - last_offer >= OFFER_S:
            g.anti_entropy()
            last_offer, dirty = now, False
        if now >= next_progress + PROGRESS_S:
            next_progress = now
            at = (clock.t - t0) / 1e9 + window[0]
            print(f"  {at:.1f} of {window[1]:.1f} s, {n:,} messages", file=sys.stderr, flush=True)
    return n
