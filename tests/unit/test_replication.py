"""Named replication cases: the scenarios the invariants of DESIGN.md are about."""

from __future__ import annotations

import logging
import time
from typing import Any

import msgpack
import pytest

from dsr import ChangeEvent, EventKind, Faults, Graph, Hub, MalformedMessage, wire
from dsr.invariants import violations
from dsr.wire import VERSION
from tests.conftest import FakeClock, converge


def _pair(hub: Hub) -> tuple[Graph, Graph]:
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    return a, b


def test_writes_replicate_with_the_writer_agent_id(hub: Hub) -> None:
    a, b = _pair(hub)
    events: list[ChangeEvent] = []
    b.subscribe(events.append)
    a.insert_node("object", "cup", {"color": "red"})
    hub.run_until_quiet()
    assert b.get_node("cup").attrs["color"].agent_id == 1
    assert events and all(e.agent_id == 1 and not e.local for e in events)
    assert a.state_digest() == b.state_digest()


def test_delete_vs_concurrent_edge_insert_leaves_no_dangling_edge(hub: Hub) -> None:
    a, b = _pair(hub)
    a.insert_node("object", "table")
    a.insert_node("object", "cup")
    hub.run_until_quiet()
    hub.partition([1], [2])
    a.delete_node("cup")
    b.insert_or_assign_edge("cup", "table", "on", {"mass": 2})
    b.set_attr("cup", "color", "blue")
    converge(hub, [a, b])
    for g in (a, b):
        assert g.find_node("cup") is None
        assert g.edges() == []
        assert violations(g) == []


def test_concurrent_reparenting_of_one_frame_stays_a_tree(hub: Hub) -> None:
    a, b = _pair(hub)
    a.insert_node("root", "world")
    for n in ("p1", "p2", "cam"):
        a.insert_node("transform", n)
        a.rt.insert_or_assign("world", n, [0, 0, 0], [0, 0, 0])
    hub.run_until_quiet()
    hub.partition([1], [2])
    a.rt.insert_or_assign("p1", "cam", [1, 0, 0], [0, 0, 0])
    b.rt.insert_or_assign("p2", "cam", [2, 0, 0], [0, 0, 0])
    converge(hub, [a, b])
    parents = {a.rt.parent_of("cam"), b.rt.parent_of("cam")}
    assert len(parents) == 1 and parents <= {a.id_of("p1"), a.id_of("p2")}
    assert len(a.in_edges("cam", "RT")) == 1
    for g in (a, b):
        assert violations(g) == []


def test_concurrent_reparenting_into_a_cycle_is_cut_identically(hub: Hub) -> None:
    a, b = _pair(hub)
    a.insert_node("root", "world")
    a.insert_node("transform", "x")
    a.insert_node("transform", "y")
    a.rt.insert_or_assign("world", "x", [0, 0, 0], [0, 0, 0])
    a.rt.insert_or_assign("world", "y", [0, 0, 0], [0, 0, 0])
    hub.run_until_quiet()
    hub.partition([1], [2])
    a.rt.insert_or_assign("y", "x", [0, 0, 0], [0, 0, 0])  # x under y
    b.rt.insert_or_assign("x", "y", [0, 0, 0], [0, 0, 0])  # y under x
    converge(hub, [a, b])
    for g in (a, b):
        assert violations(g) == []
    tree = {n: a.rt.parent_of(n) for n in ("x", "y")}
    assert tree == {n: b.rt.parent_of(n) for n in ("x", "y")}
    assert None in tree.values()  # the later assignment was cut


def test_concurrent_writes_same_winner_and_causally_later_write_wins() -> None:
    hub = Hub(seed=3)
    fast, slow = FakeClock(start=10**15), FakeClock(start=10**9)  # wall clocks far apart
    drift = 30 * 86400.0  # within the bound these two replicas are configured with
    a = Graph(1, transport=hub.transport(), clock=fast, max_clock_drift=drift)
    b = Graph(2, transport=hub.transport(), clock=slow, max_clock_drift=drift)
    a.insert_node("object", "o")
    hub.run_until_quiet()
    hub.partition([1], [2])
    a.set_attr("o", "color", "red")
    b.set_attr("o", "color", "blue")
    converge(hub, [a, b])
    assert a.get_attr("o", "color") == b.get_attr("o", "color") == "red"  # larger stamp
    # b has now seen a's write: its next write is causally later and must win, although b's
    # wall clock is ~11 days behind a's
    b.set_attr("o", "color", "green")
    hub.run_until_quiet()
    assert a.get_attr("o", "color") == b.get_attr("o", "color") == "green"


