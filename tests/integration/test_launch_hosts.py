"""Three hosts from one launch file, as network namespaces joined by a switch (root only).

The robot computer runs the Zenoh router, the workstation the graph's keeper and an agent
(peers dialling the router), the laptop a viewer (a client of the router); TLS with mutual
authentication on every link, from `cortex certs`. Every agent comes up alive with the same
graph; a laptop cut off long enough that its link's lease runs out heals once the cut is gone;
an agent killed with SIGKILL is restarted by its host's launcher and catches up; a
certificate of another CA cannot connect; SIGTERM to each launcher stops its host.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cryptography")

from agents import certs
from agents.consistency.hosts import NetnsHosts, netns_available
from agents.launch import load_launch
from dsr.zenoh.testing import wait_until
from tests.integration.procs import ROOT, Launcher, launch_argv

pytestmark = pytest.mark.slow

ROBOT, WORKSTATION, LAPTOP = 0, 1, 2
ROUTER = "tls/10.231.0.100:7447"


@pytest.fixture
def hosts() -> Iterator[NetnsHosts]:
    why = netns_available()
    if why:
        pytest.skip(why)
    h = NetnsHosts(2, router=True)
    try:
        yield h
    finally:
        h.close()


def _lab(d: Path) -> Path:
    ca = d / "tls"
    certs.init_ca(ca)
    certs.issue(ca, "robot", ips=["10.231.0.100"])
    for name in ("arm", "keeper", "beat", "viewer", "operator", "reader"):
        certs.issue(ca, name)
    other = d / "other-ca"
    certs.init_ca(other)
    certs.issue(other, "operator")
    file = d / "lab.toml"
    file.write_text(
        f"""graph = "lab3"

[tls]
dir = "tls"
readers = ["reader"]            # may only read
writers = {{ operator = 90 }}     # the operator's commands write as agent 90

[supervise]
fast_s = 1.0

[hosts.robot]
addresses = ["10.231.0.100"]
router = {{ listen = ["{ROUTER}"] }}

[hosts.workstation]
addresses = ["10.231.0.1"]
connect = ["{ROUTER}"]

[hosts.laptop]
addresses = ["10.231.0.2"]
mode = "client"
connect = ["{ROUTER}"]

[[agents]]
host = "robot"
kind = "heartbeat"
id = 2
name = "arm"
rate_hz = 20.0
params = {{ max_beats = 30 }}

[[agents]]
host = "workstation"
kind = "idle"
id = 1
name = "keeper"
seed_world = "kinova_table"
join_timeout = 0.5

[[agents]]
host = "workstation"
kind = "heartbeat"
id = 3
name = "beat"
rate_hz = 20.0
params = {{ max_beats = 30 }}

