"""Helpers for tests on real Zenoh sessions (loopback only, multicast off, bounded waits)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from dsr.zsession import ZenohSettings


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback_settings(port: int) -> ZenohSettings:
    """Zero-config settings meeting at our own rendezvous port, so tests never collide."""
    return ZenohSettings(rendezvous=f"tcp/127.0.0.1:{port}")


def wait_until(pred: Callable[[], bool], timeout: float = 10.0, what: str = "condition") -> None:
    """Poll ``pred`` until true; fail after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
