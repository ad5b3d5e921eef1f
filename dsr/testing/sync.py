"""Bringing hub replicas to agreement in tests."""

from __future__ import annotations

from collections.abc import Sequence

from dsr.graph import Graph
from dsr.testing.hub import Faults, Hub

__all__ = ["converge"]


def converge(hub: Hub, graphs: Sequence[Graph], rounds: int = 10) -> None:
    """Heal the hub, clear its faults and run anti-entropy until every replica has the same
    digest; AssertionError after ``rounds`` rounds."""
    hub.heal()
    hub.faults = Faults()
    for _ in range(rounds):
        hub.run_until_quiet()
        if len({g.state_digest() for g in graphs}) == 1:
            return
        for g in graphs:
            g.anti_entropy()
    hub.run_until_quiet()
    if len({g.state_digest() for g in graphs}) != 1:
        raise AssertionError("replicas did not converge")
