"""Random operations on several replicas over a faulty hub, then heal: all replicas converge
to one graph and every structural invariant holds throughout."""

from __future__ import annotations

import contextlib

import hypothesis.strategies as st
import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from dsr import DuplicateName, Faults, Graph, Hub, RTCycle, ValueType, wire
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
from dsr.invariants import violations
from dsr.model import Attribute
from dsr.testing import HubTransport

NAMES = [f"n{i}" for i in range(8)]
ATTRS = ["pos_x", "color", "level_hint", "blob", "note"]
EDGE_TYPES = ["RT", "in", "virtual_RT"]
N_REPLICAS = 3


def attr_value(name: str) -> st.SearchStrategy[object]:
    return {
        "pos_x": st.floats(-1e3, 1e3, allow_nan=False),
        "color": st.sampled_from(["red", "green", "blue"]),
        "level_hint": st.integers(-5, 5),
        "blob": st.binary(max_size=8),
        # one unregistered name written with several types: the larger stamp wins, type and all
        "note": st.one_of(
            st.integers(-5, 5),
            st.text(max_size=3),
            st.booleans(),
            st.floats(-1.0, 1.0, width=32),
            st.binary(max_size=3),
        ),
    }[name]


class Replicas(RuleBasedStateMachine):
    @initialize(
        seed=st.integers(0, 2**16),
        drop=st.sampled_from([0.0, 0.1, 0.3]),
        dup=st.sampled_from([0.0, 0.2]),
        reorder=st.booleans(),
        delay=st.integers(0, 3),
        coalesce=st.booleans(),
    )
    def setup(
        self, seed: int, drop: float, dup: float, reorder: bool, delay: int, coalesce: bool
    ) -> None:
        self.hub = Hub(
            seed,
            Faults(drop=drop, duplicate=dup, reorder=reorder, max_delay=delay),
            coalesce=coalesce,
        )
        tick = [1_000_000]

        def clock() -> int:  # a shared fake wall clock that jumps around a little
            tick[0] += 1000
            return tick[0]

        self.clock = clock
        self.graphs = [
            Graph(i + 1, transport=self.hub.transport(), clock=clock) for i in range(N_REPLICAS)
        ]
        self.graphs[0].insert_node("root", "root", {"level": 0})
        self.forger = HubTransport(self.hub)  # an outside peer: what it sends is refused
        self.forger.open(77, lambda _payload: None)
        self.forged = 0

    def _ids(self, g: Graph) -> list[int]:
        return [n.id for n in g.nodes()]

    @rule(
        r=st.integers(0, N_REPLICAS - 1),
        name=st.sampled_from(NAMES),
        typ=st.sampled_from(["object", "cube", "transform"]),
    )
    def insert_node(self, r: int, name: str, typ: str) -> None:
        with contextlib.suppress(DuplicateName):
            self.graphs[r].insert_node(typ, name)

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data(), attr=st.sampled_from(ATTRS))
    def write_attr(self, r: int, data: st.DataObject, attr: str) -> None:
        g = self.graphs[r]
        ids = self._ids(g)
        if ids:
            nid = data.draw(st.sampled_from(ids))
            g.set_attr(nid, attr, data.draw(attr_value(attr)))

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data())
    def delete_attr(self, r: int, data: st.DataObject) -> None:
        g = self.graphs[r]
        ids = self._ids(g)
        if ids:
            g.delete_attr(data.draw(st.sampled_from(ids)), data.draw(st.sampled_from(ATTRS)))

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data())
    def delete_node(self, r: int, data: st.DataObject) -> None:
        g = self.graphs[r]
        ids = [i for i in self._ids(g) if g.name_of(i) != "root"]
        if ids:
            g.delete_node(data.draw(st.sampled_from(ids)))

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data(), typ=st.sampled_from(EDGE_TYPES))
    def insert_edge(self, r: int, data: st.DataObject, typ: str) -> None:
        g = self.graphs[r]
        ids = self._ids(g)
        if len(ids) >= 2:
            a, b = data.draw(st.permutations(ids))[:2]
            with contextlib.suppress(RTCycle):  # (the only refusal: ends and types exist)
                g.insert_or_assign_edge(a, b, typ, {"rt_translation": [1.0, 2.0, 3.0]})

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data())
    def reparent(self, r: int, data: st.DataObject) -> None:
        g = self.graphs[r]
        ids = self._ids(g)
        if len(ids) >= 2:
            a, b = data.draw(st.permutations(ids))[:2]
            with contextlib.suppress(RTCycle):
                g.rt.insert_or_assign(a, b, [data.draw(st.floats(-10, 10)), 0, 0], [0, 0, 0])

    @rule(r=st.integers(0, N_REPLICAS - 1), data=st.data())
    def delete_edge(self, r: int, data: st.DataObject) -> None:
        g = self.graphs[r]
        edges = g.edges()
        if edges:
            e = data.draw(st.sampled_from(edges))
            g.delete_edge(e.origin, e.destination, e.type)

    @rule(
        r=st.integers(0, N_REPLICAS - 1),
        data=st.data(),
        what=st.sampled_from(
            ["node type", "edge type", "pose", "registered type", "rename", "root grave", "future"]
        ),
    )
    def forge(self, r: int, data: st.DataObject, what: str) -> None:
        """An outside peer sends an entry every replica must refuse, whatever it holds."""
        g = self.graphs[r]
        ids = self._ids(g)
        t = self.clock()
        other = 77 << 32 | data.draw(st.integers(1, 50))
        a = ids[0] if ids else other
        b = ids[-1] if ids else other
        forged: dict[str, Op] = {
            "node type": NodeOp(KIND_N, other, f"x{other & 63}", "spaceship", 77, t, 77),
            "edge type": EdgeOp(KIND_E, (a, b, "docked_at"), True, t, 77),
            "pose": EdgeAttrOp(
                KIND_B,
                (a, b, "RT"),
                "rt_translation",
                Attribute(np.array([np.nan, 0, 0], np.float32), ValueType.FLOAT_VEC, t, 77, t),
            ),
            "registered type": NodeAttrOp(
                KIND_A, a, "pos_x", Attribute("text", ValueType.STRING, t, 77, t)
            ),
            "rename": NodeOp(KIND_N, a, "renamed", "object", 77, t, 77),
            "root grave": GraveOp(KIND_G, g.id_of("root") or a, t, 77),
            "future": NodeAttrOp(
                KIND_A, a, "color", Attribute("late", ValueType.STRING, t + 10**15, 77, t + 10**15)
            ),
        }
        self.forger.publish(wire.encode_deltas([[forged[what]]], 77, g.registry))

    @rule(rounds=st.integers(1, 3))
    def pump(self, rounds: int) -> None:
        self.hub.pump(rounds)

    @rule(split=st.integers(1, N_REPLICAS - 1))
    def partition(self, split: int) -> None:
        ids = [g.agent_id for g in self.graphs]
        self.hub.partition(ids[:split], ids[split:])

    @rule()
    def heal_network(self) -> None:
        self.hub.heal()

    @precondition(lambda self: hasattr(self, "graphs"))
    @rule(r=st.integers(0, N_REPLICAS - 1))
    def anti_entropy(self, r: int) -> None:
        self.graphs[r].anti_entropy()

    @invariant()
    def sound(self) -> None:
        if hasattr(self, "graphs"):
            for g in self.graphs:
                assert violations(g) == [], (g.agent_id, violations(g))

    def teardown(self) -> None:
        if not hasattr(self, "graphs"):
            return
        self.hub.heal()
        self.hub.faults = Faults()
        self.hub.run_until_quiet()
        for _ in range(6):
            digests = {g.state_digest() for g in self.graphs}
            buckets = {tuple(g.bucket_digest()) for g in self.graphs}
            if len(digests) == 1 and len(buckets) == 1:
                break
            for g in self.graphs:
                g.anti_entropy()
                self.hub.run_until_quiet()
        assert len({g.state_digest() for g in self.graphs}) == 1
        assert len({tuple(g.bucket_digest()) for g in self.graphs}) == 1
        for g in self.graphs:
            assert violations(g) == []
            assert g.stats()["pending"] == 0
            assert g.has_node("root")
            assert all(n.type in g.registry.node_types for n in g.nodes())
            assert all(e.type in g.registry.edge_types for e in g.edges())
            assert all(not isinstance(n.attrs.get("pos_x"), str) for n in g.nodes())


Replicas.TestCase.settings = settings(
    max_examples=200,
    stateful_step_count=80,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestConvergence = Replicas.TestCase
