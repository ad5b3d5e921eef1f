"""Change events carry what changed, in the order the replica applied it, also when updates
travel coalesced; a per-update subscriber (and pydsr's signals) reads the graph as each
update left it."""

from __future__ import annotations

from typing import Any

import hypothesis.strategies as st
from hypothesis import HealthCheck, given, settings

from dsr import ChangeEvent, EventKind, Graph, Hub
from pydsr import DSRGraph, signals

NODES = ("n0", "n1")
EDGE = ("n0", "n1", "in")
ATTRS = ("pos_x", "pos_y")  # registered floats

# one update: a list of (target, attribute, value or None to delete); several = a batch
write = st.tuples(
    st.sampled_from(["n0", "n1", "edge"]),
    st.sampled_from(ATTRS),
    st.one_of(st.none(), st.integers(-1000, 1000).map(float)),
)
updates = st.lists(st.lists(write, min_size=1, max_size=3), min_size=1, max_size=40)


def _pair(hub: Hub) -> tuple[Graph, Graph]:
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    with a.batch():
        for n in NODES:
            a.insert_node("object", n)
        a.insert_or_assign_edge(*EDGE, {"pos_x": 0.0})
    hub.run_until_quiet()
    return a, b


def _apply(g: Graph, update: list[tuple[str, str, float | None]]) -> None:
    with g.batch():
        for target, name, value in update:
            if target == "edge":
                if value is None:
                    g.delete_edge_attr(*EDGE, name)
                else:
                    g.insert_or_assign_edge(*EDGE, {name: value})
            elif value is None:
                g.delete_attr(target, name)
            else:
                g.set_attr(target, name, value)


def _changes(ev: ChangeEvent, g: Graph) -> list[tuple[Any, str, Any, int]]:
    where = g.name_of(ev.node) if ev.node is not None else "edge"
    return [(where, n, a.value, a.hlc) for n, a in zip(ev.attrs, ev.values, strict=True)]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(updates)
def test_every_written_value_reaches_a_subscriber_in_order_when_updates_coalesce(
    plan: list[list[tuple[str, str, float | None]]],
) -> None:
    hub = Hub(seed=3, coalesce=True)  # each pump carries everything written since as one message
    a, b = _pair(hub)
    kinds = {EventKind.UPDATE_NODE_ATTR, EventKind.UPDATE_EDGE_ATTR}
    written: list[Any] = []
    carried: list[Any] = []
    read: list[Any] = []
    update_of: list[int] = []  # the update each written change belongs to
    a.subscribe(lambda ev: written.extend(_changes(ev, a)), kinds)
    b.subscribe(lambda ev: carried.extend(_changes(ev, b)), kinds)

    def reads(ev: ChangeEvent) -> None:  # what the graph holds when the event fires
        for where, name, _, _ in _changes(ev, b):
            if where == "edge":
                e = b.find_edge(*EDGE)
                attr = e.attrs.get(name) if e is not None else None
            else:
                attr = b.get_node(where).attrs.get(name)
            read.append(
                (
                    where,
                    name,
                    None if attr is None else attr.value,
                    None if attr is None else attr.hlc,
                )
            )

    b.subscribe(reads, kinds, per_update=True)
    for u, update in enumerate(plan):
        _apply(a, update)
        update_of.extend([u] * (len(written) - len(update_of)))
    hub.run_until_quiet()
    assert carried == written  # every value, with its stamp, in write order
    # a per-update reader finds in the graph what the event's update left (a deleted one
    # absent): the last write of that attribute up to the end of that update
    expected = []
    for i, (where, name, _, _) in enumerate(written):
        last = max(
            j
            for j in range(len(written))
            if update_of[j] <= update_of[i] and written[j][:2] == (where, name)
        )
        _, _, v, h = written[last]
        expected.append((where, name, v, h) if v is not None else (where, name, None, None))
    assert read == expected
    assert a.state_digest() == b.state_digest()


def test_events_of_appearing_elements_carry_their_attributes() -> None:
    hub = Hub(seed=4, coalesce=True)
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    seen: list[ChangeEvent] = []
    b.subscribe(seen.append, {EventKind.UPDATE_NODE, EventKind.UPDATE_EDGE})
    with a.batch():
        a.insert_node("object", "cup", {"pos_x": 1.0, "pos_y": 2.0})
        a.insert_node("object", "table")
        a.insert_or_assign_edge("table", "cup", "in", {"pos_x": 3.0})
    a.rt.insert_or_assign("table", "cup", [1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    hub.run_until_quiet()
    by = {(ev.kind, ev.node, ev.edge): ev for ev in seen}
    cup, table = b.id_of("cup"), b.id_of("table")
    assert cup is not None and table is not None
    node_ev = by[(EventKind.UPDATE_NODE, cup, None)]
    assert {n: a.value for n, a in zip(node_ev.attrs, node_ev.values, strict=True)} == {
        "pos_x": 1.0,
        "pos_y": 2.0,
    }
    assert by[(EventKind.UPDATE_EDGE, None, (table, cup, "in"))].value_of("pos_x") == 3.0
    rt_ev = by[(EventKind.UPDATE_EDGE, None, (table, cup, "RT"))]
    assert list(rt_ev.value_of("rt_translation")) == [1.0, 2.0, 3.0]


def test_a_deleted_attribute_comes_as_a_value_of_none_with_the_deletes_stamp() -> None:
    hub = Hub(seed=5)
    a, b = _pair(hub)
    a.set_attr("n0", "pos_x", 1.0)
    hub.run_until_quiet()
    seen: list[ChangeEvent] = []
    b.subscribe(seen.append, {EventKind.UPDATE_NODE_ATTR})
    a.delete_attr("n0", "pos_x")
    hub.run_until_quiet()
    (ev,) = seen
    assert ev.attrs == ("pos_x",) and ev.values[0].value is None
    assert ev.value_of("pos_x", "absent") is None and ev.value_of("pos_y", "absent") == "absent"
    assert ev.values[0].agent_id == 1 and ev.values[0].hlc > 0


def test_pydsr_handlers_read_every_value_of_a_coalesced_burst() -> None:
    hub = Hub(seed=6, coalesce=True)
    w = Graph(1, transport=hub.transport())
    w.insert_node("object", "counter")
    r = DSRGraph(0, "world", 2, transport=hub.transport(), join_timeout=0)
    hub.run_until_quiet()
    seen: list[float] = []

    def on_attr(nid: int, names: list[str]) -> None:
        node = r.get_node(nid)
        assert node is not None
        seen.append(node.attrs["pos_x"].value)

    signals.connect(r, signals.UPDATE_NODE_ATTR, on_attr)
    n = 500
    for i in range(n):
        w.set_attr("counter", "pos_x", float(i))
    hub.run_until_quiet()
    assert seen == [float(i) for i in range(n)]
