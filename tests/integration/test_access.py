"""Write rights per certificate: a router with the access control a launch file gives.

Real Zenoh sessions on loopback, TLS with mutual authentication: the replicas of agents 2 and
3 replicate through the router as usual; agent 3's certificate cannot put on agent 2's keys
(nothing reaches anyone), nor write as agent 2 on its own key (the replica refuses it); a
reader's certificate reads the graph and can change nothing.
"""

from __future__ import annotations

import os
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cryptography")

from agents import certs
from agents.launch import load_launch
from agents.launch.access import access_control
from dsr import Graph, wire
from dsr._ops import KIND_A, NodeAttrOp
from dsr.model import Attribute
from dsr.values import ValueType
from dsr.zenoh.session import TlsFiles, ZenohSettings, open_session
from dsr.zenoh.testing import free_port, wait_until
from dsr.zenoh.transport import ZenohTransport
from tests.integration.procs import ROOT, reap


def _lab(d: Path, port: int) -> Path:
    ca = d / "tls"
    certs.init_ca(ca)
    certs.issue(ca, "robot", ips=["127.0.0.1"])
    for name in ("arm", "beat", "viewer"):
        certs.issue(ca, name)
    file = d / "lab.toml"
    file.write_text(
        f"""graph = "acl"
[tls]
dir = "tls"
readers = ["viewer"]

[hosts.robot]
router = {{ listen = ["tls/127.0.0.1:{port}"] }}

[[agents]]
host = "robot"
kind = "idle"
id = 2
name = "arm"

[[agents]]
host = "robot"
kind = "heartbeat"
id = 3
name = "beat"
"""
    )
    return file


class Lab:
    """The lab's router in this process, or (``router_proc``) as ``cortex router``."""

    def __init__(self, d: Path, router_proc: bool = False) -> None:
        self.port = free_port()
        self.d = d
        self.file = _lab(d, self.port)
        self.launch = load_launch(self.file)
        self.open: list[Any] = []
        self.sessions: dict[int, Any] = {}
        self.router: Any = RouterProc(self) if router_proc else None
        if self.router is None:
            self.router = self._session("robot", "router", access_control(self.launch))

    def _session(self, name: str, mode: str = "client", acl: Any = None) -> Any:
        t = self.d / "tls"
        s = open_session(
            ZenohSettings(
                mode=mode,
                listen=(f"tls/127.0.0.1:{self.port}",) if mode == "router" else (),
                connect=() if mode == "router" else (f"tls/127.0.0.1:{self.port}",),
                rendezvous=None,
                tls=TlsFiles(str(t / "ca.crt"), str(t / f"{name}.crt"), str(t / f"{name}.key")),
                extra={"access_control": acl} if acl else {},
            )
        )
        self.open.append(s)
        return s

    def replica(self, name: str, agent: int, presence: bool = True) -> Graph:
        s = self.sessions[agent] = self._session(name)
        g = Graph(agent, "acl", transport=ZenohTransport(s, "acl", presence=presence))
        self.open.insert(0, g)
        return g

    def close(self) -> None:
        for x in self.open:
            x.close()
        if isinstance(self.router, RouterProc):
            self.router.close()


