"""Agents as separate processes on real Zenoh sessions over loopback (bounded waits only)."""

from __future__ import annotations

import time

import pytest

from dsr import ChangeEvent, EventKind, Graph
from dsr.zenoh.session import ZenohSettings
from dsr.zenoh.testing import free_port, wait_until
from tests.integration.procs import AgentProc, Observer

pytestmark = pytest.mark.slow


@pytest.fixture
def port() -> int:
    return free_port()


def start(
    procs: list[AgentProc], kind: str, aid: int, graph: str, port: int, *sets: str
) -> AgentProc:
    p = AgentProc(kind, aid, graph, port, "join_timeout=0.5", *sets)
    procs.append(p)
    p.wait_ready()
    return p


def test_three_processes_share_writes_and_a_late_joiner_gets_the_graph_from_a_peer(
    port: int, procs: list[AgentProc]
) -> None:
    a = start(procs, "heartbeat", 1, "lab", port, "seed_world=kinova_table", "rate_hz=20")
    start(procs, "heartbeat", 2, "lab", port, "rate_hz=20")
    start(procs, "heartbeat", 3, "lab", port, "rate_hz=20")
    obs = Observer("lab", port)
    try:

        def seen_everywhere() -> bool:
            for other in (2, 3):
                g = obs.replica_of(other)
                if g is None or not g.has_node("heartbeat_1") or not g.has_node("camera"):
                    return False
                attr = g.get_node("heartbeat_1").attrs.get("heartbeat")
                if attr is None or attr.agent_id != 1:
                    return False
            return True

        wait_until(seen_everywhere, 20, "agent 1's writes in agents 2 and 3")
        assert a.stop() == 0  # the agent that loaded the world leaves
        late = start(procs, "idle", 4, "lab", port)
        wait_until(
            lambda: (g := obs.replica_of(4)) is not None and g.has_node("camera"),
            20,
            "the late joiner's graph",
        )
        g4 = obs.replica_of(4)
        assert g4 is not None and g4.has_node("heartbeat_2") and g4.has_node("gripper")
        assert not g4.has_node("agent_1")  # a graceful stop removes the agent's node
        assert late.proc.poll() is None
    finally:
        obs.close()


def test_kill9_is_noticed_and_a_restart_catches_up_and_writes_at_once(
    port: int, procs: list[AgentProc]
) -> None:
    beats = "params.max_beats=250"  # 5 s of writes at 50 Hz, then quiet: digests comparable
    start(procs, "heartbeat", 1, "lab", port, "seed_world=kinova_table", "rate_hz=50", beats)
    start(procs, "heartbeat", 2, "lab", port, "rate_hz=50", beats)
    victim = start(procs, "heartbeat", 3, "lab", port, "rate_hz=50", beats)
    obs = Observer("lab", port)
    try:
        g = obs.graph
        obs.graph.join(timeout=10)
        wait_until(lambda: g.has_node("agent_3") and g.has_node("heartbeat_3"), 20, "agent 3")
        victim.kill9()
        wait_until(lambda: not g.has_node("agent_3"), 10, "agent 3's node removed by the others")
        assert g.has_node("heartbeat_3")  # nodes the agent created stay
        last = g.get_attr("heartbeat_3", "heartbeat")
        t_restart = time.time_ns()
        restarted = AgentProc("heartbeat", 3, "lab", port, "join_timeout=5", "rate_hz=50", beats)
        procs.append(restarted)
        restarted.wait_ready()

        def new_writes() -> bool:
            a = g.find_node("heartbeat_3")
            att = a.attrs.get("heartbeat") if a else None
            return bool(att and att.timestamp > t_restart and att.value > last)

        wait_until(new_writes, 10, "the restarted agent's writes")
        wait_until(lambda: g.has_node("agent_3"), 10, "agent 3 back")

        def same_digest() -> bool:
            r1, r3 = obs.replica_of(1), obs.replica_of(3)
            return r1 is not None and r3 is not None and r1.state_digest() == r3.state_digest()

        wait_until(same_digest, 20, "the restarted replica at agent 1's digest")
    finally:
        obs.close()