def test_a_replica_that_missed_10000_updates_catches_up_by_anti_entropy_alone() -> None:
    hub = Hub(seed=1)
    a, b = _pair(hub)
    c = Graph(3, transport=hub.transport())
    ids = [a.insert_node("object", f"o{i}") for i in range(100)]
    hub.run_until_quiet()
    hub.partition([1, 2], [3])
    for i in range(10_000):
        a.set_attr(ids[i % 100], "pos_x", float(i))
    hub.run_until_quiet()  # c's copies of those deltas are lost in the partition
    hub.heal()
    assert c.state_digest() != a.state_digest()
    c.anti_entropy(peer=2)  # c asks b, which never saw the partition
    hub.run_until_quiet()
    assert c.state_digest() == a.state_digest() == b.state_digest()
    assert c.get_attr(ids[99], "pos_x") == 9999.0


def test_anti_entropy_sends_only_the_entries_that_differ_not_their_buckets() -> None:
    """After a partition, the resync carries the changed entries and 8 bytes and a bit per
    entry of the buckets that differ: the large attributes nobody changed stay home."""
    hub = Hub(seed=3)
    a, _b = _pair(hub)
    c = Graph(3, transport=hub.transport())
    ids = [a.insert_node("object", f"o{i}", {"blob": bytes(16_384)}) for i in range(300)]
    hub.run_until_quiet()
    hub.partition([1, 2], [3])
    for i in range(0, 300, 5):  # 60 nodes, one small attribute each, on both sides
        a.set_attr(ids[i], "pos_x", float(i))
        c.set_attr(ids[i + 1], "pos_y", float(i))
    hub.run_until_quiet()
    hub.heal()
    before = hub.sent_bytes
    c.anti_entropy(peer=1)
    hub.run_until_quiet()
    assert c.state_digest() == a.state_digest()
    assert a.get_attr(ids[1], "pos_y") == 0.0 and c.get_attr(ids[295], "pos_x") == 295.0
    resync = hub.sent_bytes - before
    entries = 300 * 2 + 120  # node records and blobs, and the new attributes
    assert resync < 2 * 8 * 1024 + 16 * entries + 120 * 100, resync  # no 16 KiB blob moved


def test_after_a_partition_a_summary_names_only_the_groups_written_meanwhile() -> None:
    """Replicas that agreed before a partition sum up, after it, only the node groups either
    side changed since: the summary grows with what was written, not with the graph."""
    hub = Hub(seed=4)
    a, _b = _pair(hub)
    c = Graph(3, transport=hub.transport())
    ids = [a.insert_node("object", f"o{i}", {"pos_x": 0.0, "pos_y": 0.0}) for i in range(5000)]
    hub.run_until_quiet()
    a.anti_entropy(peer=3)  # every bucket equal: an agreement on both sides
    hub.run_until_quiet()
    hub.partition([1, 2], [3])
    for i in range(0, 200, 2):  # 200 nodes of the 5,000 change, half on each side
        a.set_attr(ids[i], "pos_x", float(i))
        c.set_attr(ids[i + 1], "pos_y", float(i))
    hub.run_until_quiet()
    hub.heal()
    before = {g.agent_id: g.stats() for g in (a, c)}
    c.anti_entropy(peer=1)
    hub.run_until_quiet()
    assert c.state_digest() == a.state_digest()
    assert a.get_attr(ids[1], "pos_y") == 0.0 and c.get_attr(ids[198], "pos_x") == 198.0
    summary = sum(g.stats()["sync_bytes_summary"] - before[g.agent_id]["sync_bytes_summary"]
                  for g in (a, c))  # fmt: skip
    # 3 entries (the node record, two attributes) of each of the 200 groups, 8 bytes a hash;
    # the whole buckets would be 15,000 hashes
    assert summary < 200 * 3 * 8 * 2 + 4096, summary
    assert a.stats()["sync_scoped_buckets"] > 0 and a.stats()["sync_whole_buckets"] == 0


