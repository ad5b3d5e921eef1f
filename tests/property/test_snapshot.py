"""A joiner's columnar snapshot: bulk loading it gives exactly the state that merging its
entries one by one gives, for graphs with tombstones, shadowed names and cut RT cycles."""

from __future__ import annotations

import msgpack
import pytest

from dsr import Graph
from dsr._snapshot import ops_from_columns
from dsr.invariants import violations
from dsr.wire import decode
from tests.property.test_random_workload import run_workload


def _same(a: Graph, b: Graph) -> None:
    assert a.state_digest() == b.state_digest()
    assert a.bucket_digest() == b.bucket_digest()
    assert a._core.rt.tree == b._core.rt.tree
    assert a._core.rt.broken == b._core.rt.broken
    assert violations(b) == []


@pytest.mark.parametrize("seed", [4, 5])
def test_bulk_load_equals_sequential_merge(seed: int) -> None:
    source = run_workload(seed, 1500, n_replicas=3)[1]
    assert source.stats()["graveyard"] > 0
    blob = source.snapshot()
    bulk = Graph(50)
    bulk.receive(blob)
    _same(source, bulk)
    seq = Graph(51)
    msg = decode(blob, seq.registry)
    assert msg.columns is not None
    seq._core.horizon = seq.clock.horizon()
    for op in ops_from_columns(msg.columns):
        seq._core.merge(op)
    _same(source, seq)


def test_snapshot_into_a_non_empty_replica_merges() -> None:
    a = Graph(1)
    a.insert_node("root", "root")
    a.insert_node("object", "a_only")
    b = Graph(2)
    b.insert_node("object", "b_only")
    b.receive(a.snapshot())
    assert {n.name for n in b.nodes()} == {"root", "a_only", "b_only"}


def test_joiner_gets_a_snapshot_and_keeps_pose_history() -> None:
    from dsr import Hub

    hub = Hub()
    a = Graph(1, transport=hub.transport())
    a.insert_node("root", "root")
    a.insert_node("transform", "cam")
    a.rt.insert_or_assign("root", "cam", [1, 2, 3], [0, 0, 0])
    hub.run_until_quiet()
    j = Graph(2, transport=hub.transport())
    j.anti_entropy(peer=1)
    hub.run_until_quiet()
    assert j.state_digest() == a.state_digest()
    assert len(j.rt.history("root", "cam")) == 1
    j.rt.insert_or_assign("root", "cam", [4, 5, 6], [0, 0, 0])
    hub.run_until_quiet()
    assert a.rt.transform_point("root", [0, 0, 0], "cam").tolist() == [4, 5, 6]


@pytest.mark.parametrize(("column", "bad"), [(3, [-1]), (4, [""]), (19, ["yes"]), (27, [b"\x00"])])
def test_malformed_snapshots_are_rejected(column: int, bad: list[object]) -> None:
    a = Graph(1)
    a.insert_node("root", "root")
    a.insert_node("transform", "cam")
    a.rt.insert_or_assign("root", "cam", [1, 2, 3], [0, 0, 0])
    top = msgpack.unpackb(a.snapshot())
    top[4][column] = bad * len(top[4][column])
    j = Graph(2)
    j.receive(msgpack.packb(top))
    assert j.malformed == 1 and len(j) == 0
