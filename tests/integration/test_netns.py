"""Two "machines": network namespaces joined by a veth pair, agents configured with explicit
endpoints (no rendezvous, no multicast). Needs root and iproute2; skipped otherwise."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator

import pytest

from tests.integration.procs import ROOT, reap

pytestmark = pytest.mark.slow

SUBNET = "10.231.77"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture
def hosts() -> Iterator[tuple[str, str]]:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    a, b = f"cortex_a{os.getpid()}", f"cortex_b{os.getpid()}"
    try:
        _ip("netns", "add", a)
        _ip("netns", "add", b)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create network namespaces here: {exc.stderr!r}")
    try:
        _ip("link", "add", f"va{os.getpid()}", "type", "veth", "peer", "name", f"vb{os.getpid()}")
        _ip("link", "set", f"va{os.getpid()}", "netns", a)
        _ip("link", "set", f"vb{os.getpid()}", "netns", b)
        for ns, dev, addr in ((a, f"va{os.getpid()}", 1), (b, f"vb{os.getpid()}", 2)):
            _ip("-n", ns, "addr", "add", f"{SUBNET}.{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield a, b
    finally:
        for ns in (a, b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _cortex(ns: str, env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, "-m", "agents.cli", *args],
        cwd=ROOT,
        env={**os.environ, **env},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_agents_on_two_hosts_meet_through_configured_endpoints(hosts: tuple[str, str]) -> None:
    ns_a, ns_b = hosts
    listen = {"CORTEX_ZENOH_LISTEN": f"tcp/{SUBNET}.1:7447", "CORTEX_ZENOH_RENDEZVOUS": ""}
    connect = {
        "CORTEX_ZENOH_LISTEN": f"tcp/{SUBNET}.2:7447",
        "CORTEX_ZENOH_CONNECT": f"tcp/{SUBNET}.1:7447",
        "CORTEX_ZENOH_RENDEZVOUS": "",
    }
    a = _cortex(
        ns_a,
        listen,
        "agent",
        "run",
        "heartbeat",
        "--id",
        "1",
        "--graph",
        "two_hosts",
        "--set",
        "join_timeout=0.3",
        "--set",
        "seed_world=kinova_table",
    )
    b = None
    try:
        assert a.stdout is not None
        assert json.loads(a.stdout.readline())["event"] == "ready"
        b = _cortex(
            ns_b,
            connect,
            "agent",
            "run",
            "idle",
            "--id",
            "2",
            "--graph",
            "two_hosts",
            "--set",
            "join_timeout=10",
            "--set",
            "alone=fail",
        )
        assert b.stdout is not None
        assert json.loads(b.stdout.readline())["event"] == "ready"
        show = subprocess.run(
            [
                "ip",
                "netns",
                "exec",
                ns_b,
                sys.executable,
                "-m",
                "agents.cli",
                "agents",
                "--graph",
                "two_hosts",
                "--json",
                "--timeout",
                "10",
            ],
            cwd=ROOT,
            env={**os.environ, **{**connect, "CORTEX_ZENOH_LISTEN": ""}},
            capture_output=True,
            text=True,
            timeout=60,
            stdin=subprocess.DEVNULL,
        )
        assert show.returncode == 0, show.stderr
        rows = json.loads(show.stdout)
        assert {(r["agent_id"], r["alive"]) for r in rows} == {(1, True), (2, True)}
    finally:
        for p in (a, b):
            if p is not None:
                reap(p, kill=False)