def _heal_exchange(offer: bool) -> tuple[int, Graph]:
    """Two replicas that agreed, a partition in which both write (the second also creates
    nodes only it has touched), a heal, and the second's digest to the first: how many
    rounds of the hub until they agree."""
    hub = Hub(seed=5)
    a, _b = _pair(hub)
    c = Graph(3, transport=hub.transport())
    ids = [a.insert_node("object", f"o{i}", {"pos_x": 0.0, "pos_y": 0.0}) for i in range(500)]
    hub.run_until_quiet()
    a.anti_entropy(peer=3)  # every bucket equal: an agreement on both sides
    hub.run_until_quiet()
    hub.partition([1, 2], [3])
    for i in range(0, 100, 2):
        a.set_attr(ids[i], "pos_x", float(i))
        c.set_attr(ids[i + 1], "pos_y", float(i))
    for i in range(20):
        c.insert_node("cube", f"c{i}", {"pos_x": float(i)})
    hub.run_until_quiet()
    hub.heal()
    c.sync.anti_entropy(1, offer=offer)
    rounds = 0
    while c.state_digest() != a.state_digest():
        assert rounds < 20, "no convergence"
        hub.pump()
        rounds += 1
    assert a.get_attr(ids[1], "pos_y") == 0.0 and c.get_attr(ids[98], "pos_x") == 98.0
    assert a.get_node("c19") is not None
    return rounds, a


def test_a_digest_offered_with_its_senders_scopes_saves_the_counter_summary() -> None:
    """A digest that names the groups its sender changed since the two last agreed (what a
    replica heard again after a silence offers) lets the summary answering it cover both
    sides' changes: each side's writes travel in the next message and no counter-summary
    follows (4 messages instead of 5), and the summaries name only those groups."""
    plain, _ = _heal_exchange(offer=False)
    rounds, a = _heal_exchange(offer=True)
    assert (plain, rounds) == (5, 4)
    assert a.stats()["sync_scoped_buckets"] > 0 and a.stats()["sync_whole_buckets"] == 0


def test_offered_scopes_are_checked_like_any_remote_input() -> None:
    reg = Graph(1).registry
    blob = bytes(8 * 256)
    body = wire.encode_digest([0] * 256, 7, {9: None, 3: [10, 11]})
    ok = wire.decode(wire.encode(wire.MsgKind.DIGEST, 5, reg, body), reg)
    assert ok.offered == {3: [10, 11], 9: None} and ok.nonce == 7
    assert wire.decode(wire.encode(wire.MsgKind.DIGEST, 5, reg, [blob, 7]), reg).offered is None
    bad: tuple[Any, ...] = (
        {},  # (not a list)
        [[3, [1]], [3, [2]]],  # a bucket twice
        [[9, [1]], [3, [2]]],  # not ascending
        [[256, [1]]],  # no such bucket
        [[3, [-1]]],  # not a node id
        [[3, "x"]],
        [[3]],
        [[3, list(range(wire.MAX_SUMMARY_HASHES + 1))]],
    )
    for offered in bad:
        with pytest.raises(MalformedMessage):
            wire.decode(wire.encode(wire.MsgKind.DIGEST, 5, reg, [blob, 7, offered]), reg)


def test_a_summary_answer_that_answers_no_summary_is_refused(
    caplog: pytest.LogCaptureFixture,
) -> None:
    hub = Hub(seed=3)
    a, _b = _pair(hub)
    a.insert_node("object", "o")
    hub.run_until_quiet()
    a.anti_entropy(peer=2)  # a asked b, so b's entries would be taken
    forged = wire.encode(wire.MsgKind.SUMMARY, 2, a.registry, [None, [7, b"\x00"], []])
    rejected = a.stats()["rejected"]
    with caplog.at_level(logging.WARNING):
        a.receive(forged)
    assert a.stats()["rejected"] == rejected + 1
    assert "an answer to no summary of ours" in caplog.text


