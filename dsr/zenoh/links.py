"""Whether a Zenoh session is linked to another Zenoh node, or may still be.

Zenoh opens a session at once and dials its ``connect`` endpoints in the background, so
just after ``open`` a session that will soon reach a live peer looks alone: a liveliness
query then ends at once with no answer, and a replica that asked "is the graph live?" would
wrongly seed its own. :func:`wait_linked` tells the two apart: it returns at once when the
session has a link, or when nothing listens at any endpoint it dials (a TCP or TLS endpoint
that refuses the connection: nobody is there); otherwise a link is forming, and it waits
for it, up to its timeout. An endpoint that cannot be probed (UDP, QUIC, a Unix socket)
counts as one where a peer may be.
"""

from __future__ import annotations

import contextlib
import socket
import time
from typing import Any

from dsr.zenoh.session import dialled

__all__ = ["linked", "wait_linked"]

PROBE_TIMEOUT_S = 0.25  # a listener accepts within a round trip; a silent host is not there
_POLL_S = 0.01


def linked(session: Any) -> bool:
    """Whether ``session`` has a transport to another Zenoh node now."""
    try:
        info = session.info
        return any(True for _ in info.peers_zid()) or any(True for _ in info.routers_zid())
    except Exception:  # noqa: BLE001 - a closed session has no links
        return False


def wait_linked(session: Any, timeout: float) -> bool:
    """Wait while a link of ``session`` may still be forming (see the module doc), up to
    ``timeout`` s; whether it has one."""
    if linked(session):
        return True
    endpoints = dialled(session)
    deadline = time.monotonic() + timeout
    if not any(_someone_at(ep, min(PROBE_TIMEOUT_S, timeout)) for ep in endpoints):
        return linked(session)
    while time.monotonic() < deadline:
        if linked(session):
            return True
        time.sleep(_POLL_S)
    return linked(session)


def _someone_at(endpoint: str, timeout: float) -> bool:
    """Whether a peer may listen at ``endpoint`` (a TCP or TLS one: it accepts a connection)."""
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        return True
    addr = rest.split("?", 1)[0].split("#", 1)[0]
    host, _, port = addr.rpartition(":")
    host = host.strip("[]")
    try:
        with contextlib.closing(socket.create_connection((host, int(port)), timeout=timeout)):
            return True
    except (OSError, ValueError):
        return False
