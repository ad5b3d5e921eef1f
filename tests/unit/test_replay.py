"""The replay log of a replica's own recent writes: the last of each register, by age."""

from __future__ import annotations

from dsr import Graph, Hub
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N, NodeAttrOp
from dsr._replay import ReplayLog, current
from dsr.model import Attribute
from dsr.testing import FakeMonotonic
from dsr.values import ValueType


def _op(nid: int, name: str, hlc: int, agent: int = 7) -> NodeAttrOp:
    return NodeAttrOp(KIND_A, nid, name, Attribute(float(hlc), ValueType.DOUBLE, hlc, agent, hlc))


def test_the_log_keeps_the_last_write_of_each_register_within_its_age_oldest_first() -> None:
    clock = FakeMonotonic()
    log = ReplayLog(10.0, 1000, clock)
    for i in range(5):  # x written at 0, 4, 8, 12, 16; y at 8 only
        log.add([_op(1, "x", i)] + ([_op(1, "y", 100)] if i == 2 else []))
        clock.advance(4.0)
    # now 20: y (written at 8) is too old; x is there once, its last write
    assert log.since(0.0) == [_op(1, "x", 4)]
    assert log.since(16.0) == [_op(1, "x", 4)] and log.since(17.0) == []
    assert len(log) == 1


def test_the_log_drops_its_oldest_registers_past_its_size_and_keeps_none_at_age_zero() -> None:
    clock = FakeMonotonic()
    log = ReplayLog(10.0, 3, clock)
    log.add([_op(n, "x", n) for n in range(5)])
    log.add([_op(2, "x", 9)])  # written again: now the newest
    assert log.since(0.0) == [_op(3, "x", 3), _op(4, "x", 4), _op(2, "x", 9)]
    off = ReplayLog(0.0, 3, clock)
    off.add([_op(1, "x", 1)])
    assert off.since(-1.0) == [] and len(off) == 0


def test_a_replay_holds_only_what_the_replica_still_holds_nodes_first() -> None:
    """A write another agent wrote over, or whose node was deleted since, is not replayed
    (the newer one comes from its own writer); node records go before what hangs from them."""
    g = Graph(7, transport=Hub().transport())
    log = g.sync.replay
    g.insert_node("object", "cup", {"pos_x": 1.0})
    g.insert_node("object", "gone", {"pos_x": 1.0})
    g.set_attr("cup", "pos_y", 2.0)
    g.delete_node("gone")
    nid = g.get_node("cup").id
    over = g._core.nattrs[nid]["pos_x"]
    g._core.merge(  # another agent writes pos_x over ours (a later stamp)
        NodeAttrOp(KIND_A, nid, "pos_x", over._replace(agent_id=9, hlc=over.hlc + 10**9)),
        local=True,  # (merged as is: the admission checks are not what is tested here)
    )
    ops = current(g._core, log.since(-1e18))
    order = [KIND_N, KIND_E, KIND_A, KIND_B, KIND_G]
    kinds = [op[0] for op in ops]
    assert kinds == sorted(kinds, key=order.index)
    names = {(op[1], op[2]) for op in ops if op[0] == KIND_A}
    assert names == {(nid, "pos_y")}
    assert kinds.count(KIND_G) == 1 and kinds.count(KIND_N) == 1  # cup's record, gone's grave
