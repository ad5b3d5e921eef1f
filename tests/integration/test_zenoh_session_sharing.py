"""Replicas of one graph on one Zenoh session (as pydsr's process-wide session makes them).

A replica's broadcasts skip its own session in Zenoh, so no replica wakes up to decode and
drop its own echo; another replica on that session gets them handed over instead.
"""

from __future__ import annotations

import threading
from typing import Any

from dsr import EventKind, Graph
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import free_port, loopback_settings, wait_until
from dsr.zenoh.transport import ZenohTransport


def test_replicas_on_one_session_see_each_other_and_a_remote_one() -> None:
    port = free_port()
    shared, other = open_session(loopback_settings(port)), open_session(loopback_settings(port))
    graphs: list[Graph] = []
    try:
        a = Graph(1, "shared", transport=ZenohTransport(shared, "shared"))
        b = Graph(2, "shared", transport=ZenohTransport(shared, "shared"))
        c = Graph(3, "shared", transport=ZenohTransport(other, "shared"))
        graphs += [a, b, c]
        seen_by_b: list[Any] = []
        b.subscribe(seen_by_b.append, {EventKind.UPDATE_NODE_ATTR})
        a.insert_node("object", "from_a")
        wait_until(lambda: b.has_node("from_a") and c.has_node("from_a"), 10, "a's node")
        for i in range(50):
            a.set_attr("from_a", "pos_x", float(i))
        c.insert_node("object", "from_c")
        wait_until(
            lambda: (
                b.get_attr("from_a", "pos_x", None) == 49.0
                and a.has_node("from_c")
                and b.has_node("from_c")
            ),
            10,
            "writes everywhere",
        )
        assert {e.agent_id for e in seen_by_b} == {1}
        b.set_attr("from_c", "pos_y", 2.0)
        wait_until(
            lambda: (
                a.get_attr("from_c", "pos_y", None) == 2.0
                and c.get_attr("from_c", "pos_y", None) == 2.0
            ),
            10,
            "b's write",
        )
        wait_until(
            lambda: a.state_digest() == b.state_digest() == c.state_digest(), 10, "converged"
        )
        # closing one of the two leaves the other on the session working
        a.close()
        graphs.remove(a)
        c.set_attr("from_c", "pos_z", 3.0)
        wait_until(lambda: b.get_attr("from_c", "pos_z", None) == 3.0, 10, "after a left")
    finally:
        for g in graphs:
            g.close()
        shared.close()
        other.close()


def test_a_replicas_broadcasts_do_not_come_back_to_its_session() -> None:
    port = free_port()
    mine, other = open_session(loopback_settings(port)), open_session(loopback_settings(port))
    got: dict[str, list[str]] = {"mine": [], "other": []}
    lock = threading.Lock()

    def listener(where: str) -> Any:
        def on(sample: Any) -> None:
            if sample.payload.to_bytes():  # (empty samples are the replica's wake-ups)
                with lock:
                    got[where].append(str(sample.key_expr))

        return on

    subs = [
        mine.declare_subscriber("cortex/echo/all/*", listener("mine")),
        other.declare_subscriber("cortex/echo/all/*", listener("other")),
    ]
    t = ZenohTransport(mine, "echo", presence=False)
    g = Graph(1, "echo", transport=t)
    try:
        wait_until(lambda: len(list(mine.info.peers_zid())) >= 1, 10, "the mesh")
        node = g.insert_node("object", "o")
        for i in range(20):
            g.set_attr(node, "pos_x", float(i))
        wait_until(
            lambda: (
                len(got["other"]) >= 1 and got["other"][-1] == "cortex/echo/all/1" and not t.sending
            ),
            10,
            "the remote session",
        )
        assert got["mine"] == []
    finally:
        g.close()
        for s in subs:
            s.undeclare()
        mine.close()
        other.close()
