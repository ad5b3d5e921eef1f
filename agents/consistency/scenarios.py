"""The reference system's own consistency scenarios, run the same way by every replica.

CORTEX's test agent runs each of these on two agents, waits a fixed delay and compares the
two graphs' JSON dumps. Here each runs flat out on every replica, under the same checker as
any other workload (``cortex bench consistency --scenario NAME``); the benchmark reports the
wall time from the start until every replica finished and agreed.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SCENARIOS", "Scenario"]


@dataclass(frozen=True)
class Scenario:
    """``ops`` operations per replica, spread over ``threads`` threads, each thread cycling
    through ``pattern`` (empty: drawn from the run's mix)."""

    name: str
    ops: int
    threads: int
    pattern: tuple[str, ...]
    doc: str

    def op(self, i: int) -> str | None:
        return self.pattern[i % len(self.pattern)] if self.pattern else None


SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("insert-remove-node", 2_500, 1, ("node+", "node-"), "insert a node, remove one"),
        Scenario("insert-remove-edge", 2_500, 1, ("edge+", "edge-"), "insert an edge, remove one"),
        Scenario("change-attribute", 5_000, 1, ("attr",), "write attributes of its own node"),
        Scenario("hammer-one-node", 10_000, 1, ("hot",), "every replica writes one node"),
        Scenario("threads", 20_000, 20, (), "20 threads x 1,000 mixed operations"),
    )
}
