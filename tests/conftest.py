from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from dsr import Faults, Graph, Hub

SHARED_WORLD = Path(__file__).resolve().parents[2] / "shared" / "worlds" / (
    "autonomyLab_objects.simscene.json"
)


class FakeClock:
    """A wall clock in ns that tests move by hand."""

    def __init__(self, start: int = 1_000_000_000, step: int = 1_000_000) -> None:
        self.t = start
        self.step = step

    def __call__(self) -> int:
        self.t += self.step
        return self.t


@pytest.fixture
def hub() -> Hub:
    return Hub(seed=7)


@pytest.fixture
def replicas(hub: Hub) -> Callable[..., list[Graph]]:
    def make(n: int = 3, faults: Faults | None = None) -> list[Graph]:
        if faults is not None:
            hub.faults = faults
        return [Graph(i + 1, transport=hub.transport()) for i in range(n)]

    return make


def converge(hub: Hub, graphs: list[Graph], rounds: int = 10) -> None:
    """Heal and run anti-entropy until every replica has the same digest (bounded)."""
    hub.heal()
    hub.faults = Faults()
    for _ in range(rounds):
        hub.run_until_quiet()
        if len({g.state_digest() for g in graphs}) == 1:
            return
        for g in graphs:
            g.anti_entropy()
    hub.run_until_quiet()
    assert len({g.state_digest() for g in graphs}) == 1, "replicas did not converge"
