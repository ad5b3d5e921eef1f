"""Seeded long random workloads on 5 replicas over a lossy, reordering, partitioning hub.

The Hypothesis machine explores short histories and shrinks failures; these runs cover long
ones (thousands of operations, hundreds of nodes) on fixed seeds.
"""

from __future__ import annotations

import random

import pytest

from dsr import DuplicateName, Faults, Graph, Hub, RTCycle, _reconcile, wire
from dsr.invariants import violations
from tests.conftest import converge


def run_workload(seed: int, n_ops: int, n_replicas: int = 5, settle: bool = True) -> list[Graph]:
    """``settle``: heal, clear the faults and run anti-entropy until every digest is equal."""
    graphs, hub = _workload(seed, n_ops, n_replicas)
    if settle:
        converge(hub, graphs)
    return graphs


def _workload(seed: int, n_ops: int, n_replicas: int) -> tuple[list[Graph], Hub]:
    rng = random.Random(seed)
    # odd seeds coalesce deltas as a loaded Zenoh transport does
    hub = Hub(
        seed, Faults(drop=0.2, duplicate=0.1, reorder=True, max_delay=4), coalesce=seed % 2 == 1
    )
    graphs = [Graph(i + 1, transport=hub.transport()) for i in range(n_replicas)]
    graphs[0].insert_node("root", "root", {"level": 0})
    hub.run_until_quiet()
    for step in range(n_ops):
        g = rng.choice(graphs)
        ids = [n.id for n in g.nodes()]
        op = rng.random()
        try:
            if op < 0.15 or len(ids) < 3:
                g.insert_node(
                    rng.choice(["object", "cube"]),
                    f"n{rng.randrange(60)}",
                    {"pos_x": rng.uniform(-1, 1)},
                )
            elif op < 0.55:
                g.set_attr(rng.choice(ids), rng.choice(["pos_x", "pos_y"]), rng.uniform(-9, 9))
            elif op < 0.62:
                victim = rng.choice(ids)
                if g.name_of(victim) != "root":
                    g.delete_node(victim)
            elif op < 0.75:
                a, b = rng.sample(ids, 2)
                g.insert_or_assign_edge(a, b, rng.choice(["in", "virtual_RT"]), {"mass": 1})
            elif op < 0.9:
                a, b = rng.sample(ids, 2)
                g.rt.insert_or_assign(a, b, [rng.uniform(-5, 5), 0, 0], [0, 0, rng.random()])
            else:
                edges = g.edges()
                if edges:
                    e = rng.choice(edges)
                    g.delete_edge(e.origin, e.destination, e.type)
        except (DuplicateName, RTCycle):  # the refusals these ops can meet
            pass
        if rng.random() < 0.3:
            hub.pump(rng.randint(1, 3))
        if step % 200 == 0:
            if rng.random() < 0.5:
                ids_ = [x.agent_id for x in graphs]
                rng.shuffle(ids_)
                k = rng.randint(1, n_replicas - 1)
                hub.partition(ids_[:k], ids_[k:])
            else:
                hub.heal()
        if step % 97 == 0:
            rng.choice(graphs).anti_entropy()
    return graphs, hub


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_long_random_workload_converges(seed: int) -> None:
    graphs = run_workload(seed, 3000)
    digests = {g.state_digest() for g in graphs}
    assert len(digests) == 1
    assert len({tuple(g.bucket_digest()) for g in graphs}) == 1
    for g in graphs:
        assert violations(g) == []
        assert g.stats()["pending"] == 0
    assert len(graphs[0]) > 5 and len(graphs[0].edges()) > 3


@pytest.mark.parametrize("seed", [4, 5])
def test_anti_entropy_reads_every_entry_of_a_bucket_and_nothing_else(seed: int) -> None:
    """What a summary lists for a bucket is exactly what the bucket's digest hashes, and its
    entries alone rebuild the replica: no entry is out of anti-entropy's reach."""
    g = run_workload(seed, 1500)[0]
    digest = g.bucket_digest()
    for b in range(len(digest)):
        hashes, _ = g.sync.scan([b])
        x = 0
        for h in hashes:
            x ^= h
        assert x == digest[b], f"bucket {b}"
    every, ops = g.sync.scan(list(range(len(digest))), lambda h: True)
    assert sorted(_reconcile.op_hash(op) for op in ops) == sorted(every)  # (as stored)
    copy = Graph(99)
    copy.receive(
        wire.encode(
            wire.MsgKind.SYNC, 77, copy.registry, [wire.encode_ops(ops, copy.registry), None]
        )
    )
    assert copy.state_digest() == g.state_digest()
    assert copy.bucket_digest() == digest


@pytest.mark.parametrize("seed", [6, 7, 8, 9])
def test_one_exchange_of_every_pair_converges_on_the_scopes_alone(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """After a history of loss, duplicates, reordering and partitions, one digest exchange
    of every pair of replicas converges them, each summing up only the groups it touched since
    it last agreed with the other: the scopes miss nothing (the whole-bucket fallback is off)."""
    monkeypatch.setattr(_reconcile, "STRIKES", 10**9)
    graphs, hub = _workload(seed, 2000, 4)
    hub.heal()
    hub.faults = Faults()
    hub.run_until_quiet()
    for g in graphs:
        g.anti_entropy()
    hub.run_until_quiet()
    assert len({g.state_digest() for g in graphs}) == 1
    assert len({tuple(g.bucket_digest()) for g in graphs}) == 1


@pytest.mark.parametrize("seed", [10, 11, 12])
@pytest.mark.parametrize("offered", ["own", "junk"])
def test_one_offered_exchange_of_every_pair_converges_whatever_scopes_are_offered(
    seed: int, offered: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Digests offered with their sender's scopes (as after a silence) converge every pair in
    one exchange each; so do digests whose offered scopes are junk (random groups, a forged or
    stale offer): what the offer leaves out, the offerer's counter-summary still covers."""
    monkeypatch.setattr(_reconcile, "STRIKES", 10**9)
    if offered == "junk":
        rng = random.Random(seed)

        def junk(core: object, agreements: object, peer: int) -> dict[int, list[int] | None]:
            return {b: (None if rng.random() < 0.05 else
                        [rng.randrange(1, 2**40) for _ in range(rng.randrange(4))])
                    for b in sorted(rng.sample(range(256), 40))}  # fmt: skip

        monkeypatch.setattr(_reconcile, "offered_scopes", junk)
    graphs, hub = _workload(seed, 2000, 4)
    hub.heal()
    hub.faults = Faults()
    hub.run_until_quiet()
    for i, g in enumerate(graphs):
        for h in graphs[i + 1 :]:
            g.sync.anti_entropy(h.agent_id, offer=True)
    hub.run_until_quiet()
    assert len({g.state_digest() for g in graphs}) == 1
    assert len({tuple(g.bucket_digest()) for g in graphs}) == 1
