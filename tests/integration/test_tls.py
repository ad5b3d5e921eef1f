"""The certificates `cortex certs` makes, on Zenoh's own TLS with mutual authentication.

Real Zenoh sessions on loopback: a peer whose certificate the lab CA signed connects and its
samples arrive; one from another CA's, or one with no certificate, cannot connect (Zenoh's
open fails at its connect timeout).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cryptography")

import zenoh

from agents import certs
from dsr.zenoh.testing import free_port

CONNECT_TIMEOUT_MS = 1500


def _config(
    d: Path, me: str | None, *, listen: str | None = None, connect: str | None = None
) -> Any:
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        c.insert_json5("listen/endpoints", json.dumps([listen]))
    if connect:
        c.insert_json5("connect/endpoints", json.dumps([connect]))
        c.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
        c.insert_json5("connect/exit_on_failure", "true")
    tls: dict[str, Any] = {"root_ca_certificate": str(d / "ca.crt")}
    if me is not None:
        tls |= {
            "enable_mtls": True,
            "listen_private_key": str(d / f"{me}.key"),
            "listen_certificate": str(d / f"{me}.crt"),
            "connect_private_key": str(d / f"{me}.key"),
            "connect_certificate": str(d / f"{me}.crt"),
        }
    c.insert_json5("transport/link/tls", json.dumps(tls))
    return c


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[Path, str, Any]]:
    """A lab CA, a listening peer with its certificate, and its endpoint."""
    d = tmp_path / "lab"
    certs.init_ca(d)
    certs.issue(d, "robot", dns=["localhost"], ips=["127.0.0.1"])
    certs.issue(d, "workstation")
    endpoint = f"tls/localhost:{free_port()}"
    robot: Any = zenoh.open(_config(d, "robot", listen=endpoint))
    yield d, endpoint, robot
    robot.close()


def test_a_peer_with_a_lab_certificate_connects_and_is_heard(
    lab: tuple[Path, str, Any],
) -> None:
    d, endpoint, robot = lab
    got = threading.Event()
    sub: Any = robot.declare_subscriber("lab/**", lambda s: got.set())
    ws: Any = zenoh.open(_config(d, "workstation", connect=endpoint))
    try:
        assert list(ws.info.peers_zid()) == [robot.info.zid()]
        pub = ws.declare_publisher("lab/hello")
        for _ in range(50):  # (bounded: until the subscription has reached the workstation)
            pub.put(b"hi")
            if got.wait(0.1):
                break
        assert got.is_set()
    finally:
        sub.undeclare()
        ws.close()


def test_another_labs_certificate_cannot_connect(
    lab: tuple[Path, str, Any], tmp_path: Path
) -> None:
    _, endpoint, robot = lab
    other = tmp_path / "other"
    certs.init_ca(other)
    certs.issue(other, "intruder")
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_config(other, "intruder", connect=endpoint))
    assert list(robot.info.peers_zid()) == []


def test_a_peer_without_a_certificate_cannot_connect(
    lab: tuple[Path, str, Any],
) -> None:
    d, endpoint, robot = lab
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(_config(d, None, connect=endpoint))  # (it trusts the CA, shows nothing)
    assert list(robot.info.peers_zid()) == []
