"""What a replica refuses, from a forging peer or an honest one: each test is one way the
replicas broke before (stamps, types, unchecked remote entries, memory, logs, amplification)."""

from __future__ import annotations

import logging
import time
from typing import Any

import msgpack
import numpy as np
import pytest

from dsr import DSRError, Graph, Hub, MalformedMessage, ValueType, wire
from dsr._ops import (
    KIND_A,
    KIND_B,
    KIND_E,
    KIND_G,
    KIND_N,
    EdgeAttrOp,
    EdgeOp,
    GraveOp,
    NodeAttrOp,
    NodeOp,
    Op,
)
from dsr.clock import MAX_STAMP, ClockError, HybridClock
from dsr.invariants import violations
from dsr.model import Attribute
from dsr.registry import default_registry
from dsr.testing import HubTransport
from tests.conftest import FakeClock, converge

REG = default_registry()
YEAR_NS = 365 * 86400 * 10**9


class Forger:
    """An outside peer on the hub: it publishes and sends whatever it is told to."""

    def __init__(self, hub: Hub, agent: int = 66) -> None:
        self.agent = agent
        self.t = HubTransport(hub)
        self.t.open(agent, lambda _payload: None)

    def delta(self, ops: list[Op], sender: int | None = None) -> None:
        self.t.publish(wire.encode_deltas([ops], self.agent if sender is None else sender, REG))

    def sync(self, ops: list[Op], to: int, sender: int | None = None) -> None:
        body = [wire.encode_ops(ops, REG), None]
        self.t.send(to, wire.encode(wire.MsgKind.SYNC, sender or self.agent, REG, body))

    def raw(self, payload: bytes) -> None:
        self.t.publish(payload)


def attr(value: Any, vtype: ValueType, hlc: int, agent: int = 66) -> Attribute:
    return Attribute(value, vtype, hlc, agent, hlc)


def now() -> int:
    return time.time_ns()


@pytest.fixture
def lab() -> tuple[Hub, Graph, Graph, Forger]:
    hub = Hub(seed=5)
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    a.insert_node("root", "root")
    a.insert_node("transform", "gripper")
    a.insert_node("rgbd", "camera")
    a.rt.insert_or_assign("root", "gripper", [0, 0, 500], [0, 0, 0])
    a.rt.insert_or_assign("gripper", "camera", [0, 50, 0], [0, 0, 0])
    hub.run_until_quiet()
    return hub, a, b, Forger(hub)


# --- 1. stamps ------------------------------------------------------------------------------


def test_a_stamp_at_the_end_of_the_range_is_refused_and_writes_go_on(lab: Any) -> None:
    hub, a, b, bad = lab
    gid = a.id_of("gripper")
    bad.delta([NodeAttrOp(KIND_A, gid, "color", attr("evil", ValueType.STRING, (1 << 64) - 1))])
    hub.run_until_quiet()
    for g in (a, b):
        assert "color" not in g.get_node("gripper").attrs
        assert g.clock.last < now() + 10**9
        assert g.stats()["rejected"] == 1
    a.set_attr("gripper", "color", "orange")  # encodes and replicates as before
    hub.run_until_quiet()
    assert b.get_attr("gripper", "color") == "orange"
    late = Graph(3, transport=hub.transport())
    late.anti_entropy(peer=1)
    hub.run_until_quiet()
    assert late.state_digest() == a.state_digest()


def test_a_stamp_ten_years_ahead_does_not_move_any_clock(lab: Any) -> None:
    hub, a, b, bad = lab
    gid = a.id_of("gripper")
    future = attr("future", ValueType.STRING, now() + 10 * YEAR_NS)
    bad.delta([NodeAttrOp(KIND_A, gid, "color", future)])
    hub.run_until_quiet()
    assert all(g.clock.last < now() + 10**9 for g in (a, b))
    assert "color" not in b.get_node("gripper").attrs


