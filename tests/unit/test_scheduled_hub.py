"""The hub runs an owner loop per scheduled replica, on its own clock: presence and periodic
anti-entropy run deterministically, without threads or sleeps."""

from __future__ import annotations

import random
import re
from typing import Any

import pytest

from dsr import Faults, Graph, Hub, sync, wire
from dsr.presence import Presence
from dsr.registry import Registry
from dsr.sync import REPLAY_WAIT_S, RESUME_WAIT_S
from dsr.testing import FakeMonotonic, ScheduledHubTransport


def _replicas(hub: Hub, n: int) -> list[Graph]:
    return [Graph(i + 1, transport=hub.transport(scheduled=True)) for i in range(n)]


def _answers_to_digests(hub: Hub, registry: Registry) -> list[tuple[int, int]]:
    """(from, to) of each summary answering a digest the hub carries from now on."""
    out: list[tuple[int, int]] = []
    enqueue = hub.enqueue

    def spy(src: int, dst: int, data: bytes) -> None:
        msg = wire.decode(data, registry)
        if msg.kind == wire.MsgKind.SUMMARY and msg.ask is not None and msg.ask.mark is not None:
            out.append((src, dst))
        enqueue(src, dst, data)

    hub.enqueue = spy  # type: ignore[method-assign]
    return out


def test_a_scheduled_hub_transport_has_the_scheduler_capability() -> None:
    hub = Hub()
    g = Graph(1, transport=hub.transport(scheduled=True))
    assert g.caps is not None and g.caps.scheduler is not None
    assert isinstance(g.transport, ScheduledHubTransport)
    plain = Graph(2, transport=hub.transport())
    assert plain.caps is not None and plain.caps.scheduler is None


def test_periodic_anti_entropy_heals_what_the_network_dropped() -> None:
    clock = FakeMonotonic()
    hub = Hub(seed=3, faults=Faults(drop=1.0), clock=clock)
    a, b = _replicas(hub, 2)
    for g in (a, b):
        g.start_anti_entropy(1.0)
    a.insert_node("object", "cup", {"color": "red"})
    hub.run_until_quiet()
    assert not b.has_node("cup")  # every delta was dropped
    hub.faults = Faults()
    hub.pump(3)
    assert not b.has_node("cup")  # no tick is due yet: nothing runs by itself
    clock.advance(1.0)
    for _ in range(10):  # bounded: the digests go out at the tick, replies follow
        hub.pump()
    assert b.get_attr("cup", "color") == "red"
    assert a.state_digest() == b.state_digest()


def test_presence_removes_a_gone_agent_after_the_grace_on_the_hub_clock() -> None:
    clock = FakeMonotonic()
    hub = Hub(seed=1, clock=clock)
    graphs = _replicas(hub, 3)
    graphs[0].insert_node("root", "root")
    graphs[0].insert_node("mind", "mind")
    presences = [Presence(g, f"agent{g.agent_id}", grace=0.5, clock=clock) for g in graphs]
    for p in presences:
        p.start()
    hub.run_until_quiet()
    assert {n.name for n in graphs[0].nodes("agent")} == {"agent_1", "agent_2", "agent_3"}
    graphs[2].close()  # agent 3 crashes: its token is gone
    hub.run_until_quiet()  # the others' watchers see it go (at t = 0)
    assert graphs[0].has_node("agent_3")  # within the grace
    clock.advance(0.6)
    for _ in range(5):
        hub.pump()
    for g in graphs[:2]:
        assert {n.name for n in g.nodes("agent")} == {"agent_1", "agent_2"}


