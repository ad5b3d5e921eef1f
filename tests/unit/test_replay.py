"""The replay log of a replica's own recent writes: the last of each register, by age."""

from __future__ import annotations

from dsr import Graph, Hub
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N, NodeAttrOp
from dsr._replay import ReplayLog, current
from dsr.model import Attribute
from dsr.values import ValueType

S = 10**9  # 1 s in stamp units (ns)


def _op(nid: int, name: str, hlc: int, agent: int = 7) -> NodeAttrOp:
    return NodeAttrOp(KIND_A, nid, name, Attribute(float(hlc), ValueType.DOUBLE, hlc, agent, hlc))


def test_the_log_keeps_the_last_write_of_each_register_within_its_age_oldest_first() -> None:
    log = ReplayLog(10.0, 1000)
    for i in range(5):  # x written at 0, 4, 8, 12, 16 s; y at 8 s only
        log.add([_op(1, "x", 4 * i * S)] + ([_op(1, "y", 8 * S)] if i == 2 else []))
    log.add([_op(2, "z", 20 * S)])
    # the latest stamp is 20 s: y (8 s) is too old; x is there once, its last write
    assert log.since(0) == [_op(1, "x", 16 * S), _op(2, "z", 20 * S)]
    assert log.since(17 * S) == [_op(2, "z", 20 * S)] and log.since(21 * S) == []
    assert len(log) == 2


def test_the_log_drops_its_oldest_registers_past_its_size_and_keeps_none_at_age_zero() -> None:
    log = ReplayLog(10.0, 10)
    log.add([_op(n, "x", n) for n in range(11)])  # one past the size: the oldest tenth goes
    assert [op[1] for op in log.since(0)] == list(range(2, 11))
    log.add([_op(2, "x", 99)])  # written again: now the newest
    assert [op[1] for op in log.since(0)] == [*range(3, 11), 2]
    off = ReplayLog(0.0, 3)
    off.add([_op(1, "x", 1)])
    assert off.since(0) == [] and len(off) == 0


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
    ops = current(g._core, log.since(0))
    order = [KIND_N, KIND_E, KIND_A, KIND_B, KIND_G]
    kinds = [op[0] for op in ops]
    assert kinds == sorted(kinds, key=order.index)
    names = {(op[1], op[2]) for op in ops if op[0] == KIND_A}
    assert names == {(nid, "pos_y")}
    assert kinds.count(KIND_G) == 1 and kinds.count(KIND_N) == 1  # cup's record, gone's grave
