"""The conformance suite (dsr.testing.conformance) over every transport of the project: the
in-memory hub (plain, coalescing deltas as Zenoh does under load, and with an owner loop) and
Zenoh on loopback."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from dsr import Graph, Hub
from dsr.testing.conformance import CASES, Case, HubNetwork, Network
from dsr.zenoh.testing import ZenohNetwork


class CoalescingHubNetwork(HubNetwork):
    """The hub handing deltas over lazily (gathered until the next pump)."""

    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        hub = self.hubs.setdefault(graph, Hub(seed=self.seed, coalesce=True))
        g = Graph(agent_id, graph, transport=hub.transport())
        self.graphs.append(g)
        return g


class ScheduledHubNetwork(HubNetwork):
    """The hub with an owner loop per replica (presence-ready, ticks on the hub's clock)."""

    def replica(self, agent_id: int, graph: str = "conformance") -> Graph:
        hub = self.hubs.setdefault(graph, Hub(seed=self.seed))
        g = Graph(agent_id, graph, transport=hub.transport(scheduled=True))
        self.graphs.append(g)
        return g


NETWORKS: dict[str, Callable[[], Network]] = {
    "hub": HubNetwork,
    "hub-coalescing": CoalescingHubNetwork,
    "hub-scheduled": ScheduledHubNetwork,
    "zenoh": ZenohNetwork,
}


@pytest.fixture(params=list(NETWORKS))
def net(request: pytest.FixtureRequest) -> Iterator[Network]:
    n = NETWORKS[request.param]()
    yield n
    n.close()


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.__name__)
def test_conformance(case: Case, net: Network) -> None:
    if getattr(case, "needs_blocking", False) and not net.can_block:
        pytest.skip("this network cannot block: nothing runs while the test thread waits")
    case(net)
