from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from dsr import Faults, Graph, Hub
from dsr.testing import FakeClock, converge

__all__ = ["SHARED_WORLD", "FakeClock", "converge"]

SHARED_WORLD = (
    Path(__file__).resolve().parents[2]
    / "shared"
    / "worlds"
    / ("autonomyLab_objects.simscene.json")
)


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