def test_the_drift_bound_on_both_sides(caplog: pytest.LogCaptureFixture) -> None:
    hub = Hub()
    base = 10**18
    ahead = FakeClock(start=base + 59 * 10**9, step=1000)
    behind = FakeClock(start=base, step=1000)
    a = Graph(1, transport=hub.transport(), clock=ahead)
    b = Graph(2, transport=hub.transport(), clock=behind)
    a.insert_node("object", "o")
    hub.run_until_quiet()
    assert b.has_node("o")  # 59 s ahead: within the 60 s bound
    ahead.t += 2 * 10**9  # now 61 s ahead
    a.set_attr("o", "color", "red")
    with caplog.at_level(logging.WARNING):
        hub.run_until_quiet()
    assert "color" not in b.get_node("o").attrs
    assert "from agent 1" in caplog.text and "clock drift" in caplog.text
    assert b.clock.last < a.clock.last - 10**9  # b's clock did not follow the refused stamp
    behind.t += 5 * 10**9  # b's clock catches up: anti-entropy brings the write
    converge(hub, [a, b])
    assert b.get_attr("o", "color") == "red"


def test_the_clock_never_issues_a_stamp_past_the_wire() -> None:
    c = HybridClock(1, lambda: MAX_STAMP + 1)
    with pytest.raises(ClockError):
        c.now()
    c = HybridClock(1, lambda: 10**18)
    assert not c.observe((1 << 64) - 1) and c.last == 0
    assert c.observe(10**18 + 10**9) and c.last == 10**18 + 10**9
    with pytest.raises(DSRError):
        HybridClock(1, max_drift=0)


def test_a_snapshot_with_future_stamps_loads_without_them() -> None:
    a = Graph(1, clock=FakeClock(start=now() + YEAR_NS))
    a.insert_node("root", "root")
    a.insert_node("object", "far")
    b = Graph(2)
    b.receive(a.snapshot())
    assert len(b) == 0 and b.clock.last < now() + 10**9
    assert b.stats()["rejected"] == 2


# --- 2. one rule for types ------------------------------------------------------------------


def test_one_name_written_with_two_types_converges_type_and_all() -> None:
    hub = Hub()
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    a.insert_node("root", "root")
    hub.run_until_quiet()
    hub.partition([1], [2])
    a.set_attr("root", "note", 5)
    b.set_attr("root", "note", "five")  # later stamp
    converge(hub, [a, b])
    assert a.get_attr("root", "note") == b.get_attr("root", "note") == "five"
    assert a.get_node("root").attrs["note"].type is ValueType.STRING
    assert a.stats()["rejected"] == b.stats()["rejected"] == 0
    joiner = Graph(3, transport=hub.transport())
    joiner.anti_entropy(peer=2)
    hub.run_until_quiet()
    assert joiner.state_digest() == a.state_digest()
    a.set_attr("root", "note", 6)  # a later int wins again, everywhere
    hub.run_until_quiet()
    assert b.get_attr("root", "note") == joiner.get_attr("root", "note") == 6


def test_a_registered_attribute_of_another_type_is_refused_on_every_path(lab: Any) -> None:
    hub, a, b, bad = lab
    gid = a.id_of("gripper")
    wrong = NodeAttrOp(KIND_A, gid, "pos_x", attr("text", ValueType.STRING, now()))
    bad.delta([wrong])
    bad.sync([wrong], to=2)
    hub.run_until_quiet()
    assert "pos_x" not in b.get_node("gripper").attrs
    cols = wire.decode(a.snapshot(), REG).columns
    assert cols is not None
    c = Graph(3)
    c._core.horizon = c.clock.horizon()
    c._core.merge(wrong)
    assert "pos_x" not in c._core.nattrs.get(gid, {})


# --- 3. the same validation for remote entries --------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("rt_translation", [np.nan, 0.0, 0.0]),
        ("rt_translation", [np.inf, 0.0, 0.0]),
        ("rt_translation", [1.0]),
        ("rt_rotation_euler_xyz", [0.1] * 100),
    ],
)
def test_bad_poses_from_a_peer_are_refused(lab: Any, name: str, value: list[float]) -> None:
    hub, a, b, bad = lab
    key = (a.id_of("root"), a.id_of("gripper"), "RT")
    arr = np.array(value, dtype=np.float32)
    bad.delta([EdgeAttrOp(KIND_B, key, name, attr(arr, ValueType.FLOAT_VEC, now()))])
    hub.run_until_quiet()
    for g in (a, b):
        assert np.isfinite(g.rt.world_pose("camera")).all()
        assert violations(g) == [] and g.stats()["rejected"] == 1
    with pytest.raises(DSRError, match="3 finite"):
        a.insert_or_assign_edge("root", "gripper", "RT", {name: value})