def test_a_joiner_waits_for_its_first_peer_and_fails_clearly_when_alone(
    port: int, procs: list[AgentProc]
) -> None:
    early = AgentProc("idle", 5, "lab", port, "join_timeout=30", "alone=fail")
    procs.append(early)
    seed = start(procs, "heartbeat", 1, "lab", port, "seed_world=kinova_table")
    early.wait_ready()
    assert seed.proc.poll() is None
    obs = Observer("lab", port)
    try:
        wait_until(
            lambda: (g := obs.replica_of(5)) is not None and g.has_node("camera"),
            20,
            "the early joiner synced",
        )
    finally:
        obs.close()
    lonely = AgentProc("idle", 6, "nobody_here", port, "join_timeout=0.3", "alone=fail")
    procs.append(lonely)
    assert lonely.proc.wait(timeout=30) == 3
    assert any("no live replica of graph 'nobody_here'" in line for line in lonely.stderr)
    assert not any("Traceback" in line for line in lonely.stderr)


def test_an_agent_told_to_wait_waits_for_the_graph_and_stops_cleanly_meanwhile(
    port: int, procs: list[AgentProc]
) -> None:
    """``alone = "wait"``: an agent started before anyone holds the graph keeps asking (and
    says so) instead of starting a graph of its own; SIGTERM while it waits is a clean stop."""
    waiter = AgentProc("idle", 7, "later", port, "join_timeout=0.3", "alone=wait")
    procs.append(waiter)
    wait_until(
        lambda: any("waiting (alone = 'wait')" in line for line in waiter.stderr),
        20,
        "the waiting line",
    )
    assert waiter.proc.poll() is None
    start(procs, "heartbeat", 1, "later", port, "seed_world=kinova_table")
    waiter.wait_ready()
    obs = Observer("later", port)
    try:
        wait_until(
            lambda: (g := obs.replica_of(7)) is not None and g.has_node("camera"),
            20,
            "the waiter joined the seeded graph",
        )
    finally:
        obs.close()
    idle = AgentProc("idle", 8, "nobody_yet", port, "join_timeout=0.3", "alone=wait")
    procs.append(idle)
    wait_until(
        lambda: any("waiting (alone = 'wait')" in line for line in idle.stderr),
        20,
        "the second waiter's line",
    )
    assert idle.stop() == 0
    assert not any("Traceback" in line for line in idle.stderr)


def test_malformed_and_oversized_messages_harm_no_process(
    port: int, procs: list[AgentProc]
) -> None:
    a = start(
        procs,
        "heartbeat",
        1,
        "lab",
        port,
        "seed_world=kinova_table",
        "rate_hz=20",
        "max_message_mb=1",
    )
    b = start(procs, "heartbeat", 2, "lab", port, "rate_hz=20", "max_message_mb=1")
    obs = Observer("lab", port, max_message_bytes=1 << 20)
    try:
        s = obs.session
        # a well-formed delta, but over the agents' 1 MB message limit
        forger = Graph(999, max_attr_bytes=4 << 20)
        forger.insert_node("object", "huge", {"cam_rgb": b"\x01" * (2 << 20)})
        oversized = b"\x00" + forger.snapshot()

        def logged() -> int:
            return sum("rejected" in line or "refused" in line for p in (a, b) for line in p.stderr)

        def oversize_refused() -> bool:
            return any("limit 1048576" in line for line in a.stderr)

        # a put from a brand-new session can precede its view of the others' subscriptions
        # and reach nobody: send again until the rejections are logged (bounded)
        for _ in range(20):
            for junk in (b"\x00\xc1junk", b"\x01\x93\x01\x02\x03", b"\x09", oversized):
                s.put("cortex/lab/all/999", junk)
                s.put("cortex/lab/to/1/999", junk)
            try:
                wait_until(lambda: logged() >= 6 and oversize_refused(), 2.0, "rejections")
                break
            except AssertionError:
                continue
        assert logged() >= 6 and oversize_refused()
        assert a.proc.poll() is None and b.proc.poll() is None
        obs.graph.join(timeout=10)
        obs.graph.set_attr("heartbeat_1", "color", "after-junk")

        def converged() -> bool:
            r1, r2 = obs.replica_of(1), obs.replica_of(2)
            return (
                r1 is not None
                and r2 is not None
                and r2.get_node("heartbeat_1").get("color") == "after-junk"
                and r1.get_node("heartbeat_1").get("color") == "after-junk"
            )

        wait_until(converged, 20, "a later write everywhere")
        for aid in (1, 2):
            r = obs.replica_of(aid)
            assert r is not None and not r.has_node("huge")
        assert not obs.graph.has_node("huge")
    finally:
        obs.close()