def test_a_repeated_summary_answer_is_ignored_quietly_not_refused(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """A network that repeats messages repeats answers: the second copy of an answer to one
    of our summaries finds it answered. That is no forgery: it is dropped without a warning
    or a refusal (and the replicas converge as before)."""
    hub = Hub(seed=3)
    a, b = _pair(hub)
    hub.faults = Faults(drop=1.0)
    a.insert_node("object", "only_a")
    b.insert_node("object", "only_b")
    hub.run_until_quiet()
    hub.faults = Faults(duplicate=1.0)  # every message of the exchange arrives twice
    rejected = (a.stats()["rejected"], b.stats()["rejected"])
    with caplog.at_level(logging.WARNING):
        a.anti_entropy(peer=2)
        hub.run_until_quiet()
    assert a.state_digest() == b.state_digest() and b.has_node("only_a")
    assert (a.stats()["rejected"], b.stats()["rejected"]) == rejected
    assert "an answer to no summary of ours" not in caplog.text


def test_late_joiner_bootstraps_from_a_non_initial_replica() -> None:
    hub = Hub(seed=2)
    a, b = _pair(hub)
    a.insert_node("root", "world")
    a.insert_node("transform", "cam")
    a.rt.insert_or_assign("world", "cam", [1, 2, 3], [0, 0, 0])
    hub.run_until_quiet()
    a.close()  # the replica that created everything is gone
    joiner = Graph(3, transport=hub.transport())
    joiner.anti_entropy()
    hub.run_until_quiet()
    assert joiner.state_digest() == b.state_digest()
    assert joiner.rt.transform_point("world", [0, 0, 0], "cam").tolist() == [1, 2, 3]


def test_restarted_agent_writes_take_effect_at_once() -> None:
    hub = Hub(seed=4)
    a, b = _pair(hub)
    a.insert_node("object", "o")
    for i in range(100):
        a.set_attr("o", "pos_x", float(i))
    hub.run_until_quiet()
    a.close()
    a2 = Graph(1, transport=hub.transport())  # same agent id, empty state
    a2.anti_entropy()
    hub.run_until_quiet()
    a2.set_attr("o", "pos_x", -1.0)
    new_id = a2.insert_node("object", "p")
    hub.run_until_quiet()
    assert b.get_attr("o", "pos_x") == -1.0
    assert b.get_node("p").id == new_id and new_id not in {b.id_of("o")}


def test_remote_writes_waiting_for_their_node_are_applied_when_it_arrives() -> None:
    hub = Hub(seed=5, faults=Faults(reorder=True, max_delay=5))
    a, b = _pair(hub)
    for i in range(20):
        nid = a.insert_node("object", f"o{i}")
        a.set_attr(nid, "pos_x", float(i))
        a.insert_or_assign_edge(nid, nid, "in", {"mass": i})
    hub.run_until_quiet()
    assert b.state_digest() == a.state_digest()
    assert b.stats()["pending"] == 0


def test_concurrent_inserts_of_one_name_resolve_identically(hub: Hub) -> None:
    a, b = _pair(hub)
    hub.partition([1], [2])
    ia = a.insert_node("object", "cup")
    ib = b.insert_node("object", "cup")
    converge(hub, [a, b])
    assert a.id_of("cup") == b.id_of("cup") in {ia, ib}
    assert len(a.nodes()) == len(b.nodes()) == 1


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xff\xfe garbage",
        msgpack.packb([VERSION + 1, 0, 1, 0, []]),
        msgpack.packb({"not": "a list"}),
        msgpack.packb([VERSION, 0, 1, None, []]),  # wrong codebook
        msgpack.packb([VERSION, 9, 1, None, []]),
    ],
)
def test_malformed_messages_are_rejected_and_logged(
    payload: bytes, caplog: pytest.LogCaptureFixture
) -> None:
    g = Graph(1)
    g.insert_node("object", "o", {"pos_x": 1.0})
    before = g.state_digest()
    with caplog.at_level(logging.WARNING, logger="dsr.graph"):
        g.receive(payload)
    assert g.malformed == 1 and "refused a message" in caplog.text
    assert g.state_digest() == before


