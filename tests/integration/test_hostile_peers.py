"""Agent processes on real Zenoh sessions against an outside peer that publishes on the
graph's keys, a hung agent, and pydsr's copy-edit-writeback across processes."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import sys
import time
from typing import Any

import msgpack
import numpy as np
import pytest

from dsr import ValueType, wire
from dsr._ops import KIND_A, KIND_B, KIND_G, KIND_N, EdgeAttrOp, GraveOp, NodeAttrOp, NodeOp, Op
from dsr.model import Attribute
from dsr.registry import default_registry
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import free_port, loopback_settings, wait_until
from tests.integration.procs import ROOT, AgentProc, Observer, reap

pytestmark = pytest.mark.slow
REG = default_registry()
EVIL = 666


def start(procs: list[AgentProc], kind: str, aid: int, port: int, *sets: str) -> AgentProc:
    p = AgentProc(kind, aid, "lab", port, "join_timeout=1", *sets)
    procs.append(p)
    p.wait_ready()
    return p


def cortex(port: int, *args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    return subprocess.run(
        [sys.executable, "-m", "agents.cli", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


def at(value: Any, vtype: ValueType, hlc: int) -> Attribute:
    return Attribute(value, vtype, hlc, EVIL, hlc)


def test_an_outside_peer_cannot_break_the_graph(procs: list[AgentProc]) -> None:
    port = free_port()
    a = start(procs, "heartbeat", 1, port, "seed_world=kinova_table", "rate_hz=20")
    b = start(procs, "heartbeat", 2, port, "rate_hz=20")
    obs = Observer("lab", port)
    s = open_session(loopback_settings(port))  # the outside peer: raw Zenoh, no replica
    replies: list[bytes] = []
    sub = s.declare_subscriber("cortex/lab/to/999/*", lambda x: replies.append(b""))
    try:
        obs.graph.join(timeout=10)
        g = obs.graph
        gid, root, cam = g.id_of("gripper"), g.id_of("root"), g.id_of("camera")
        pose_key = (g.rt.parent_of("gripper"), gid, "RT")
        now = time.time_ns()
        attacks: list[list[Op]] = [
            [NodeAttrOp(KIND_A, gid, "color", at("end", ValueType.STRING, (1 << 64) - 1))],
            [
                NodeAttrOp(
                    KIND_A,
                    gid,
                    "color",
                    at("later", ValueType.STRING, now + 10 * 365 * 86400 * 10**9),
                )
            ],
            [
                EdgeAttrOp(
                    KIND_B,
                    pose_key,
                    "rt_translation",
                    at(np.array([np.nan, 0, 0], np.float32), ValueType.FLOAT_VEC, now),
                )
            ],
            [
                EdgeAttrOp(
                    KIND_B,
                    pose_key,
                    "rt_rotation_euler_xyz",
                    at(np.zeros(100, np.float32), ValueType.FLOAT_VEC, now),
                )
            ],
            [NodeOp(KIND_N, EVIL << 32 | 1, "ship", "spaceship", EVIL, now, EVIL)],
            [NodeOp(KIND_N, cam, "not_a_camera", "rgbd", EVIL, now, EVIL)],
            [NodeOp(KIND_N, EVIL << 32 | 2, "gripper", "transform", EVIL, 1, EVIL)],
            [GraveOp(KIND_G, root, now, EVIL)],
            [NodeAttrOp(KIND_A, gid, "blob", at(b"\0" * (2 << 20), ValueType.BYTES, now))],
        ]
        mine = f"cortex/lab/all/{EVIL}"
        frames = [(mine, b"\x00" + wire.encode_deltas([ops], EVIL, REG)) for ops in attacks]
        # an all-zero digest from an agent that is not alive: nobody may answer it
        zero = wire.encode(wire.MsgKind.DIGEST, 999, REG, wire.encode_digest([0] * 256, 0))
        frames.append(("cortex/lab/all/999", b"\x00" + zero))
        # a 1 MB node name and a message nested 100,000 levels deep
        huge = msgpack.packb(
            [
                wire.VERSION,
                0,
                EVIL,
                REG.codebook_id,
                [[KIND_N, EVIL << 32 | 3, "n" * (1 << 20), "object", EVIL, now, EVIL]],
            ]
        )
        frames += [(mine, b"\x00" + huge), (mine, b"\x00" + b"\x91" * 100_000 + b"\x00")]
        # a write in agent 1's name, put on the outside peer's own key
        as_one = Attribute("forged", ValueType.STRING, now, 1, now)
        forged = NodeAttrOp(KIND_A, gid, "note", as_one)
        frames.append((mine, b"\x00" + wire.encode_deltas([[forged]], 1, REG)))

        def refused(p: AgentProc) -> int:
            return sum("refused" in line for line in p.stderr)

        marks = (
            "not a live peer",
            "not a graph message",
            "a message of agent 1 on agent 666's key",
        )

        def all_seen(p: AgentProc) -> bool:  # every frame was handled (they come in order)
            return refused(p) >= 9 and all(any(m in ln for ln in p.stderr) for m in marks)

        for _ in range(20):  # a new session's first puts may reach nobody: repeat, bounded
            for key, f in frames:
                s.put(key, f)
            try:
                wait_until(lambda: all_seen(a) and all_seen(b), 2.0, "refusals")
                break
            except AssertionError:
                continue
        assert all_seen(a) and all_seen(b), "".join(a.stderr[-20:])
        assert a.proc.poll() is None and b.proc.poll() is None
        assert all(len(line) < 400 for p in (a, b) for line in p.stderr)
        assert sum(len(line) for line in a.stderr) < 20_000

        res = cortex(port, "graph", "set", "gripper", "color", "after", "--graph", "lab")
        assert res.returncode == 0, res.stderr
        c = start(procs, "idle", 3, port)  # a later joiner gets its presence node

        def healthy(aid: int) -> bool:
            r = obs.replica_of(aid)
            return (
                r is not None
                and r.get_node("gripper").get("color") == "after"
                and r.has_node("agent_3")
            )

        for aid in (1, 2, 3):
            wait_until(functools.partial(healthy, aid), 20, f"agent {aid}'s replica")
            r = obs.replica_of(aid)
            assert r is not None
            assert r.id_of("gripper") == gid and r.name_of(cam) == "camera"
            assert r.has_node("root") and not r.has_node("ship")
            assert np.isfinite(r.rt.world_pose("camera")).all()
            assert "blob" not in r.get_node("gripper").attrs
            assert "note" not in r.get_node("gripper").attrs
            assert r.clock.last < time.time_ns() + 10**9
        assert c.proc.poll() is None
        assert replies == []  # nobody answered the spoofed digest
    finally:
        sub.undeclare()
        s.close()
        obs.close()


def test_a_stopped_agent_delays_no_newcomer(procs: list[AgentProc]) -> None:
    port = free_port()
    first = start(procs, "heartbeat", 1, port, "seed_world=kinova_table", "rate_hz=5")
    start(procs, "heartbeat", 2, port, "rate_hz=5")
    start(procs, "idle", 3, port)
    first.proc.send_signal(signal.SIGSTOP)  # it holds the rendezvous port
    try:
        # bounded: before, the command failed after 10.6 s (its session's close alone waited
        # 10 s for the stopped peer's handshake)
        dump = cortex(port, "graph", "dump", "--graph", "lab", "--timeout", "3", timeout=9)
        assert dump.returncode == 0, dump.stderr
        assert '"camera"' in dump.stdout
        late = start(procs, "idle", 4, port)
        assert late.proc.poll() is None
    finally:
        first.proc.send_signal(signal.SIGCONT)


PYDSR_WRITER = """
import sys
from pydsr import Attribute, DSRGraph, Node
g = DSRGraph(0, "lab", 40)
names = [f"thing_{i}" for i in range(10)]
for n in names:
    node = Node(40, "object", n)
    node.attrs["color"] = Attribute("red", 40)
    assert g.insert_node(node) is not None
