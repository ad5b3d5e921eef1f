"""Graves are collected once every member holds them alike, and never while one is away."""

from __future__ import annotations

from dsr import Graph, Hub, wire
from dsr._graves import EPOCH_NS
from dsr._ops import KIND_G, GraveOp
from dsr.testing import FakeMonotonic

AGE = 120.0


class Wall:
    """A wall clock in ns that tests move by hand (every replica reads the same one)."""

    def __init__(self) -> None:
        self.t = 1_700_000_000 * 10**9

    def __call__(self) -> int:
        return self.t

    def advance(self, s: float) -> None:
        self.t += int(s * 1e9)


def _lab(n: int) -> tuple[Hub, FakeMonotonic, Wall, list[Graph]]:
    mono, wall = FakeMonotonic(), Wall()
    hub = Hub(seed=7, clock=mono)
    graphs = [
        Graph(
            i + 1,
            transport=hub.transport(scheduled=True),
            clock=wall,
            monotonic=mono,
            grave_age=AGE,
        )
        for i in range(n)
    ]
    for g in graphs:
        g.start_anti_entropy(1.0)
    return hub, mono, wall, graphs


def _ticks(hub: Hub, mono: FakeMonotonic, wall: Wall, n: int, s: float = 1.0) -> None:
    for _ in range(n):
        mono.advance(s)
        wall.advance(s)
        for _ in range(6):  # bounded: a tick's messages and their answers
            hub.pump()


def _churn(g: Graph, n: int) -> None:
    for i in range(n):
        g.delete_node(g.insert_node("cube", f"cube_{i}", {"pos_x": float(i)}))


def test_graves_every_member_holds_alike_are_collected_on_every_replica() -> None:
    hub, mono, wall, graphs = _lab(3)
    graphs[0].insert_node("root", "world")
    _churn(graphs[1], 50)
    hub.run_until_quiet()
    assert [g.stats()["graveyard"] for g in graphs] == [50, 50, 50]
    _ticks(hub, mono, wall, 5)
    assert [g.stats()["graveyard"] for g in graphs] == [50, 50, 50]  # too young
    _ticks(hub, mono, wall, int(AGE + 2 * EPOCH_NS / 1e9) + 2)
    assert [g.stats()["graveyard"] for g in graphs] == [0, 0, 0]
    assert len({g.state_digest() for g in graphs}) == 1
    assert len({tuple(g.bucket_digest()) for g in graphs}) == 1
    assert all(g.sync.graves.graves_collected == 50 for g in graphs)


def test_a_partitioned_member_blocks_collection_until_it_has_the_graves() -> None:
    hub, mono, wall, graphs = _lab(3)
    graphs[0].insert_node("root", "world")
    ids = [graphs[0].insert_node("cube", f"c{i}") for i in range(20)]
    _ticks(hub, mono, wall, 2)  # every replica running a while: each has seen the others
    hub.partition([1, 2], [3])  # 3 still holds the cubes; it must not be forgotten
    for nid in ids:
        graphs[0].delete_node(nid)
    _ticks(hub, mono, wall, int(AGE) + 60)  # long past the age: 3 is still a member
    assert graphs[0].stats()["graveyard"] == 20 and graphs[2].stats()["graveyard"] == 0
    assert all(graphs[2].has_node(nid) for nid in ids)
    hub.heal()
    _ticks(hub, mono, wall, 30)
    assert [g.stats()["graveyard"] for g in graphs] == [0, 0, 0]
    assert not any(g.has_node(nid) for g in graphs for nid in ids)  # no cube came back
    assert len({g.state_digest() for g in graphs}) == 1


