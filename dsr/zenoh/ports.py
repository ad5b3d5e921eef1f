"""Ports for listeners started later (a Zenoh endpoint is named by its port before it binds).

No Zenoh here: the benchmarks and the demo pick their endpoints' ports with it too.
"""

from __future__ import annotations

import random
import socket
from pathlib import Path

__all__ = ["LOWEST_PORT", "ephemeral_ports", "free_port"]

LOWEST_PORT = 10_000
""":func:`free_port` picks no port below this (where installed services listen)."""


def ephemeral_ports() -> tuple[int, int]:
    """The range of ports the kernel hands to outgoing connections and to binds of port 0,
    first and last (Linux: ``net.ipv4.ip_local_port_range``; else IANA's dynamic range)."""
    try:
        lo, hi = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(lo), int(hi)
    except (OSError, ValueError):
        return 49152, 65535


def free_port(host: str = "127.0.0.1", *, rng: random.Random | None = None) -> int:
    """A port of ``host`` free now for TCP and UDP alike, for a listener started later.

    It is drawn at random from outside :func:`ephemeral_ports`: a port the kernel picked
    (a bind of port 0) is the kind it hands next to any outgoing connection, so the sessions
    started meanwhile could take it before the listener binds it (``Address already in
    use``). Ports outside that range are taken only by explicit binds, and a random one
    rarely meets another process choosing at the same time."""
    lo, hi = ephemeral_ports()
    spans = [(a, b) for a, b in ((LOWEST_PORT, lo - 1), (hi + 1, 65535)) if a <= b]
    pick = rng or random.Random()
    size = sum(b - a + 1 for a, b in spans)
    for _ in range(256 if size else 0):
        k = pick.randrange(size)
        for a, b in spans:
            if k <= b - a:
                port = a + k
                break
            k -= b - a + 1
        if _bindable(host, port):
            return port
    with socket.socket(_family(host)) as s:  # (every port tried was taken: the kernel's)
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _bindable(host: str, port: int) -> bool:
    """Whether ``port`` of ``host`` binds now for TCP and for UDP (no SO_REUSEADDR: a port
    that a closing connection still holds counts as taken)."""
    family = _family(host)
    try:
        with socket.socket(family, socket.SOCK_STREAM) as t:
            t.bind((host, port))
        with socket.socket(family, socket.SOCK_DGRAM) as u:
            u.bind((host, port))
    except OSError:
        return False
    return True


def _family(host: str) -> socket.AddressFamily:
    return socket.AF_INET6 if ":" in host else socket.AF_INET