for k in range(int(sys.argv[1])):
    for n in names:
        copy = g.get_node(n)          # copy, edit one attribute, write back
        copy.attrs[f"a{k}"] = Attribute(k, 40)
        assert g.update_node(copy)
print("done", flush=True)
import time; time.sleep(60)
"""


def test_thousands_of_pydsr_writebacks_reach_every_replica(procs: list[AgentProc]) -> None:
    port = free_port()
    start(procs, "heartbeat", 1, port, "seed_world=kinova_table", "rate_hz=5")
    start(procs, "idle", 2, port)
    per_node = 200  # 10 nodes x 200 write-backs = 2,000 attributes
    env = {
        **os.environ,
        "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}",
        "PYTHONUNBUFFERED": "1",
    }
    writer = subprocess.Popen(
        [sys.executable, "-c", PYDSR_WRITER, str(per_node)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    obs = Observer("lab", port)
    try:
        assert writer.stdout is not None
        line = writer.stdout.readline()
        assert line.strip() == "done", writer.stderr.read() if writer.stderr else ""
        want = {"color", *(f"a{k}" for k in range(per_node))}

        def complete(aid: int) -> bool:
            r = obs.replica_of(aid)
            if r is None:
                return False
            for i in range(10):
                node = r.find_node(f"thing_{i}")
                if node is None or set(node.attrs) != want:
                    return False
            return all(r.get_attr("thing_3", f"a{k}") == k for k in range(per_node))

        for aid in (1, 2, 40):
            wait_until(functools.partial(complete, aid), 30, f"every attribute on agent {aid}")
    finally:
        reap(writer, kill=False)
        obs.close()
