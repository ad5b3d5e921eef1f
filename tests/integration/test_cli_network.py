"""The network commands of the CLI, as a user runs them against live agent processes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dsr.zenoh.testing import free_port, wait_until
from tests.integration.procs import ROOT, AgentProc, Observer, reap

pytestmark = pytest.mark.slow


@pytest.fixture
def lab() -> Iterator[tuple[int, AgentProc]]:
    port = free_port()
    a = AgentProc(
        "heartbeat", 1, "lab", port, "join_timeout=0.5", "seed_world=kinova_table", "rate_hz=5"
    )
    a.wait_ready()
    yield port, a
    a.stop()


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


def test_graph_show_dump_and_agents(lab: tuple[int, AgentProc]) -> None:
    port, _ = lab
    show = cortex(port, "graph", "show", "--graph", "lab")
    assert show.returncode == 0, show.stderr
    assert "camera (rgbd" in show.stdout and "agent_1 (agent" in show.stdout
    dump = cortex(port, "graph", "dump", "--graph", "lab")
    world = json.loads(dump.stdout)
    names = {s["name"] for s in world["DSRModel"]["symbols"].values()}
    assert {"root", "camera", "heartbeat_1"} <= names
    agents = cortex(port, "agents", "--graph", "lab", "--json")
    rows = json.loads(agents.stdout)
    assert [(r["agent_id"], r["name"], r["alive"]) for r in rows] == [(1, "heartbeat", True)]


def test_graph_set_and_watch(lab: tuple[int, AgentProc]) -> None:
    port, _ = lab
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    watcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "graph",
            "watch",
            "--graph",
            "lab",
            "--json",
            "--count",
            "10",  # (two seconds of the keeper's 5 Hz heartbeat)
            "--seconds",
            "30",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    try:
        res = cortex(port, "graph", "set", "gripper", "color", "orange", "--graph", "lab")
        assert res.returncode == 0, res.stderr
        obs = Observer("lab", port)
        try:
            wait_until(
                lambda: (
                    (g := obs.replica_of(1)) is not None
                    and g.get_node("gripper").get("color") == "orange"
                ),
                10,
                "the set value",
            )
        finally:
            obs.close()
        out, _ = watcher.communicate(timeout=60)
    finally:
        reap(watcher)
    events = [json.loads(line) for line in out.splitlines() if line.strip()]
    assert any(
        e["kind"] == "update_node_attr" and e.get("name") == "heartbeat_1" and e["agent_id"] == 1
        for e in events
    )
    bad = cortex(port, "graph", "set", "gripper", "pos_x", "not-a-number", "--graph", "lab")
    assert bad.returncode == 2 and "pos_x" in bad.stderr


def test_graph_load_seeds_a_new_graph(tmp_path: Path) -> None:
    port = free_port()
    keeper = AgentProc("idle", 1, "fresh", port, "join_timeout=0.3")
    keeper.wait_ready()
    try:
        res = cortex(port, "graph", "load", "kinova_table", "--graph", "fresh", "--timeout", "1")
        assert res.returncode == 2 and "does not exist" in res.stderr  # a name is not a path
        from dsr.world import packaged_worlds

        res = cortex(
            port,
            "graph",
            "load",
            str(packaged_worlds()["kinova_table"]),
            "--graph",
            "fresh",
            "--timeout",
            "1",
        )
        assert res.returncode == 0, res.stderr
        obs = Observer("fresh", port)
        try:
            wait_until(
                lambda: (g := obs.replica_of(1)) is not None and g.has_node("camera"),
                10,
                "the loaded world at the keeper",
            )
        finally:
            obs.close()
    finally:
        keeper.stop()


def test_nobody_there_is_a_clear_error() -> None:
    res = cortex(free_port(), "graph", "show", "--graph", "void", "--timeout", "0.3")
    assert res.returncode == 2 and "no live replica of graph 'void'" in res.stderr


def test_router_runs_from_the_wheel_and_clients_meet_through_it() -> None:
    port = free_port()
    env = {**os.environ}
    router = subprocess.Popen(
        [sys.executable, "-m", "agents.cli", "router", "--listen", f"tcp/127.0.0.1:{port}"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
    )
    try:
        assert router.stdout is not None
        ready = json.loads(router.stdout.readline())
        assert ready["event"] == "ready"
        client = [
            "zenoh.mode=client",
            f'zenoh.connect=["tcp/127.0.0.1:{port}"]',
            'zenoh.rendezvous=""',
        ]
        a = AgentProc("heartbeat", 1, "routed", free_port(), "join_timeout=0.3", *client)
        b = AgentProc("idle", 2, "routed", free_port(), "join_timeout=5", *client)
        try:
            a.wait_ready()
            b.wait_ready()
            res = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "agents.cli",
                    "graph",
                    "show",
                    "--graph",
                    "routed",
                    *[arg for c in client for arg in ("--set", c)],
                ],
                cwd=ROOT,
                capture_output=True,
                text=True,
                timeout=60,
                stdin=subprocess.DEVNULL,
            )
            assert res.returncode == 0, res.stderr
            assert "heartbeat_1" in res.stdout and "agent_2" in res.stdout
        finally:
            a.stop()
            b.stop()
    finally:
        reap(router, kill=False)


def test_missions_from_the_command_line_reach_the_mission_manager() -> None:
    port = free_port()
    keeper = AgentProc(
        "mission-manager",
        1,
        "lab",
        port,
        "join_timeout=0.5",
        "seed_world=kinova_table",
        "rate_hz=20",
    )
    try:
        keeper.wait_ready()
        env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}

        def mission(*args: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "agents.cli",
                    "mission",
                    *args,
                    "--graph",
                    "lab",
                    "--timeout",
                    "10",
                ],
                cwd=ROOT,
                env=env,
                capture_output=True,
                text=True,
                timeout=60,
                stdin=subprocess.DEVNULL,
            )

        res = mission("set", "look", "at", "table")
        assert res.returncode == 0 and res.stdout.strip() == "active: look at table", res.stderr
        shown = json.loads(mission("show", "--json").stdout)
        assert shown["intention"] == "look at table"
        bad = mission("set", "pick", "unicorn")
        assert bad.returncode == 1 and "refused: no node 'unicorn'" in bad.stdout
        done = mission("clear")
        assert done.returncode == 0 and done.stdout.strip() == "idle"
        hist = json.loads(mission("history", "--json").stdout)
        assert [(h["text"], h["outcome"]) for h in hist] == [("look at table", "cancelled")]
        every = mission("every", "30s", "look at table")
        assert every.returncode == 0 and every.stdout.strip() == "every 30 s: look at table"
        assert mission("every").stdout.strip() == "every 30 s: look at table"
        assert mission("every", "off").stdout.strip() == ""
        bad = mission("every", "soon", "go home")
        assert bad.returncode != 0 and "not a period" in bad.stderr
    finally:
        keeper.stop()


def test_what_a_command_wrote_reaches_a_peer_that_missed_its_delta() -> None:
    """A writing command's replica is a live peer while it lingers, so the anti-entropy it
    offers is answered: an entry whose delta never left it still reaches the agents."""
    from agents import inspect as ins
    from agents.config import load_config
    from dsr import Graph

    port = free_port()
    live = Observer("cmd", port, presence=True)
    try:
        live.graph.insert_node("root", "world")
        cfg = load_config(env={"CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"})
        cfg["graph"] = "cmd"
        with ins.inspector(cfg, 10) as g:
            elsewhere = Graph(77)
            elsewhere.receive(g.snapshot())
            elsewhere.insert_node("cube", "ghost")
            g.receive(elsewhere.snapshot())  # (merged here alone: no delta leaves)
            ins.linger(g, timeout=20)
        assert live.graph.has_node("ghost")
    finally:
        live.close()
