"""Asking the network who is alive, from a session opened a moment ago.

Zenoh dials a session's endpoints in the background: right after ``open`` a session that is
about to reach a live replica has no link yet. Discovery must wait for that link (and only
when someone listens where the session dials), or a restarted agent takes itself for the
first one and seeds the graph from its file over the live values.
"""

from __future__ import annotations

from dsr import Graph
from dsr.zenoh.links import linked, wait_linked
from dsr.zenoh.session import ZenohSettings, open_session
from dsr.zenoh.testing import free_port, loopback_settings
from dsr.zenoh.transport import ZenohTransport


def test_a_fresh_session_finds_the_live_replica_every_time() -> None:
    port = free_port()
    live_session = open_session(loopback_settings(port))
    live = Graph(1, "disc", transport=ZenohTransport(live_session, "disc"))
    try:
        for _ in range(20):
            s = open_session(loopback_settings(port))
            t = ZenohTransport(s, "disc")
            try:
                assert t.discover_peers(10.0) == {1}
            finally:
                t.close()
                s.close()
    finally:
        live.close()
        live_session.close()


def test_nobody_to_dial_means_alone_at_once() -> None:
    """With nobody listening at any endpoint it dials, the session does not wait for a
    link: a timeout far beyond the test's own would otherwise show."""
    s = open_session(ZenohSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    lone = open_session(
        ZenohSettings(
            listen=(f"tcp/127.0.0.1:{free_port()}",),
            connect=(f"tcp/127.0.0.1:{free_port()}",),
        )
    )
    try:
        assert not wait_linked(s, 3600.0)  # dials nothing
        assert not wait_linked(lone, 3600.0)  # dials a port where nobody listens
        t = ZenohTransport(lone, "disc")
        try:
            assert t.discover_peers(3600.0) == frozenset()
        finally:
            t.close()
    finally:
        s.close()
        lone.close()


def test_a_listener_there_is_waited_for_until_linked() -> None:
    port = free_port()
    there = open_session(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        s = open_session(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",)))
        try:
            assert wait_linked(s, 30.0)
            assert linked(s)
        finally:
            s.close()
    finally:
        there.close()