class RouterProc:
    """``cortex router --access-from`` the lab's file: its stderr lines kept in ``log``."""

    def __init__(self, lab: Lab) -> None:
        from agents.launch.plan import router_argv

        self.proc = subprocess.Popen(
            router_argv(lab.launch, "robot"), cwd=ROOT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.log: list[str] = []
        self._err = threading.Thread(target=self._read_err, daemon=True)
        self._err.start()
        assert self.proc.stdout is not None
        ready = self.proc.stdout.readline()  # (bounded: the router exits on any error)
        assert '"ready"' in ready, f"cortex router did not start: {ready!r} {self.log}"

    def _read_err(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.log.append(line)

    def refusals(self) -> list[str]:
        return [line for line in list(self.log) if "access refused" in line]

    def close(self) -> None:
        reap(self.proc, kill=False)
        self._err.join(timeout=5)


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[Lab]:
    lab = Lab(tmp_path)
    try:
        yield lab
    finally:
        lab.close()


def _forged(g: Graph, node: str, writer: int, sender: int | None = None) -> bytes:
    """A delta of ``sender`` (default: ``writer``) with a write in ``writer``'s name."""
    now = time.time_ns()
    a = Attribute("forged", ValueType.STRING, now, writer, now)
    op = NodeAttrOp(KIND_A, g.id_of(node), "note", a)
    return b"\x00" + wire.encode_deltas([[op]], writer if sender is None else sender, g.registry)


def test_agents_replicate_through_a_router_that_enforces_write_rights(lab: Lab) -> None:
    arm = lab.replica("arm", 2)
    arm.insert_node("object", "cube")
    beat = lab.replica("beat", 3)
    beat.join(timeout=10)
    assert beat.has_node("cube")
    beat.set_attr("cube", "seen", 1)
    wait_until(lambda: arm.get_attr("cube", "seen", None) == 1, 10, "agent 3's write at agent 2")
    arm.set_attr("cube", "seen", 2)
    wait_until(lambda: beat.get_attr("cube", "seen", None) == 2, 10, "agent 2's write at agent 3")
    wait_until(lambda: {2, 3} <= set(arm.transport.peers()) | {2}, 10, "the liveliness tokens")


def test_a_certificate_cannot_write_as_another_agent(lab: Lab) -> None:
    arm = lab.replica("arm", 2)
    arm.insert_node("object", "cube")
    beat = lab.replica("beat", 3)
    beat.join(timeout=10)
    viewer = lab.replica("viewer", 2**31 + 5, presence=False)
    viewer.join(timeout=10, reach=False)
    heard: list[str] = []
    raw = lab._session("viewer")
    sub = raw.declare_subscriber("cortex/acl/**", lambda s: heard.append(str(s.key_expr)))
    # agent 3's certificate, putting on agent 2's key (a delta in agent 2's name) and on
    # agent 2's directed key: the router lets neither through
    s3 = lab.sessions[3]
    for _ in range(20):
        s3.put("cortex/acl/all/2", _forged(beat, "cube", 2))
        s3.put("cortex/acl/to/2/2", _forged(beat, "cube", 2))
        # ... and on its own key, a write in agent 2's name: it passes, the replicas refuse it
        s3.put("cortex/acl/all/3", _forged(beat, "cube", 2, sender=3))
        time.sleep(0.02)
    beat.set_attr("cube", "marker", 1)  # (a real write after them all: once it is there, they are)
    wait_until(lambda: arm.get_attr("cube", "marker", None) == 1, 10, "agent 3's own write")
    wait_until(lambda: viewer.get_attr("cube", "marker", None) == 1, 10, "the viewer reads it")
    assert arm.get_attr("cube", "note", None) is None
    assert viewer.get_attr("cube", "note", None) is None
    assert "cortex/acl/all/2" not in heard and "cortex/acl/to/2/2" not in heard
    assert "cortex/acl/all/3" in heard
    assert arm.stats()["rejected"] >= 1
    sub.undeclare()


def test_the_router_logs_each_refusal_naming_the_certificate(tmp_path: Path) -> None:
    """``cortex router`` as a process: while agents replicate it logs no refusal; agent 3's
    certificate putting on agent 2's keys is logged, naming the certificate and the key, the
    first of each kind at once."""
    lab = Lab(tmp_path, router_proc=True)
    try:
        arm = lab.replica("arm", 2)
        arm.insert_node("object", "cube")
        beat = lab.replica("beat", 3)
        beat.join(timeout=10)
        beat.set_attr("cube", "seen", 1)
        wait_until(lambda: arm.get_attr("cube", "seen", None) == 1, 10, "agent 3's write")
        assert lab.router.refusals() == []
        s3 = lab.sessions[3]
        for _ in range(5):
            s3.put("cortex/acl/all/2", _forged(beat, "cube", 2))
            s3.put("cortex/acl/to/2/2", _forged(beat, "cube", 2))

        def logged() -> bool:
            text = "".join(lab.router.refusals())
            return all(
                f"certificate 'beat' (zid {str(s3.info.zid())[:8]}) may not Put on {key}" in text
                for key in ("cortex/acl/all/2", "cortex/acl/to/2/2")
            )

        wait_until(logged, 10, "the router's refusal lines")
        assert len(lab.router.refusals()) == 2, lab.router.refusals()  # (repeats: counted)
        assert arm.get_attr("cube", "note", None) is None
    finally:
        lab.close()


def test_a_reader_can_change_nothing(lab: Lab) -> None:
    arm = lab.replica("arm", 2)
    arm.insert_node("object", "cube")
    viewer = lab.replica("viewer", 7, presence=True)  # (it tries to be an agent, too)
    viewer.join(timeout=10, reach=False)
    assert viewer.has_node("cube")  # it reads
    viewer.set_attr("cube", "note", "from the viewer")
    viewer.insert_node("object", "ghost")
    arm.set_attr("cube", "marker", 1)
    wait_until(lambda: viewer.get_attr("cube", "marker", None) == 1, 10, "agent 2's write")
    time_out = time.monotonic() + 1.0
    while time.monotonic() < time_out:  # (bounded: nothing may arrive, so nothing to await)
        assert arm.get_attr("cube", "note", None) is None
        assert not arm.has_node("ghost")
        time.sleep(0.05)
    assert 7 not in arm.transport.peers()  # its liveliness token was refused too


def test_two_routers_joined_by_a_backbone_relay_under_write_rights(tmp_path: Path) -> None:
    """The larger lab's shape: agent 2 behind the cell's router, agent 3 behind the
    building's, which dials the cell's; each router enforces the same rights."""
    ca = tmp_path / "tls"
    certs.init_ca(ca)
    for name in ("cell", "building"):
        certs.issue(ca, name, ips=["127.0.0.1"])
    for name in ("arm", "beat"):
        certs.issue(ca, name)
    p1, p2 = free_port(), free_port()
    file = tmp_path / "lab.toml"
    file.write_text(
        f"""graph = "acl"
[tls]
dir = "tls"
[hosts.cell]
router = {{ listen = ["tls/127.0.0.1:{p1}"] }}
[hosts.building]
router = {{ listen = ["tls/127.0.0.1:{p2}"], connect = ["tls/127.0.0.1:{p1}"] }}
[[agents]]
host = "cell"
kind = "idle"
id = 2
name = "arm"
[[agents]]
host = "building"
kind = "heartbeat"
id = 3
name = "beat"
"""
    )
    acl = access_control(load_launch(file))
    opened: list[Any] = []

    def session(name: str, mode: str, listen: int | None, connect: int | None) -> Any:
        s = open_session(
            ZenohSettings(
                mode=mode,
                listen=(f"tls/127.0.0.1:{listen}",) if listen else (),
                connect=(f"tls/127.0.0.1:{connect}",) if connect else (),
                rendezvous=None,
                tls=TlsFiles(str(ca / "ca.crt"), str(ca / f"{name}.crt"), str(ca / f"{name}.key")),
                extra={"access_control": acl} if mode == "router" else {},
            )
        )
        opened.insert(0, s)
        return s

    try:
        session("cell", "router", p1, None)
        session("building", "router", p2, p1)
        arm = Graph(2, "acl", transport=ZenohTransport(session("arm", "client", None, p1), "acl"))
        opened.insert(0, arm)
        arm.insert_node("object", "cube")
        beat = Graph(3, "acl", transport=ZenohTransport(session("beat", "client", None, p2), "acl"))
        opened.insert(0, beat)
        beat.join(timeout=10)
        assert beat.has_node("cube")
        beat.set_attr("cube", "seen", 3)
        wait_until(lambda: arm.get_attr("cube", "seen", None) == 3, 10, "across the backbone")
        arm.set_attr("cube", "seen", 2)
        wait_until(lambda: beat.get_attr("cube", "seen", None) == 2, 10, "and back")
    finally:
        for x in opened:
            x.close()