def test_unknown_types_and_rewritten_records_are_refused(lab: Any) -> None:
    hub, a, b, bad = lab
    t = now()
    gid, root = a.id_of("gripper"), a.id_of("root")
    bad.delta(
        [
            NodeOp(KIND_N, 66 << 32 | 1, "ship", "spaceship", 66, t, 66),
            EdgeOp(KIND_E, (root, gid, "docked_at"), True, t, 66),
            NodeOp(KIND_N, gid, "renamed", "transform", 66, t + 1, 66),  # reuses the gripper's id
            NodeOp(
                KIND_N, 66 << 32 | 2, "imposter", "object", 1, t, 66
            ),  # creator is not the writer
        ]
    )
    hub.run_until_quiet()
    for g in (a, b):
        assert g.name_of(gid) == "gripper" and not g.has_node("ship")
        assert not g.has_node("imposter") and g.edges("docked_at") == []
        assert g.stats()["rejected"] == 4


def test_of_two_records_under_one_id_the_first_claim_wins_everywhere() -> None:
    hub = Hub()
    a = Graph(1, transport=hub.transport())
    b = Graph(2, transport=hub.transport())
    hub.partition([1], [2])
    a.insert_node("root", "root", id=100)  # two agents seed one world file
    b.insert_node("root", "root", id=100)
    converge(hub, [a, b])
    rec = a._core.nodes[100]
    assert rec == b._core.nodes[100] and rec.creator == 1  # a's stamp is the smaller
    assert a.stats()["rejected"] >= 1  # b's later claim is refused where a's is known


def test_a_forged_old_record_cannot_take_a_name(lab: Any) -> None:
    hub, a, b, bad = lab
    gid = a.id_of("gripper")
    forged = NodeOp(KIND_N, 66 << 32 | 7, "gripper", "transform", 66, 1, 66)
    bad.delta([forged])  # a delta is a fresh write: stamp 1 is far too old
    bad.sync([forged], to=1)  # anti-entropy entries nobody asked for
    bad.sync([forged], to=2, sender=1)  # ... also under another agent's id
    hub.run_until_quiet()
    for g in (a, b):
        assert g.id_of("gripper") == gid and g.rt.parent_of("camera") == gid
        assert g.stats()["rejected"] >= 1


def test_the_root_cannot_be_deleted(lab: Any) -> None:
    hub, a, b, bad = lab
    root = a.id_of("root")
    with pytest.raises(DSRError, match="root"):
        a.delete_node("root")
    bad.delta([GraveOp(KIND_G, root, now(), 66)])
    hub.run_until_quiet()
    assert a.has_node("root") and b.has_node("root")
    # a grave that reaches a replica before the root does is undone by the root's record
    c = Graph(3)
    c._core.horizon = c.clock.horizon()
    c._core.merge(GraveOp(KIND_G, root, now(), 66))
    c.receive(a.snapshot())
    assert c.has_node("root") and c.bucket_digest() == a.bucket_digest()


def test_refusals_are_logged_once_per_sender_and_reason_with_names_cut(
    lab: Any,
    caplog: pytest.LogCaptureFixture,
) -> None:
    hub, _a, b, bad = lab
    t = now()
    long_type = "x" * 1000
    with caplog.at_level(logging.WARNING):
        for i in range(50):
            bad.delta([NodeOp(KIND_N, 66 << 32 | (100 + i), f"n{i}", long_type, 66, t + i, 66)])
        hub.run_until_quiet()
    lines = [r for r in caplog.records if "node type" in r.getMessage()]
    assert len(lines) == 2  # one per replica
    assert all(len(r.getMessage()) < 300 for r in caplog.records)
    assert b.stats()["rejected"] == 50


# --- 4. bytes ---------------------------------------------------------------------------------


