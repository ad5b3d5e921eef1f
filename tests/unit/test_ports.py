"""A listener's port chosen before it binds: never one the kernel may hand out meanwhile."""

from __future__ import annotations

import random
import socket

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr.zenoh.ports import LOWEST_PORT, ephemeral_ports, free_port


def test_the_kernels_range_is_read_from_the_kernel() -> None:
    lo, hi = ephemeral_ports()
    with socket.socket() as s:  # (what a bind of port 0 gets is in it)
        s.bind(("127.0.0.1", 0))
        assert lo <= s.getsockname()[1] <= hi


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32))
def test_a_free_port_lies_outside_the_range_outgoing_connections_take_and_binds(
    seed: int,
) -> None:
    lo, hi = ephemeral_ports()
    port = free_port(rng=random.Random(seed))
    assert LOWEST_PORT <= port < lo or hi < port <= 65535
    for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
        with socket.socket(socket.AF_INET, kind) as s:
            s.bind(("127.0.0.1", port))


class _Scripted(random.Random):
    """Draws the given indices first, then random ones."""

    def __init__(self, first: list[int]) -> None:
        super().__init__(0)
        self.first = first

    def randrange(self, *args: int) -> int:
        return self.first.pop(0) if self.first else super().randrange(*args)


@pytest.mark.parametrize("kind", [socket.SOCK_STREAM, socket.SOCK_DGRAM])
def test_a_port_another_socket_holds_is_passed_over(kind: int) -> None:
    with socket.socket(socket.AF_INET, kind) as held:
        held.bind(("127.0.0.1", LOWEST_PORT + 7))  # (the first draw: index 7)
        port = free_port(rng=_Scripted([7, 8]))
        assert port == LOWEST_PORT + 8


def test_a_free_port_of_ipv6_loopback_binds() -> None:
    if not socket.has_ipv6:
        pytest.skip("no IPv6 here")
    try:
        with socket.socket(socket.AF_INET6) as s:
            s.bind(("::1", 0))
    except OSError:
        pytest.skip("no ::1 here")
    port = free_port("::1")
    with socket.socket(socket.AF_INET6) as s:
        s.bind(("::1", port))