def test_the_sync_protocol_runs_on_the_injected_clock_and_random_source() -> None:
    """A reply budget refills only as the injected clock moves; the anti-entropy peer is the
    seeded random source's choice, the same in every run."""
    clock = FakeMonotonic()

    def picks(seed: int) -> list[int]:
        hub = Hub(seed=0, clock=clock)
        a = Graph(
            1, transport=hub.transport(scheduled=True), monotonic=clock, rng=random.Random(seed)
        )
        others = [Graph(i, transport=hub.transport()) for i in (2, 3, 4, 5)]
        asked: list[int] = []
        a.transport.send = lambda peer, payload: asked.append(peer)  # type: ignore[method-assign]
        a.start_anti_entropy(1.0)
        for _ in range(8):
            clock.advance(1.0)
            hub.pump()
        for g in (a, *others):
            g.close()
        return asked

    assert picks(7) == picks(7) and len(picks(7)) == 8
    assert len({tuple(picks(s)) for s in range(5)}) > 1

    hub = Hub(clock=clock)
    a = Graph(
        1, transport=hub.transport(), monotonic=clock, reply_bytes_per_s=1000.0, reply_burst_bytes=1
    )
    a.insert_node("root", "root")
    for i in range(50):
        a.insert_node("object", f"o{i}")
    empty = hub.transport()  # a live peer that keeps asking as an empty replica would
    empty.open(9, lambda payload: None)
    ask = wire.encode(wire.MsgKind.DIGEST, 9, a.registry, wire.encode_digest([0] * 256, 0))

    def asks(n: int) -> int:
        before = a.replies_refused
        for _ in range(n):
            empty.publish(ask)
            hub.run_until_quiet()
        return a.replies_refused - before

    assert asks(3) == 2  # one snapshot goes; the budget is spent
    clock.advance(1.0)  # ~1 kB back: still overdrawn by the snapshot
    assert asks(1) == 1
    clock.advance(60.0)  # the budget refills on the injected clock only
    assert asks(2) == 1


def _silenced(replay: float = 0.0) -> tuple[Hub, FakeMonotonic, Graph, Graph]:
    """Two live replicas whose network went silent for 5 ticks while ``a`` wrote (``replay``:
    their replay of deltas, off unless given: most tests here are of anti-entropy alone)."""
    clock = FakeMonotonic()
    hub = Hub(seed=4, clock=clock)
    graphs = [
        Graph(i + 1, transport=hub.transport(scheduled=True), monotonic=clock, replay=replay)
        for i in range(3)
    ]
    for g in graphs:
        g.start_anti_entropy(1.0)
    a, b, _ = graphs
    a.insert_node("object", "cup")
    hub.run_until_quiet()
    b.set_attr("cup", "pos_y", 1.0)  # each has heard the other
    hub.run_until_quiet()
    hub.faults = Faults(drop=1.0)  # the network goes silent; the peers stay live
    for i in range(5):
        a.set_attr("cup", "pos_x", float(i))
        clock.advance(1.0)
        hub.pump(3)
    assert b.get_attr("cup", "pos_x", None) is None
    hub.faults = Faults()
    return hub, clock, a, b


def test_a_peer_heard_again_after_a_silence_gets_a_digest_after_the_wait() -> None:
    """A cut that liveliness does not see (a stalled link, a lease not yet out): the first
    message after the silence makes the replica with the smaller id offer its digest once
    RESUME_WAIT_S passed without its hearing another peer again (it would then lead: see
    below), without waiting for the random pick of a tick to fall on that peer."""
    hub, clock, a, b = _silenced()
    b.set_attr("cup", "color", "red")  # the first message a hears from b again
    hub.pump(1)
    assert a.sync.resumed == 1
    for _ in range(8):
        hub.pump()
    assert b.get_attr("cup", "pos_x", None) is None  # (within the wait)
    clock.advance(RESUME_WAIT_S)
    for _ in range(8):  # bounded: the digest, its summary, the entries; no tick is due
        hub.pump()
    assert b.get_attr("cup", "pos_x") == 4.0 and a.get_attr("cup", "color") == "red"
    assert a.state_digest() == b.state_digest()