def test_a_bad_operation_rejects_the_whole_message(caplog: pytest.LogCaptureFixture) -> None:
    hub = Hub()
    a, b = _pair(hub)
    a.insert_node("object", "o")
    hub.run_until_quiet()
    before = b.state_digest()
    reg = b.registry
    oid = a.id_of("o")
    assert oid is not None
    good = [3, oid, 10**19 - 1, 1, [6, 2, b"\x00\x00\x80?", None]]
    bad_ops = [
        [3, oid, 5, 1, [6, 2, b"\x00", None]],  # float of 1 byte
        [3, -1, 5, 1, [6, 2, b"\x00\x00\x80?", None]],  # negative id
        [3, oid, 5, 1, [999, 2, b"\x00\x00\x80?", None]],  # unknown attribute code
        [2, oid, oid, "in", "yes", 5, 1],  # liveness not a bool
        [7, 1, 2],  # unknown op
        [0, 1.5, "x", "object", 1, 5, 1],  # id not an int
        [0, 5, "", "object", 1, 5, 1],  # empty name
    ]
    for bad in bad_ops:
        b.receive(msgpack.packb([VERSION, 0, 1, reg.codebook_id, [good, bad]]))
    assert b.malformed == len(bad_ops)
    assert b.state_digest() == before
    # an oversized message is refused before decoding
    import dsr.wire as wire

    big = wire.MAX_MESSAGE_BYTES
    wire.MAX_MESSAGE_BYTES = 100
    try:
        b.receive(msgpack.packb([VERSION, 0, 1, reg.codebook_id, [good] * 20]))
    finally:
        wire.MAX_MESSAGE_BYTES = big
    assert b.malformed == len(bad_ops) + 1
    assert b.state_digest() == before


def test_a_write_of_the_wrong_type_from_a_peer_is_rejected(
    caplog: pytest.LogCaptureFixture,
) -> None:
    hub = Hub()
    a, b = _pair(hub)
    a.insert_node("object", "o")
    hub.run_until_quiet()
    a.registry.attribute_types.pop("pos_x")
    a.set_attr("o", "pos_x", "text")  # a peer with a different idea of pos_x
    with caplog.at_level(logging.WARNING):
        hub.run_until_quiet()
    assert "pos_x" not in b.get_node("o").attrs
    assert b.stats()["rejected"] == 1 and "registered as FLOAT" in caplog.text


def test_events_for_remote_changes(hub: Hub) -> None:
    a, b = _pair(hub)
    kinds: list[EventKind] = []
    b.subscribe(lambda e: kinds.append(e.kind))
    n = a.insert_node("object", "o")
    m = a.insert_node("object", "p")
    a.insert_or_assign_edge(n, m, "in")
    a.delete_node(m)
    hub.run_until_quiet()
    assert kinds == [
        EventKind.UPDATE_NODE,
        EventKind.UPDATE_NODE,
        EventKind.UPDATE_EDGE,
        EventKind.DELETE_EDGE,
        EventKind.DELETE_NODE,
    ]


class _Lazy:
    """A transport that hands deltas over lazily and runs the producer when told to."""

    def __init__(self, send_timeout: float = 1.0) -> None:
        self.out: list[bytes] = []
        self.producer: Any = None
        self.send_timeout = send_timeout

    def open(self, agent_id: int, handler: Any) -> None: ...
    def publish(self, payload: bytes) -> None:
        self.out.append(payload)

    def send(self, peer: int, payload: bytes) -> None: ...
    def peers(self) -> frozenset[int]:
        return frozenset()

    def close(self) -> None: ...
    def publish_lazy(self, producer: Any) -> None:
        assert self.producer is None, "one lazy call per gathering"
        self.producer = producer

    def drain(self) -> None:
        p, self.producer = self.producer, None
        blob = p() if p is not None else None
        if blob is not None:
            self.out.append(blob)


def test_updates_gathered_while_the_transport_is_busy_leave_as_one_message() -> None:
    lazy = _Lazy()
    a = Graph(1, transport=lazy)
    a.insert_node("object", "o")
    lazy.drain()
    b = Graph(2)
    b.receive(lazy.out.pop())
    events: list[tuple[str, ...]] = []
    b.subscribe(lambda e: events.append(e.attrs), {EventKind.UPDATE_NODE_ATTR})
    with a.batch():  # one update of two attributes ...
        a.set_attr("o", "pos_x", 1.0)
        a.set_attr("o", "pos_y", 2.0)
    for i in range(5):  # ... then five updates of one
        a.set_attr("o", "pos_z", float(i))
    lazy.drain()
    assert len(lazy.out) == 1
    assert wire.decode(lazy.out[0], b.registry).kind == wire.MsgKind.DELTAS
    b.receive(lazy.out[0])
    # one event per update, as if each had been its own message
    assert events == [("pos_x", "pos_y")] + [("pos_z",)] * 5
    assert b.state_digest() == a.state_digest()
    lazy.drain()
    assert lazy.out == [lazy.out[0]], "nothing more to send"