def test_graphs_with_different_names_do_not_see_each_other(
    port: int, procs: list[AgentProc]
) -> None:
    start(procs, "heartbeat", 1, "kitchen", port)
    start(procs, "heartbeat", 2, "garage", port)
    obs = Observer("kitchen", port)
    try:
        obs.graph.join(timeout=10)
        wait_until(lambda: obs.graph.has_node("heartbeat_1"), 20, "kitchen's heartbeat")
        assert not obs.graph.has_node("heartbeat_2")
        assert obs.transport.peers() == frozenset({1})
        g1 = obs.replica_of(1)
        assert g1 is not None and not g1.has_node("heartbeat_2")
    finally:
        obs.close()


def test_the_simulation_agent_settles_a_perceived_cube_over_zenoh(
    port: int, procs: list[AgentProc]
) -> None:
    start(procs, "heartbeat", 1, "lab", port, "seed_world=kinova_table", "rate_hz=5")
    start(procs, "simulation-handler", 2, "lab", port)
    obs = Observer("lab", port)
    try:
        g = obs.graph
        g.join(timeout=10)
        cube = g.insert_node("cube", "cube_0")
        cam_z = g.rt.transform_point("root", [0, 0, 0], "camera")[2]
        g.rt.insert_or_assign("camera", cube, [0, 0, cam_z - 45], [0, 0, 0])  # 25 mm too high

        def settled() -> bool:
            e = g.find_edge("root", cube, "virtual_RT")
            return e is not None and abs(float(e["rt_translation"][2]) - 20) < 1.0

        wait_until(settled, 20, "the simulator's opinion: the cube on the table")
        assert g.rt.parent_of(cube) == g.id_of("camera")  # perception's RT edge untouched
    finally:
        obs.close()