[[agents]]
host = "laptop"
kind = "idle"
id = 5
name = "viewer"
"""
    )
    load_launch(file)  # (it checks)
    return file


def _cli(
    hosts: NetnsHosts,
    host: int,
    d: Path,
    *args: str,
    ca: str = "tls",
    cert: str = "operator",
    agent_id: int | None = 90,
    router: str = ROUTER,
    graph: str = "lab3",
) -> Any:
    """`cortex ARGS` on ``host`` as a client of the router, with certificate ``cert`` (the
    operator's: it writes as agent 90)."""
    tls = d / ca
    argv = [sys.executable, "-m", "agents.cli", *args, "--graph", graph, "--timeout", "5"]
    sets = [] if agent_id is None else [f"agent.id={agent_id}"]
    for s in (
        *sets,
        'zenoh.mode="client"',
        f'zenoh.connect=["{router}"]',
        'zenoh.rendezvous=""',
        f'zenoh.tls.ca="{tls / "ca.crt"}"',
        f'zenoh.tls.cert="{tls / f"{cert}.crt"}"',
        f'zenoh.tls.key="{tls / f"{cert}.key"}"',
    ):
        argv += ["--set", s]
    return subprocess.run(
        hosts.wrap(host, argv),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


def _agents(hosts: NetnsHosts, host: int, d: Path) -> tuple[bool, dict[str, dict[str, Any]]]:
    """(every live replica holds the same graph, the agents by name) as ``host`` sees it."""
    p = _cli(hosts, host, d, "agents", "--json", "--digests")
    LAST[:] = [f"status {p.returncode}: {p.stdout[-1500:]} {p.stderr[-1500:]}"]
    if p.returncode not in (0, 1) or not p.stdout.strip():
        return False, {}
    rows = json.loads(p.stdout)
    return p.returncode == 0, {r["name"]: r for r in rows}


def _until(what: str, check: Any, timeout: float = 60.0) -> Any:
    """``check()`` until it returns something true (each try is a CLI run of ~1 s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = check()
        if got:
            return got
    raise AssertionError(f"not within {timeout:g} s: {what}; last seen: {LAST}")


def _terminate(launchers: dict[int, Launcher]) -> dict[int, int]:
    """SIGTERM to each launcher still running; each one's exit status."""
    statuses = {}
    for i, lp in launchers.items():
        if lp.proc.poll() is None:
            lp.proc.send_signal(signal.SIGTERM)
        try:
            statuses[i] = lp.proc.wait(timeout=30)
        finally:
            lp.close()
    return statuses


ALL = {"arm", "keeper", "beat", "viewer"}
LAST: list[str] = []  # (what the last `cortex agents` said, for a failure's message)


def test_three_hosts_from_one_launch_file(hosts: NetnsHosts, tmp_path: Path) -> None:
    file = _lab(tmp_path)
    names = {ROBOT: "robot", WORKSTATION: "workstation", LAPTOP: "laptop"}
    launchers = {i: Launcher(hosts.wrap(i, launch_argv(file, n))) for i, n in names.items()}
    try:
        for lp in launchers.values():
            lp.expect(event="all-ready")

        def converged() -> bool:
            """Within 30 s, as the laptop sees it (`cortex agents --wait`)."""
            p = _cli(hosts, LAPTOP, tmp_path, "agents", "--json", "--wait", "30", "--expect", "4")
            rows = json.loads(p.stdout) if p.stdout.strip() else []
            return p.returncode == 0 and {r["name"] for r in rows if r["alive"]} == ALL

        assert converged(), "every agent alive with the same graph"

        # another lab's certificate cannot connect to the router
        p = _cli(hosts, LAPTOP, tmp_path, "agents", "--json", ca="other-ca")
        assert p.returncode != 0 and "Unable to connect" in p.stderr, p.stderr

        # write rights: a reader's certificate changes nothing; agent 3's certificate cannot
        # write as agent 2; the operator's writes as itself
        for cert, aid in (("reader", None), ("beat", 2)):
            p = _cli(hosts, LAPTOP, tmp_path, "graph", "set", "heartbeat_3", "intrusion",
                     cert, cert=cert, agent_id=aid)  # fmt: skip
            assert "Traceback" not in p.stderr, p.stderr

        def refusals_logged() -> bool:  # (by the robot's router, under its launcher)
            text = "".join(launchers[ROBOT].log)
            return all(
                f"[robot-router] WARNING dsr.zenoh.audit: access refused: certificate {c!r}" in text
                and f"may not Put on cortex/lab3/all/{aid}" in text
                for c, aid in (("reader", ""), ("beat", "2 "))
            )

        try:
            wait_until(refusals_logged, 10, "the router's refusal of each write")
        except AssertionError:
            raise AssertionError("".join(launchers[ROBOT].log[-30:])) from None
        ok = _cli(hosts, LAPTOP, tmp_path, "graph", "set", "heartbeat_3", "checked", "yes")
        assert ok.returncode == 0, ok.stderr
        assert converged(), "every replica with the operator's write"
        dump = _cli(hosts, WORKSTATION, tmp_path, "graph", "dump")
        attrs = next(
            n["attribute"]
            for n in json.loads(dump.stdout)["DSRModel"]["symbols"].values()
            if n["name"] == "heartbeat_3"
        )
        assert attrs["checked"]["value"] == "yes"
        assert "intrusion" not in attrs

        # the laptop cut off until the router has lost it (its lease ran out), then healed
        hosts.partition([{LAPTOP}])

        def viewer_gone() -> bool:  # (its token gone, presence removes its agent node)
            _, rows = _agents(hosts, WORKSTATION, tmp_path)
            return "keeper" in rows and not rows.get("viewer", {}).get("alive")

        _until("the router lost the cut-off laptop", viewer_gone)
        set_ = _cli(hosts, WORKSTATION, tmp_path, "graph", "set", "heartbeat_3", "note", "cut")
        assert set_.returncode == 0, set_.stderr
        hosts.heal()
        assert converged(), "the laptop back, every replica the same"

        # kill -9 of an agent: its launcher restarts it and it catches up
        ws = launchers[WORKSTATION]
        beat = next(e for e in ws.seen if e["event"] == "started" and e["name"] == "beat")
        os.kill(beat["pid"], signal.SIGKILL)
        ws.expect(event="ready", name="beat", start=2)
        assert converged(), "the restarted agent caught up"
    finally:
        statuses = _terminate(launchers)
    assert statuses == {ROBOT: 0, WORKSTATION: 0, LAPTOP: 0}, statuses
    for i in names:  # nothing of the lab is left running on any host
        left = subprocess.run(
            ["ip", "netns", "pids", hosts.ns(i)], capture_output=True, text=True, check=False
        )
        assert left.stdout.split() == [], (names[i], left.stdout)


def test_the_launch_benchmark_runs(hosts: NetnsHosts, tmp_path: Path) -> None:
    """``benchmarks/bench_launch.py --quick`` prints its figures (their values are the
    benchmark's business, not this test's)."""
    hosts.close()  # (the benchmark makes its own)
    out = tmp_path / "launch.json"
    p = subprocess.run(
        [
            sys.executable,
            str(ROOT / "benchmarks" / "bench_launch.py"),
            "--quick",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    figures = {r["figure"]: r for r in json.loads(out.read_text())["figures"]}
    for label in ("plain", "TLS"):
        assert f"agent killed -> restarted and caught up, max ({label})" in figures
        assert figures[f"writes received of 200 ({label})"]["ok"] is True
    assert "TLS latency / plain latency, p50" in figures


def test_two_routers_joined_by_a_backbone(tmp_path: Path) -> None:
    """deploy/launch/two-routers.toml's shape on four hosts: the cell's router (with the arm)
    and the building's router (with the keeper) joined by a backbone link, a workstation of
    peers and a laptop client behind the building's; TLS and write rights on every link."""
    why = netns_available()
    if why:
        pytest.skip(why)
    cell, building = "tls/10.231.0.100:7447", "tls/10.231.0.1:7447"
    ca = tmp_path / "tls"
    certs.init_ca(ca)
    certs.issue(ca, "cell", ips=["10.231.0.100"])
    certs.issue(ca, "building", ips=["10.231.0.1"])
    for name in ("arm", "keeper", "beat", "viewer", "operator"):
        certs.issue(ca, name)
    file = tmp_path / "two.toml"
    file.write_text(
        f"""graph = "two"
[tls]
dir = "tls"
writers = {{ operator = 90 }}

[hosts.cell]
addresses = ["10.231.0.100"]
router = {{ listen = ["{cell}"] }}

[hosts.building]
addresses = ["10.231.0.1"]
router = {{ listen = ["{building}"], connect = ["{cell}"] }}

[hosts.workstation]
addresses = ["10.231.0.2"]
connect = ["{building}"]

[hosts.laptop]
mode = "client"
connect = ["{building}"]

[[agents]]
host = "cell"
kind = "heartbeat"
id = 2
name = "arm"
rate_hz = 20.0
params = {{ max_beats = 20 }}

[[agents]]
host = "building"
kind = "idle"
id = 1
name = "keeper"
seed_world = "kinova_table"
join_timeout = 0.5

[[agents]]
host = "workstation"
kind = "heartbeat"
id = 3
name = "beat"
rate_hz = 20.0
params = {{ max_beats = 20 }}

[[agents]]
host = "laptop"
kind = "idle"
id = 5
name = "viewer"
"""
    )
    load_launch(file)
    hosts = NetnsHosts(3, router=True)
    names = {0: "cell", 1: "building", 2: "workstation", 3: "laptop"}
    launchers: dict[int, Launcher] = {}
    try:
        launchers = {i: Launcher(hosts.wrap(i, launch_argv(file, n))) for i, n in names.items()}
        for lp in launchers.values():
            lp.expect(event="all-ready")
        p = _cli(hosts, 3, tmp_path, "agents", "--json", "--wait", "30", "--expect", "4",
                 router=building, graph="two")  # fmt: skip
        rows = json.loads(p.stdout) if p.stdout.strip() else []
        assert p.returncode == 0, p.stderr[-2000:]
        assert {r["name"] for r in rows if r["alive"]} == ALL
        # the arm's beats (behind the cell's router) reached the laptop (behind the other)
        dump = _cli(hosts, 3, tmp_path, "graph", "dump", router=building, graph="two")
        attrs = next(
            n["attribute"]
            for n in json.loads(dump.stdout)["DSRModel"]["symbols"].values()
            if n["name"] == "heartbeat_2"
        )
        assert int(attrs["heartbeat"]["value"]) >= 1  # (a world file writes it as text)
    finally:
        statuses = _terminate(launchers)
        hosts.close()
    assert statuses == dict.fromkeys(names, 0), statuses
