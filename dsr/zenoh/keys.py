"""The Zenoh key layout of a graph: the one place it is written.

For graph ``G`` under prefix ``P`` (``cortex`` by default) and agent ``A``::

    P/G/all/A             everything A publishes to every replica (deltas, digests, HELLOs)
    P/G/all/wake-A        A's empty session-local samples that wake its dispatcher
    P/G/to/B/A            what A sends to B alone (anti-entropy replies, HELLO answers)
    P/G/alive/A           A's liveliness token
    P/G/snapshot/A        A's queryable: the whole graph, for a joiner
    P/G/stream/N/S        node N's stream S (camera frames; :mod:`dsr.zenoh.streams`)

The last chunk of a graph message's key always names its publisher.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from dsr.errors import DSRError

__all__ = ["DEFAULT_PREFIX", "GraphKeys", "check_graph_name", "last_agent"]

DEFAULT_PREFIX = "cortex"
_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_graph_name(name: str) -> str:
    """``name`` if it can be a graph's key chunk; DSRError otherwise."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise DSRError(
            f"graph name {name!r}: use 1-64 letters, digits, '_', '.' or '-' (it is a Zenoh key)"
        )
    return name


@dataclass(frozen=True)
class GraphKeys:
    """The keys of graph ``graph`` under ``prefix``."""

    graph: str
    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        check_graph_name(self.graph)

    @property
    def base(self) -> str:
        return f"{self.prefix}/{self.graph}"

    def all(self, agent: int) -> str:
        return f"{self.base}/all/{agent}"

    @property
    def all_any(self) -> str:
        return f"{self.base}/all/*"

    def wake(self, agent: int) -> str:
        return f"{self.base}/all/wake-{agent}"

    def to(self, peer: int, sender: int) -> str:
        return f"{self.base}/to/{peer}/{sender}"

    def to_me(self, agent: int) -> str:
        return f"{self.base}/to/{agent}/*"

    def from_agent(self, sender: int) -> str:
        """Every key of what ``sender`` sends one peer alone (for access control)."""
        return f"{self.base}/to/*/{sender}"

    @property
    def streams(self) -> str:
        """Every stream of the graph."""
        return f"{self.base}/stream/**"

    def alive(self, agent: int) -> str:
        return f"{self.base}/alive/{agent}"

    @property
    def alive_any(self) -> str:
        return f"{self.base}/alive/*"

    def snapshot(self, agent: int) -> str:
        return f"{self.base}/snapshot/{agent}"

    def stream(self, node: str, name: str) -> str:
        for part, what in ((node, "node name"), (name, "stream name")):
            if not part or any(c in part for c in "/*$?# "):
                raise DSRError(f"{what} {part!r} cannot be part of a Zenoh key")
        return f"{self.base}/stream/{node}/{name}"


def last_agent(key: str) -> int | None:
    """The agent id a key ends with (its publisher or token owner); None if it names none."""
    try:
        return int(key[key.rindex("/") + 1 :])
    except ValueError:
        return None