def test_the_larger_id_heard_again_offers_if_the_smaller_did_not_within_the_wait() -> None:
    """Only one side heard the other: the one with the larger id waits twice RESUME_WAIT_S
    for the other's digest (one exchange per pair), and then offers its own."""
    hub, clock, a, b = _silenced()
    digests: list[float] = []  # when b offered a its digest
    enqueue = hub.enqueue

    def spy(src: int, dst: int, data: bytes) -> None:
        if (src, dst) == (2, 1) and wire.decode(data, a.registry).kind == wire.MsgKind.DIGEST:
            digests.append(clock.t)
        enqueue(src, dst, data)

    hub.enqueue = spy  # type: ignore[method-assign]
    a.set_attr("cup", "color", "red")  # b hears a; a hears nothing of b
    t0 = clock.t
    hub.pump(1)
    assert b.sync.resumed == 1 and a.sync.resumed == 0
    clock.advance(RESUME_WAIT_S)
    for _ in range(8):
        hub.pump()
    assert digests == [] and b.get_attr("cup", "pos_x", None) is None  # it waits for a's
    clock.advance(RESUME_WAIT_S)  # none came: b offers (the 1 s tick is not due)
    hub.pump()
    assert digests == [t0 + 2 * RESUME_WAIT_S]
    # a answers it; or, if a digest a sent in the silence was lost, ignores it as crossing
    # its own, hears b again, and offers after its wait
    for _ in range(4):  # (bounded: a few waits)
        for _ in range(8):
            hub.pump()
        if b.get_attr("cup", "pos_x", None) is not None:
            break
        clock.advance(RESUME_WAIT_S)
    assert b.get_attr("cup", "pos_x") == 4.0
    assert a.state_digest() == b.state_digest()


def _cut_off(
    hold: bool,
    monkeypatch: pytest.MonkeyPatch,
    cut: int = 2,
    live: bool = False,
    replay: float = 0.0,
) -> tuple[int, list[int], list[tuple[int, int]], list[int]]:
    """Replica ``cut`` of 4 cut off while everyone writes, then healed: how many hub rounds
    until all agree (the clock standing still), the entry bytes each replica sent in that
    time, (from, to) of each summary answering a digest, and the replay bytes each sent.
    ``live``: the peers stay listed through the cut (a Zenoh lease longer than it), and are
    heard again after it.
    ``replay``: the replicas' replay of deltas (off: anti-entropy alone)."""
    monkeypatch.setattr(sync, "HOLD_S", 0.25 if hold else 0.0)
    hub, _, graphs = _cut_scene(cut, live, replay)
    root = graphs[0].id_of("root")
    before = [g.stats()["sync_bytes_entries"] for g in graphs]
    replayed = [g.stats()["sync_bytes_replay"] for g in graphs]
    answers = _answers_to_digests(hub, graphs[0].registry)
    hub.heal()
    if live:  # (each is heard again by its next message)
        for g in graphs:
            g.set_attr(root, f"after_{g.agent_id}", 1)
    rounds = 0
    while len({g.state_digest() for g in graphs}) > 1:
        assert rounds < 30, "no convergence"
        hub.pump()
        rounds += 1
    after = [g.stats()["sync_bytes_entries"] for g in graphs]
    replays = [g.stats()["sync_bytes_replay"] - r for g, r in zip(graphs, replayed, strict=True)]
    return rounds, [x - b for x, b in zip(after, before, strict=True)], answers, replays


def _cut_scene(cut: int, live: bool, replay: float = 0.0) -> tuple[Hub, FakeMonotonic, list[Graph]]:
    """Four replicas with anti-entropy on a hub of its own clock, replica ``cut`` cut off
    while every replica writes (``live``: its peers stay listed, for 5 s of ticks);
    ``replay``: the replicas' replay of deltas (off: anti-entropy alone)."""
    clock = FakeMonotonic()
    hub = Hub(seed=6, clock=clock)
    graphs = _replicas_on(hub, clock, 4, replay)
    for g in graphs:
        g.start_anti_entropy(1.0)
    root = graphs[0].insert_node("root", "root")
    hub.run_until_quiet()
    for g in graphs:  # (each has heard every other)
        g.set_attr(root, f"before_{g.agent_id}", 0)
    hub.run_until_quiet()
    hub.partition([cut], [p for p in (1, 2, 3, 4) if p != cut], live=live)
    hub.run_until_quiet()
    for i in range(60):
        for g in graphs:
            g.insert_node("object", f"o{g.agent_id}_{i}", {"pos_x": float(i)})
        graphs[i % 4].set_attr(root, "level", i)
        if live and i % 10 == 0:  # (5 s of ticks in all: a silence of more than 3 ticks)
            clock.advance(1.0)
            hub.pump(2)
    hub.run_until_quiet()
    return hub, clock, graphs