def test_malformed_coalesced_deltas_are_rejected_whole() -> None:
    g = Graph(1)
    oid = g.insert_node("object", "o")
    before = g.state_digest()
    reg = g.registry
    good = [3, oid, 10**19 - 1, 1, [6, 2, b"\x00\x00\x80?", None]]
    for body in ([], "x", [[good], "not a body"], [[good], [[3, oid, 5, 1, [6, 2, b"", None]]]]):
        g.receive(msgpack.packb([VERSION, int(wire.MsgKind.DELTAS), 2, reg.codebook_id, body]))
    assert g.malformed == 4
    assert g.state_digest() == before


def test_a_replay_is_checked_as_a_delta_is_and_a_malformed_one_is_rejected_whole() -> None:
    """A REPLAY ([ops, last]) carries its sender's own writes again: a malformed body, or one
    bad op, rejects all of it; a write of another agent in it is refused, as in a delta."""
    g = Graph(1)
    oid = g.insert_node("object", "o")
    before = g.state_digest()
    reg = g.registry
    now = time.time_ns()
    mine = [3, oid, now, 2, [6, 2, b"\x00\x00\x80?", None]]  # agent 2's own write
    bad = [3, oid, 5, 2, [6, 2, b"", None]]

    def replay(body: Any) -> None:  # from agent 2
        g.receive(msgpack.packb([VERSION, int(wire.MsgKind.REPLAY), 2, reg.codebook_id, body]))

    for body in ([], "x", [[mine]], [[mine], 1], [[mine], True, 0], [[mine, bad], True]):
        replay(body)
    assert g.malformed == 6 and g.state_digest() == before
    theirs = [3, oid, now, 3, [6, 2, b"\x00\x00\x80?", None]]  # agent 3's, from 2
    replay([[theirs], True])
    assert g.state_digest() == before and g.stats()["rejected"] == 1
    g.receive(wire.encode_replay([], True, 2, reg))  # the mark alone: nothing to merge
    replay([[mine], False])
    assert g.get_attr("o", "pos_x") == 1.0


def test_a_writer_waits_for_a_busy_transport_then_drops_what_it_never_took(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    import threading

    import dsr.graph

    monkeypatch.setattr(dsr.graph, "MAX_QUEUED_OPS", 10)
    lazy = _Lazy(send_timeout=5.0)
    a = Graph(1, transport=lazy)
    a.insert_node("object", "o")
    lazy.drain()
    for i in range(10):
        a.set_attr("o", "pos_x", float(i))
    # the transport takes the queue a little later: the writer waits for it, nothing is lost
    threading.Timer(0.2, lazy.drain).start()
    a.set_attr("o", "pos_x", 10.0)
    assert a.dropped_out == 0
    lazy.drain()
    b = Graph(2)
    for blob in lazy.out:
        b.receive(blob)
    assert b.get_attr("o", "pos_x") == 10.0
    # a transport that takes nothing: after send_timeout the queued ops are dropped and logged
    lazy.send_timeout = 0.05
    sent = len(lazy.out)
    for i in range(10):
        a.set_attr("o", "pos_y", float(i))
    with caplog.at_level(logging.WARNING, logger="dsr.graph"):
        a.set_attr("o", "pos_y", 10.0)
    assert a.dropped_out == 11 and "dropped 11 queued ops" in caplog.text
    lazy.drain()  # the transport's stale call finds nothing to send
    assert len(lazy.out) == sent
    a.set_attr("o", "pos_y", 11.0)  # and the next write starts a new gathering
    lazy.drain()
    b.receive(lazy.out[-1])
    assert b.get_attr("o", "pos_y") == 11.0