def test_attributes_over_the_size_bound_are_refused_with_a_pointer_to_streams(lab: Any) -> None:
    hub, a, b, bad = lab
    with pytest.raises(DSRError, match="stream"):
        a.set_attr("gripper", "blob", b"\0" * ((1 << 20) + 1))
    small = Graph(9, max_attr_bytes=1000)
    small.insert_node("object", "o")
    with pytest.raises(DSRError, match="1000"):
        small.set_attr("o", "s", "y" * 1001)
    bad.delta(
        [
            NodeAttrOp(
                KIND_A, a.id_of("gripper"), "blob", attr(b"\0" * (2 << 20), ValueType.BYTES, now())
            )
        ]
    )
    hub.run_until_quiet()
    assert "blob" not in b.get_node("gripper").attrs


def test_the_pending_buffer_is_bounded_in_bytes() -> None:
    hub = Hub()
    g = Graph(1, transport=hub.transport(), max_pending_bytes=3 << 20)
    bad = Forger(hub)
    for i in range(8):  # 0.9 MB each, for nodes that never arrive
        bad.delta(
            [
                NodeAttrOp(
                    KIND_A,
                    66 << 32 | (500 + i),
                    "blob",
                    attr(b"\0" * 900_000, ValueType.BYTES, now()),
                )
            ]
        )
    hub.run_until_quiet()
    s = g.stats()
    assert g._core.pending_bytes <= 3 << 20 and s["pending"] <= 3
    assert s["pending_evicted"] >= 5


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\x91" * 100_000 + b"\x00", "nested too deeply"),
        (b"\xc1", "no detail|unpack|Unpack"),
        (
            msgpack.packb(
                [1, 0, 1, REG.codebook_id, [[KIND_N, 1, "n" * 10**6, "object", 1, 1, 1]]]
            ),
            "at most 1024",
        ),
    ],
)
def test_every_decoder_refusal_says_why(payload: bytes, reason: str) -> None:
    with pytest.raises(MalformedMessage, match=reason) as exc:
        wire.decode(payload, REG)
    assert 0 < len(str(exc.value)) < 400


def test_a_huge_name_is_not_copied_into_the_log(caplog: pytest.LogCaptureFixture) -> None:
    g = Graph(1)
    msg = msgpack.packb([1, 0, 1, REG.codebook_id, [[KIND_N, 1, "n" * 10**6, "object", 1, 1, 1]]])
    with caplog.at_level(logging.WARNING):
        g.receive(msg)
        g.receive(msg)
    assert g.malformed == 2 and len(caplog.text) < 1000


# --- 7. amplification ------------------------------------------------------------------------


def test_no_reply_to_a_digest_from_a_spoofed_or_dead_sender(lab: Any) -> None:
    hub, a, b, bad = lab
    zero = wire.encode(wire.MsgKind.DIGEST, 99, REG, wire.encode_digest([0] * 256, 0))
    sent = hub.delivered
    bad.raw(zero)  # agent 99 does not exist
    hub.run_until_quiet()
    assert hub.delivered - sent == 2  # the forged digest reached a and b; nothing went back
    assert a.stats()["replies_refused"] == 1 and b.stats()["replies_refused"] == 1
    for sender in range(1000, 1100):  # digests that differ everywhere, from forged senders
        bad.raw(wire.encode(wire.MsgKind.DIGEST, sender, REG, wire.encode_digest([1] * 256, 0)))
    hub.run_until_quiet()
    assert a.stats()["replies_refused"] == 101
    assert not set(a.sync.asked) & set(range(1000, 1100))  # and they leave nothing behind


def test_replies_to_one_peer_stay_within_its_byte_budget() -> None:
    hub = Hub()
    a = Graph(1, transport=hub.transport(), reply_bytes_per_s=1.0, reply_burst_bytes=1)
    a.insert_node("root", "root")
    for i in range(200):
        a.insert_node("object", f"o{i}", {"color": "x" * 100})
    bad = Forger(hub)
    zero = wire.encode(wire.MsgKind.DIGEST, 66, REG, wire.encode_digest([0] * 256, 0))
    for _ in range(20):
        bad.raw(zero)
    hub.run_until_quiet()
    assert a.stats()["replies_refused"] == 19  # one snapshot, then the budget is spent


def test_snapshots_for_joiners_stay_within_a_shared_byte_budget() -> None:
    g = Graph(1, reply_bytes_per_s=1.0, reply_burst_bytes=1)
    g.insert_node("root", "root")
    served = [g.sync.serve_snapshot() for _ in range(10)]
    assert served[0] is not None and served[1:] == [None] * 9