def test_a_grave_of_a_collected_epoch_is_dropped_but_still_deletes() -> None:
    hub, mono, wall, graphs = _lab(2)
    a, b = graphs
    a.insert_node("root", "world")
    _churn(a, 5)
    hub.run_until_quiet()
    _ticks(hub, mono, wall, int(AGE + 2 * EPOCH_NS / 1e9) + 2)
    assert a.stats()["graveyard"] == 0 and a.sync.graves.collected
    epoch = min(a.sync.graves.collected)
    late = wire.encode_ops([GraveOp(KIND_G, 12345, epoch * EPOCH_NS + 1, 9)], a.registry)
    a.receive(wire.encode(wire.MsgKind.SYNC, 9, a.registry, [late, None]))
    assert a.stats()["graveyard"] == 0  # dropped: its epoch is gone
    zombie = a.insert_node("cube", "zombie")  # as a replica silent for over member_ttl would
    hub.run_until_quiet()
    grave = wire.encode_ops([GraveOp(KIND_G, zombie, epoch * EPOCH_NS + 2, 9)], a.registry)
    b.receive(wire.encode(wire.MsgKind.SYNC, 9, b.registry, [grave, None]))
    assert not b.has_node("zombie") and b.stats()["graveyard"] == 0  # deleted, not kept


def _tool(hub: Hub, mono: FakeMonotonic, wall: Wall) -> Graph:
    """A replica that reads and leaves, as a `cortex` command's does: no anti-entropy ticks,
    so it never reports its graves."""
    return Graph(90, transport=hub.transport(scheduled=True), clock=wall, monotonic=mono)


def test_a_replica_that_left_cleanly_stops_counting_as_a_member_at_once() -> None:
    """A `cortex agents` run is a replica of its own: seen live, it is a member, and without
    a word on leaving it would hold collection back for ``member_ttl`` (an hour). Closing a
    graph says LEAVE: its peers stop counting it at once, and collect as before."""
    hub, mono, wall, graphs = _lab(3)
    graphs[0].insert_node("root", "world")
    tool = _tool(hub, mono, wall)
    _ticks(hub, mono, wall, 2)  # every replica has seen the tool live
    assert all(90 in g.sync.graves.members(g.sync.peers()) for g in graphs)
    assert tool.has_node("world")
    tool.close()
    _churn(graphs[1], 30)
    _ticks(hub, mono, wall, int(AGE + 2 * EPOCH_NS / 1e9) + 2)
    assert [g.stats()["graveyard"] for g in graphs] == [0, 0, 0]
    assert not any(90 in g.sync.graves.members(g.sync.peers()) for g in graphs)


def test_a_replica_gone_without_a_word_still_holds_collection_back() -> None:
    """The same tool killed (its transport gone, no LEAVE): it may come back with what it
    held, so it stays a member for ``member_ttl``, as any crashed replica does."""
    hub, mono, wall, graphs = _lab(3)
    graphs[0].insert_node("root", "world")
    tool = _tool(hub, mono, wall)
    _ticks(hub, mono, wall, 2)
    assert tool.transport is not None
    tool.transport.close()  # (as a SIGKILL leaves it)
    _churn(graphs[1], 30)
    _ticks(hub, mono, wall, int(AGE + 2 * EPOCH_NS / 1e9) + 2)
    assert [g.stats()["graveyard"] for g in graphs] == [30, 30, 30]


def test_a_replica_back_after_leaving_is_a_member_again_once_it_reports() -> None:
    """LEAVE is not for ever: the same id running again (a restart) reports its graves each
    tick and counts again, and a LEAVE in another's name while it runs is undone by its next
    report."""
    hub, mono, wall, graphs = _lab(3)
    graphs[0].insert_node("root", "world")
    _ticks(hub, mono, wall, 2)
    a = graphs[0]
    leave = wire.encode(wire.MsgKind.LEAVE, 3, a.registry, None)
    a.receive(leave)  # (forged or not: 3 is running)
    assert 3 not in a.sync.graves.members(a.sync.peers())
    _ticks(hub, mono, wall, 1)  # its next report
    assert 3 in a.sync.graves.members(a.sync.peers())