def _replicas_on(hub: Hub, clock: FakeMonotonic, n: int, replay: float = 0.0) -> list[Graph]:
    return [
        Graph(i + 1, transport=hub.transport(scheduled=True), monotonic=clock, replay=replay)
        for i in range(n)
    ]


@pytest.mark.parametrize("live", [False, True])
@pytest.mark.parametrize("cut", [1, 2, 4])
def test_a_replica_cut_off_from_several_leads_the_exchanges_and_is_sent_their_writes_once(
    cut: int, live: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Healed, the replica that was cut off hears several peers again at once: whatever its
    id, it offers its digest to each at once, and they (each hearing only it again) answer
    rather than offer, so that its writes leave in its answers to their summaries. The
    bitmaps it answers with wait while another exchange may still bring it what it lacks, so
    that the other side's writes come from one peer, not from each. The same whether the
    peers vanished during the cut or stayed listed and went silent."""
    rounds, sent, answers, _ = _cut_off(True, monkeypatch, cut, live)
    plain_rounds, plain, _, _ = _cut_off(False, monkeypatch, cut, live)
    others = [p for p in (1, 2, 3, 4) if p != cut]
    assert sorted(answers) == [(p, cut) for p in others]  # one exchange each, it offered
    majority = [sent[p - 1] for p in others]
    plain_majority = [plain[p - 1] for p in others]
    assert sorted(plain_majority)[0] > 0.5 * max(plain_majority)  # (each sent them)
    assert sorted(majority)[1] < 0.1 * max(majority), sent  # only one of them did
    assert sum(majority) < 0.5 * sum(plain_majority)
    assert rounds <= plain_rounds + 1


@pytest.mark.parametrize("live", [False, True])
@pytest.mark.parametrize("cut", [1, 4])
def test_after_a_cut_each_replica_replays_its_own_writes_and_anti_entropy_finds_little(
    cut: int, live: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With replay on (the default), every replica sends the peers it hears again its own
    writes of the cut: the cut-off replica gets each peer's writes from their author, the
    peers get its writes from it. Where the peers stayed listed (a lease longer than the cut)
    the replays go before any digest, and the anti-entropy exchange that still runs sends a
    small part of the entries it sends without replay; where they vanished and appeared
    again, the digests offered at once go first, and the replays follow the first message
    heard (a joiner, which says HELLO, gets none)."""
    rounds, sent, _, replays = _cut_off(True, monkeypatch, cut, live, replay=30.0)
    plain_rounds, plain, _, plain_replays = _cut_off(True, monkeypatch, cut, live)
    assert plain_replays == [0, 0, 0, 0]
    assert all(r > 0 for r in replays), replays  # each replays its own writes
    others = [replays[p - 1] for p in (1, 2, 3, 4) if p != cut]
    assert replays[cut - 1] > 2 * max(others)  # it sends its writes to each of three
    if live:
        assert sum(sent) < 0.2 * sum(plain), (sent, plain)
    assert rounds <= plain_rounds


def test_a_peer_heard_again_is_sent_our_deltas_of_the_silence_before_any_digest() -> None:
    """The replay goes at once, before the digest wait (RESUME_WAIT_S) ends: the peer has
    the writes it missed in the next round, the clock standing still; once per silence."""
    hub, clock, a, b = _silenced(replay=30.0)
    sent: list[wire.Message] = []  # what a sent b from now on
    enqueue = hub.enqueue

    def spy(src: int, dst: int, data: bytes) -> None:
        if (src, dst) == (1, 2):
            sent.append(wire.decode(data, a.registry))
        enqueue(src, dst, data)

    hub.enqueue = spy  # type: ignore[method-assign]
    b.set_attr("cup", "color", "red")  # the first message a hears from b again
    hub.pump(2)
    assert b.get_attr("cup", "pos_x") == 4.0
    assert {m.kind for m in sent} == {wire.MsgKind.REPLAY} and a.sync.replays == 1
    assert [m.last for m in sent] == [False] * (len(sent) - 1) + [True]  # (its end marked)
    b.set_attr("cup", "color", "blue")  # heard again once per silence: no second replay
    hub.pump(2)
    assert a.sync.replays == 1
    for _ in range(4):  # anti-entropy still runs and agrees (bounded: a few waits)
        clock.advance(RESUME_WAIT_S)
        hub.pump(8)
    assert a.state_digest() == b.state_digest()


def _kinds(hub: Hub, registry: Registry, drop: tuple[int, int] | None = None) -> list[Any]:
    """(clock time, from, to, message) of each message the hub carries from now on; those of
    the REPLAY kind from ``drop[0]`` to ``drop[1]`` are lost on the way."""
    out: list[Any] = []
    enqueue = hub.enqueue

    def spy(src: int, dst: int, data: bytes) -> None:
        msg = wire.decode(data, registry)
        if (src, dst) == drop and msg.kind == wire.MsgKind.REPLAY:
            return
        out.append((hub.clock(), src, dst, msg))
        enqueue(src, dst, data)

    hub.enqueue = spy  # type: ignore[method-assign]
    return out


def _heal_live(hub: Hub, clock: FakeMonotonic, graphs: list[Graph]) -> None:
    """Heal a live :func:`_cut_scene`'s cut; each replica is heard again by its next write; then the
    replays and the exchanges, until every digest agrees."""
    hub.heal()
    root = graphs[0].id_of("root")
    for g in graphs:
        g.set_attr(root, f"after_{g.agent_id}", 1)
    for _ in range(8):  # bounded: the replays, then the digests of the waits and ticks
        hub.pump(8)
        clock.advance(RESUME_WAIT_S)
    hub.run_until_quiet()
    assert len({g.state_digest() for g in graphs}) == 1


def test_a_replica_heard_again_by_several_peers_makes_its_replay_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The replica cut off hears its three peers again together: it encodes its writes of
    the cut once and sends those messages to each (what it wrote after, with the mark, to
    each alone), rather than encoding the same writes three times under its lock."""
    hub, clock, graphs = _cut_scene(2, live=True, replay=30.0)
    encoded: list[tuple[int, int]] = []  # (sender, ops) of each REPLAY made
    encode = wire.encode_replay

    def counting(ops: list[Any], last: bool, sender: int, reg: Registry) -> bytes:
        encoded.append((sender, len(ops)))
        return encode(ops, last, sender, reg)

    monkeypatch.setattr(wire, "encode_replay", counting)
    replayed = [g.stats()["sync_bytes_replay"] for g in graphs]
    _heal_live(hub, clock, graphs)
    mine = [n for s, n in encoded if s == 2]
    peers = [n for s, n in encoded if s != 2]
    assert max(mine) > 60  # (its 60 nodes of the cut, and their attributes)
    assert sum(mine) < 1.2 * max(mine), mine  # made once, not once per peer
    assert sum(peers) < 1.2 * 3 * max(peers)  # (each peer replays to it alone)
    sent = [g.stats()["sync_bytes_replay"] - r for g, r in zip(graphs, replayed, strict=True)]
    assert sent[1] > 2.5 * max(sent[0], sent[2], sent[3])  # sent to each of three


def test_a_replica_heard_again_sends_its_replay_before_it_merges_the_one_that_came() -> None:
    """Healed, only the replica that was cut off writes: its peers hear it again and replay to
    it, and their replays are the first it hears of them. It sends each its own replay before
    it merges theirs (not after: a merge of a silence's writes takes a while, and its peers
    would wait that long for its writes)."""
    hub, clock, graphs = _cut_scene(2, live=True, replay=30.0)
    x = graphs[1]
    seen = _kinds(hub, x.registry)
    apply = x._apply_remote

    def marked(msg: wire.Message, network: bool) -> None:
        if msg.kind == wire.MsgKind.REPLAY:
            seen.append((hub.clock(), msg.sender, 2, "merged"))
        apply(msg, network)

    x._apply_remote = marked  # type: ignore[method-assign]
    hub.heal()
    x.set_attr(x.id_of("root"), "after_2", 1)  # (only it speaks: heard again by its peers)
    for _ in range(8):
        hub.pump(8)
        clock.advance(RESUME_WAIT_S)
    hub.run_until_quiet()
    assert len({g.state_digest() for g in graphs}) == 1
    for p in (1, 3, 4):
        sent = [i for i, (_, s, d, m) in enumerate(seen) if (s, d) == (2, p) and m != "merged"
                and m.kind == wire.MsgKind.REPLAY]  # fmt: skip
        merged = [i for i, (_, s, d, m) in enumerate(seen) if (s, d) == (p, 2) and m == "merged"]
        assert sent and merged, (p, sent, merged)
        assert sent[0] < merged[0], f"agent {p}'s replay merged before ours left"


@pytest.mark.parametrize("cut", [1, 4])
def test_after_a_cut_anti_entropy_waits_for_the_replays_and_finds_nothing_left(cut: int) -> None:
    """Healed (the peers stayed listed), each replica replays its writes of the cut to each
    peer it hears again and offers or answers no digest before the replays it awaits are in:
    digests compared then agree, and no summary lists a single entry (compared before, they
    differ wherever the cut wrote, and the summaries list every entry of it)."""
    hub, clock, graphs = _cut_scene(cut, live=True, replay=30.0)
    others = [p for p in (1, 2, 3, 4) if p != cut]
    seen = _kinds(hub, graphs[0].registry)
    _heal_live(hub, clock, graphs)
    replays = {(s, d) for _, s, d, m in seen if m.kind == wire.MsgKind.REPLAY and m.last}
    assert replays >= {(cut, p) for p in others} | {(p, cut) for p in others}
    digests = [(i, s, d) for i, (_, s, d, m) in enumerate(seen) if m.kind == wire.MsgKind.DIGEST]
    assert digests, "anti-entropy still runs"
    for i, s, d in digests:  # none before the replay of the peer it goes to was sent
        if (d, s) in replays:
            assert any(
                m.kind == wire.MsgKind.REPLAY and m.last and (a, b) == (d, s)
                for _, a, b, m in seen[:i]
            ), (s, d)
    listed = [len(m.ask.hashes) for _, _, _, m in seen if m.ask is not None]
    assert sum(listed) == 0, listed


def test_a_replay_lost_on_the_way_holds_anti_entropy_back_no_longer_than_the_wait() -> None:
    """The peer's replay never comes (lost, or it keeps none): the replica's anti-entropy with
    it goes on once REPLAY_WAIT_S passed, and brings what the replay carried."""
    hub, clock, a, b = _silenced(replay=30.0)
    hub.faults = Faults(drop=1.0)
    b.set_attr("cup", "pos_z", 7.0)  # lost: b's replay would carry it
    hub.pump(2)
    hub.faults = Faults()
    seen = _kinds(hub, a.registry, drop=(2, 1))
    b.set_attr("cup", "color", "red")  # the first message a hears from b again
    t0 = clock.t
    while clock.t - t0 < REPLAY_WAIT_S - RESUME_WAIT_S / 2:
        hub.pump(8)
        clock.advance(RESUME_WAIT_S)
    assert b.get_attr("cup", "pos_x") == 4.0  # a's replay came
    assert a.get_attr("cup", "pos_z", None) is None
    from_a = [m.kind for _, s, _, m in seen if s == 1]
    assert wire.MsgKind.DIGEST not in from_a and wire.MsgKind.SUMMARY not in from_a
    for _ in range(8):  # bounded: the wait ends, then one exchange
        clock.advance(RESUME_WAIT_S)
        hub.pump(8)
    assert a.get_attr("cup", "pos_z") == 7.0
    assert a.state_digest() == b.state_digest()


def test_a_replay_is_capped_by_half_the_peers_reply_burst() -> None:
    """A peer heard again gets at most half its reply burst replayed (the rest of the
    silence comes by anti-entropy): a peer that goes silent and comes back cannot make a
    replica send more than its reply budget allows."""
    clock = FakeMonotonic()
    hub = Hub(seed=4, clock=clock)
    a, b = (
        Graph(
            i + 1,
            transport=hub.transport(scheduled=True),
            monotonic=clock,
            reply_burst_bytes=4000,
        )
        for i in range(2)
    )
    for g in (a, b):
        g.start_anti_entropy(1.0)
    a.insert_node("object", "cup")
    hub.run_until_quiet()
    b.set_attr("cup", "pos_y", 1.0)
    hub.run_until_quiet()
    hub.faults = Faults(drop=1.0)
    for i in range(200):
        a.set_attr("cup", f"x{i}", float(i))
        if i % 40 == 0:
            clock.advance(1.0)
        hub.pump()
    hub.faults = Faults()
    b.set_attr("cup", "color", "red")
    hub.pump(2)
    assert a.sync.replays == 1
    assert 0 < a.stats()["sync_bytes_replay"] <= 2000
    assert b.get_attr("cup", "x0", None) is not None  # the oldest first
    assert b.get_attr("cup", "x199", None) is None  # the rest: anti-entropy
    for _ in range(40):
        if a.state_digest() == b.state_digest():
            break
        clock.advance(0.5)
        hub.pump(8)
    assert a.state_digest() == b.state_digest()


def test_of_two_crossing_digests_only_the_smaller_ids_is_answered() -> None:
    """Both replicas of a pair offered their digest at once (both heard the other again, one
    late): the one with the smaller id does not answer the other's, which answers its own, so
    the pair runs one exchange, not two."""
    hub, _, a, b = _silenced()
    hub.run_until_quiet()  # (the digests of the replicas heard again, and their exchange)
    a.set_attr("cup", "pos_x", 5.0)
    b.set_attr("cup", "pos_y", 2.0)
    hub.faults = Faults(drop=1.0)  # (both writes are lost: the digests find them)
    hub.run_until_quiet()
    hub.faults = Faults()
    summaries = _answers_to_digests(hub, a.registry)
    a.sync.anti_entropy(2, offer=True)
    b.sync.anti_entropy(1, offer=True)
    for _ in range(10):
        hub.pump()
    assert summaries == [(2, 1)]
    assert a.state_digest() == b.state_digest()
    assert b.get_attr("cup", "pos_x") == 5.0 and a.get_attr("cup", "pos_y") == 2.0


def test_a_digest_lost_in_a_silence_does_not_make_the_peers_digest_cross_it() -> None:
    """A digest offered while the network was silent is lost: once its peer is heard again,
    the peer's digest is answered, not taken for one crossing it."""
    hub, _, a, b = _silenced()
    hub.faults = Faults(drop=1.0)
    a.sync.anti_entropy(2)  # lost
    hub.pump()
    hub.faults = Faults()
    b.set_attr("cup", "color", "red")  # a hears b again
    hub.pump()
    summaries = _answers_to_digests(hub, a.registry)
    b.sync.anti_entropy(1, offer=True)
    for _ in range(8):
        hub.pump()
    assert summaries == [(1, 2)] and a.sync.crossed == 0
    assert b.get_attr("cup", "pos_x") == 4.0


def test_the_merge_of_a_replay_says_how_long_it_took_in_the_debug_log(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """With the sync log at DEBUG (``CORTEX_DEBUG_SYNC``), each batch holding a replay says
    how long its merge took and how much of that was the merging thread's CPU: what tells a
    slow heal on busy cores from a slow merge."""
    hub, clock, graphs = _cut_scene(2, live=True, replay=30.0)
    with caplog.at_level("DEBUG", logger="dsr.graph"):
        _heal_live(hub, clock, graphs)
    lines = [r.getMessage() for r in caplog.records if "messages with replays" in r.getMessage()]
    assert len(lines) >= 4, lines  # (each replica merges at least one peer's replay)
    for line in lines:
        wall, cpu = (float(x) for x in re.findall(r"([\d.]+) ms", line))
        assert 0 <= wall < 60_000 and 0 <= cpu < 60_000, line  # (a mark alone: 0.0 ms)
    sizes = [int(re.findall(r"\((\d+) bytes\)", line)[0]) for line in lines]
    assert max(sizes) > 1000, lines  # (replays of the cut's writes, not only their marks)