def test_a_script_that_forgets_to_close_its_graph_still_exits(port: int) -> None:
    """zenoh-python's callback threads would keep the interpreter waiting at exit."""
    import subprocess
    import sys
    from pathlib import Path

    script = (
        "from dsr import Graph\n"
        "from dsr.zenoh.transport import ZenohTransport\n"
        "from dsr.zenoh.session import ZenohSettings, open_session\n"
        f"s = open_session(ZenohSettings(rendezvous='tcp/127.0.0.1:{port}'))\n"
        "bare = open_session(ZenohSettings(rendezvous=None))\n"
        "g = Graph(5, 'forgetful', transport=ZenohTransport(s, 'forgetful'))\n"
        "g.insert_node('object', 'left_behind')\n"
        "print('done', flush=True)\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=30,
        stdin=subprocess.DEVNULL,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "done"


def test_a_restarted_agent_delivers_every_write_without_anti_entropy(
    port: int, procs: list[AgentProc]
) -> None:
    """Killed while writing at 1 kHz and restarted with the same id: every write of the new
    process reaches the observer directly (anti-entropy is off everywhere, so a write left
    for it would be a gap in the counter)."""
    quiet = "anti_entropy_s=3600"
    start(procs, "idle", 1, "lab", port, "seed_world=kinova_table", quiet)
    victim = start(procs, "heartbeat", 3, "lab", port, "rate_hz=1000", quiet)
    obs = Observer("lab", port, anti_entropy_s=None)
    seen: list[tuple[int, int]] = []  # (value, writer's timestamp) in arrival order
    try:
        g = obs.graph
        g.join(timeout=10)

        def on(ev: ChangeEvent) -> None:
            if ev.node is not None and g.name_of(ev.node) == "heartbeat_3":
                for name, a in zip(ev.attrs, ev.values, strict=True):
                    if name == "heartbeat" and a.value is not None:
                        seen.append((a.value, a.timestamp))

        g.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
        wait_until(lambda: len(seen) >= 200, 20, "the first process's writes")
        victim.kill9()
        wait_until(lambda: not g.has_node("agent_3"), 10, "agent 3's node removed")
        keeper = obs.replica_of(1)
        assert keeper is not None
        c0 = keeper.get_attr("heartbeat_3", "heartbeat")  # what the restarted agent joins with
        t_restart = time.time_ns()
        restarted = AgentProc("heartbeat", 3, "lab", port, "join_timeout=5", "rate_hz=1000", quiet)
        procs.append(restarted)
        restarted.wait_ready()
        wait_until(lambda: sum(ts > t_restart for _, ts in seen) >= 500, 20, "new writes")
        assert restarted.stop() == 0
        wait_until(lambda: not g.has_node("agent_3"), 10, "the graceful stop's delete")
        new = [v for v, ts in seen if ts > t_restart]
        assert new == list(range(c0 + 1, c0 + 1 + len(new)))  # none missing, in order
    finally:
        obs.close()


def test_a_restarted_agent_reaching_peers_through_gossip_loses_no_write(
    procs: list[AgentProc],
) -> None:
    """The same restart where the new process knows one peer (the keeper) and meets the
    observer only through Zenoh's gossip: it is ready once the observer answers too."""
    keeper_port, obs_port = free_port(), free_port()

    def net(listen: int) -> list[str]:
        return [
            "zenoh.rendezvous=",
            f"zenoh.listen=tcp/127.0.0.1:{listen}",
            f"zenoh.connect=tcp/127.0.0.1:{keeper_port}",
        ]

    quiet = "anti_entropy_s=3600"
    keeper = AgentProc(
        "idle",
        1,
        "gossip",
        0,
        "seed_world=kinova_table",
        quiet,
        "zenoh.rendezvous=",
        f"zenoh.listen=tcp/127.0.0.1:{keeper_port}",
        "join_timeout=0.5",
    )
    procs.append(keeper)
    keeper.wait_ready()
    obs = Observer(
        "gossip",
        0,
        anti_entropy_s=None,
        presence=True,
        settings=ZenohSettings(
            rendezvous=None,
            listen=(f"tcp/127.0.0.1:{obs_port}",),
            connect=(f"tcp/127.0.0.1:{keeper_port}",),
        ),
    )
    seen: list[tuple[int, int]] = []
    try:
        g = obs.graph
        g.join(timeout=10)

        def on(ev: ChangeEvent) -> None:
            if ev.node is not None and g.name_of(ev.node) == "heartbeat_3":
                v = ev.value_of("heartbeat")
                if v is not None:
                    seen.append((v, ev.values[ev.attrs.index("heartbeat")].timestamp))

        g.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
        victim = AgentProc(
            "heartbeat", 3, "gossip", 0, "rate_hz=1000", quiet, "join_timeout=5", *net(free_port())
        )
        procs.append(victim)
        victim.wait_ready()
        wait_until(lambda: len(seen) >= 200, 20, "the first process's writes")
        victim.kill9()
        wait_until(lambda: not g.has_node("agent_3"), 10, "agent 3's node removed")
        keeper_replica = obs.replica_of(1)
        assert keeper_replica is not None
        c0 = keeper_replica.get_attr("heartbeat_3", "heartbeat")
        t_restart = time.time_ns()
        restarted = AgentProc(
            "heartbeat", 3, "gossip", 0, "rate_hz=1000", quiet, "join_timeout=5", *net(free_port())
        )
        procs.append(restarted)
        restarted.wait_ready()
        wait_until(lambda: sum(ts > t_restart for _, ts in seen) >= 500, 20, "new writes")
        new = [v for v, ts in seen if ts > t_restart]
        assert new[0] == c0 + 1, (
            f"the first {new[0] - c0 - 1} writes after the restart did not arrive"
        )
        assert new == list(range(c0 + 1, c0 + 1 + len(new)))
    finally:
        obs.close()
