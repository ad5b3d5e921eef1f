"""Fuzzing the replication wire: messages of every kind, valid and mutated, from the network.

Every message either applies or is refused with a reason; no exception escapes the replica;
two replicas fed the same messages hold the same state. The suite runs a small budget; the
long run is::

    CORTEX_FUZZ_EXAMPLES=20000 .venv/bin/python -m pytest -q tests/property/test_wire_fuzz.py
"""

from __future__ import annotations

import os
import time
from typing import Any

import hypothesis.strategies as st
import msgpack
from hypothesis import HealthCheck, given, settings

from dsr import Graph, Hub, MalformedMessage, wire
from dsr._digest import N_BUCKETS
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N
from dsr.invariants import violations
from dsr.registry import default_registry
from tests.conftest import FakeClock

REG = default_registry()
EXAMPLES = int(os.environ.get("CORTEX_FUZZ_EXAMPLES", "150"))
NOW = time.time_ns()
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# --- the parts of a message ---------------------------------------------------------------

# few agents and ids, so that entries often name each other and apply (not only refusals)
agents = st.one_of(st.sampled_from([1, 7, 77]), st.sampled_from([0, 2, (1 << 32) - 1]))
ids = st.one_of(
    st.sampled_from([1, 100, 101, (1 << 32) | 1, (7 << 32) | 2, (77 << 32) | 5]),
    st.integers(0, (1 << 64) - 1),
)
stamps = st.one_of(
    st.integers(NOW - 10**9, NOW + 10**9),
    st.sampled_from([0, 1, NOW - 10**12, NOW + 10**12, (1 << 64) - 1]),
)
names = st.one_of(
    st.sampled_from(["root", "cube", "gripper", "camera", ""]),
    st.text(max_size=8),
    st.just("n" * 2000),
)
node_types = st.sampled_from(["root", "object", "transform", "rgbd", "spaceship", ""])
edge_types = st.sampled_from(["RT", "in", "virtual_RT", "docked_at"])
attr_names = st.one_of(
    st.integers(0, len(REG.code_names) + 3),
    st.sampled_from(["note", "rt_translation", "pos_x", "parent", "x" * 2000]),
)
raw_values = st.one_of(
    st.none(),
    st.integers(-(2**63), 2**64 - 1),
    st.text(max_size=6),
    st.binary(max_size=16),
    st.booleans(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([b"\x00\x00\xc0\x7f" * 3, b"\x00" * 12, b"\x00" * 400]),
)
quads = st.lists(
    st.tuples(attr_names, st.integers(-1, 15), raw_values, st.one_of(st.none(), stamps)),
    min_size=1,
    max_size=3,
).map(lambda qs: [x for q in qs for x in q])


def entry() -> st.SearchStrategy[list[Any]]:
    return st.one_of(
        st.tuples(st.just(KIND_N), ids, names, node_types, agents, stamps, agents).map(list),
        st.tuples(st.just(KIND_G), ids, stamps, agents).map(list),
        st.tuples(st.just(KIND_E), ids, ids, edge_types, st.booleans(), stamps, agents).map(list),
        st.tuples(st.just(KIND_A), ids, stamps, agents, quads).map(list),
        st.tuples(st.just(KIND_B), ids, ids, edge_types, stamps, agents, quads).map(list),
    )


bodies = st.lists(entry(), max_size=6)
kinds = st.sampled_from(list(wire.MsgKind))


@st.composite
def messages(draw: st.DrawFn) -> bytes:
    """A message of any kind, well-formed on the wire (its entries may still be refused)."""
    kind = draw(kinds)
    sender = draw(agents)
    if kind == wire.MsgKind.DELTA:
        body: Any = draw(bodies)
    elif kind == wire.MsgKind.DELTAS:
        body = draw(st.lists(bodies, min_size=1, max_size=3))
    elif kind == wire.MsgKind.DIGEST:
        blob = draw(
            st.one_of(
                st.just(bytes(8 * N_BUCKETS)),
                st.binary(min_size=8 * N_BUCKETS, max_size=8 * N_BUCKETS),
            )
        )
        body = [blob, draw(st.one_of(st.integers(-1, 2**64 - 1), st.none()))]
        groups = st.one_of(st.none(), st.lists(st.integers(-1, 2**64 - 1), max_size=3))
        offered = st.lists(st.tuples(st.integers(-1, N_BUCKETS), groups).map(list), max_size=4)
        if draw(st.booleans()):
            body.append(draw(offered))
    elif kind == wire.MsgKind.SYNC:
        body = [draw(bodies), None]
    elif kind == wire.MsgKind.GRAVES:
        row = st.one_of(
            st.lists(st.integers(-1, 2**64 - 1), min_size=2, max_size=4),
            st.tuples(*[st.integers(0, 2**64 - 1)] * 3, st.booleans()).map(list),
        )
        body = [draw(st.integers(-1, 2**64 - 1)), draw(st.lists(row, max_size=3))]
    elif kind == wire.MsgKind.SUMMARY:
        buckets = sorted(draw(st.sets(st.integers(0, N_BUCKETS - 1), min_size=1, max_size=4)))
        hashes = draw(st.lists(st.integers(0, 2**64 - 1), max_size=6))
        groups = st.lists(st.integers(-1, 2**64 - 1), max_size=3)
        scope = st.one_of(st.none(), st.tuples(st.booleans(), groups).map(list), groups)
        scopes = draw(st.one_of(st.none(), st.lists(scope, min_size=len(buckets),
                                                    max_size=len(buckets) + 1)))  # fmt: skip
        mark = draw(st.one_of(st.none(), st.integers(-1, 2**64 - 1)))
        ask = [draw(st.integers(0, 9)), mark, buckets, wire.pack_hashes(hashes), scopes]
        answer = [draw(st.integers(-1, 9)), draw(st.binary(max_size=2))]
        body = [
            draw(st.one_of(st.none(), st.just(ask))),
            draw(st.one_of(st.none(), st.just(answer))),
            draw(bodies),
        ]
    elif kind in (wire.MsgKind.HELLO, wire.MsgKind.HELLO_ACK):  # a nonce, or not
        body = draw(
            st.one_of(
                st.integers(0, 2**63 - 1), st.integers(-(2**63), 2**64 - 1), st.text(max_size=3)
            )
        )
    elif kind == wire.MsgKind.LEAVE:  # no body, or one
        body = draw(st.one_of(st.none(), st.integers(0, 9), st.just([])))
    else:
        body = draw(snapshot_bodies())
    return bytes(
        msgpack.packb([wire.VERSION, int(kind), sender, REG.codebook_id, body], use_bin_type=True)
    )


@st.composite
def snapshot_bodies(draw: st.DrawFn) -> list[list[Any]]:
    """The columns of a snapshot, built from drawn entries (sometimes of unequal length)."""
    g = draw(st.lists(st.tuples(ids, stamps, agents), max_size=3))
    n = draw(st.lists(st.tuples(ids, names, node_types, agents, stamps, agents), max_size=4))
    a = draw(
        st.lists(
            st.tuples(
                ids,
                attr_names,
                st.integers(0, 13),
                raw_values,
                st.one_of(st.none(), stamps),
                stamps,
                agents,
            ),
            max_size=4,
        )
    )
    e = draw(st.lists(st.tuples(ids, ids, edge_types, st.booleans(), stamps, agents), max_size=3))
    b = draw(
        st.lists(
            st.tuples(
                ids,
                ids,
                edge_types,
                attr_names,
                st.integers(0, 13),
                raw_values,
                st.one_of(st.none(), stamps),
                stamps,
                agents,
            ),
            max_size=3,
        )
    )
    cols: list[list[Any]] = []
    for rows, width in ((g, 3), (n, 6), (a, 7), (e, 6), (b, 9)):
        cols += [[r[i] for r in rows] for i in range(width)]
    if draw(st.booleans()) and cols[0]:
        cols[0] = cols[0][:-1]  # unequal columns
    return cols


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """A message with bytes flipped, cut, or inserted."""
    blob = bytearray(draw(messages()))
    for _ in range(draw(st.integers(1, 4))):
        how = draw(st.sampled_from(["flip", "cut", "insert"]))
        if not blob:
            break
        i = draw(st.integers(0, len(blob) - 1))
        if how == "flip":
            blob[i] ^= draw(st.integers(1, 255))
        elif how == "cut":
            del blob[i:]
        else:
            blob[i:i] = draw(st.binary(min_size=1, max_size=4))
    return bytes(blob)


any_message = st.one_of(messages(), mutated(), st.binary(max_size=64))


# --- the properties -------------------------------------------------------------------------


def _seeded(agent: int) -> Graph:
    hub = Hub()
    g = Graph(agent, transport=hub.transport(), clock=FakeClock(start=NOW, step=1000))
    for peer in (1, 2, 7, 77):  # live peers, so that replies may be sent
        hub.transport().open(peer, lambda _p: None)
    g.insert_node("root", "root")
    g.insert_node("transform", "gripper")
    g.rt.insert_or_assign("root", "gripper", [1, 2, 3], [0, 0, 0])
    g.anti_entropy()  # asked everyone: relayed entries are taken
    return g


@FUZZ
@given(st.binary(max_size=256) | messages() | mutated())
def test_decoding_either_gives_a_message_or_says_why(payload: bytes) -> None:
    reason = ""
    try:
        msg = wire.decode(payload, REG)
    except MalformedMessage as exc:
        reason = str(exc) or "(no reason)"
    if reason:
        assert reason != "(no reason)", "a refusal must say why"
    else:
        assert isinstance(msg, wire.Message)


@FUZZ
@given(st.lists(any_message, min_size=1, max_size=8))
def test_replicas_fed_the_same_messages_hold_the_same_state(payloads: list[bytes]) -> None:
    a, b = _seeded(10), _seeded(10)
    for p in payloads:  # no exception may escape: each applies or is refused
        a._from_network(p)
    b._many_from_network(payloads)
    assert a.state_digest() == b.state_digest()
    assert a.bucket_digest() == b.bucket_digest()
    assert violations(a) == []
    assert a.has_node("root") and a.clock.last <= a.clock.horizon()
    for n in a.nodes():
        assert n.type in a.registry.node_types
    # the replica still works and still talks
    a.set_attr("gripper", "color", "after")
    assert a.get_attr("gripper", "color") == "after"
    a.snapshot()
