"""Immutable values handed out by the graph: attributes, nodes, edges and change events.

Everything a reader gets is a snapshot: changing the graph afterwards does not change a
``Node`` already returned, and a ``Node`` cannot be changed in place (write through the graph).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any, NamedTuple

from dsr.clock import Stamp
from dsr.values import ValueType, values_equal

__all__ = [
    "RT",
    "VIRTUAL_RT",
    "Attribute",
    "ChangeEvent",
    "Edge",
    "EdgeKey",
    "EventKind",
    "Node",
    "NodeRef",
]

EdgeKey = tuple[int, int, str]
NodeRef = int | str
"""A node named by its id or its name."""
RT = "RT"
"""The geometric edge type: a parent's transform to its child, the edges of the RT tree."""
VIRTUAL_RT = "virtual_RT"
"""The simulator's opinion of a pose: a symbolic edge, outside the RT tree."""
"""(from id, to id, edge type): an edge's identity."""

_EMPTY: Mapping[str, Attribute] = MappingProxyType({})


class Attribute(NamedTuple):
    """One attribute value with its provenance.

    ``timestamp`` is the writer's time in ns; ``agent_id`` the writer; ``hlc`` the hybrid logical
    clock reading that orders it against concurrent writes (``value`` is None only inside the
    replication layer, for a deleted attribute).
    """

    value: Any
    type: ValueType
    timestamp: int
    agent_id: int
    hlc: int

    @property
    def stamp(self) -> Stamp:
        return (self.hlc, self.agent_id)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Attribute):
            return NotImplemented
        return (
            self.type == other.type
            and self.timestamp == other.timestamp
            and self.agent_id == other.agent_id
            and self.hlc == other.hlc
            and values_equal(self.value, other.value)
        )

    def __ne__(self, other: object) -> bool:
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq


@dataclass(frozen=True, slots=True)
class Node:
    """A snapshot of a node: identity plus its attributes at the time of the read."""

    id: int
    name: str
    type: str
    creator: int
    attrs: Mapping[str, Attribute] = field(default_factory=lambda: _EMPTY)

    def __getitem__(self, attr: str) -> Any:
        """The value of an attribute (``node["pos_x"]``); KeyError if absent."""
        return self.attrs[attr].value

    def get(self, attr: str, default: Any = None) -> Any:
        a = self.attrs.get(attr)
        return default if a is None else a.value


@dataclass(frozen=True, slots=True)
class Edge:
    """A snapshot of an edge from ``origin`` to ``destination``."""

    origin: int
    destination: int
    type: str
    attrs: Mapping[str, Attribute] = field(default_factory=lambda: _EMPTY)

    @property
    def key(self) -> EdgeKey:
        return (self.origin, self.destination, self.type)

    def __getitem__(self, attr: str) -> Any:
        return self.attrs[attr].value

    def get(self, attr: str, default: Any = None) -> Any:
        a = self.attrs.get(attr)
        return default if a is None else a.value


class EventKind(Enum):
    """What changed; the names follow pydsr's signals."""

    UPDATE_NODE = "update_node"
    UPDATE_NODE_ATTR = "update_node_attr"
    UPDATE_EDGE = "update_edge"
    UPDATE_EDGE_ATTR = "update_edge_attr"
    DELETE_NODE = "delete_node"
    DELETE_EDGE = "delete_edge"


class ChangeEvent(NamedTuple):
    """One visible change of the graph, local or remote (immutable), with what changed.

    ``node`` is set for node events, ``edge`` for edge events; ``agent_id`` is the agent whose
    write caused it; ``local`` tells whether it was this replica's own write. ``node_type`` is
    given for UPDATE_NODE and DELETE_NODE.

    ``attrs`` names attributes and ``values`` holds their :class:`Attribute` (value, type and
    stamp), in the same order:

    - UPDATE_NODE_ATTR, UPDATE_EDGE_ATTR: the attributes the update wrote, as it wrote them. A
      deleted attribute comes as an Attribute whose ``value`` is None (its stamp is the
      delete's).
    - UPDATE_NODE, UPDATE_EDGE: every attribute of the element at the end of the update that
      made it appear (or re-created it).
    - DELETE_NODE, DELETE_EDGE: none.

    Events come in the order the replica applied the updates, one update at a time, also when
    updates travelled coalesced: a subscriber sees every value written, not only the last of a
    bundle. (A named tuple, like :class:`Attribute`: every replica makes one per update it
    applies, and a tuple is made several times faster than a frozen dataclass.)
    """

    kind: EventKind
    agent_id: int
    local: bool
    node: int | None = None
    edge: EdgeKey | None = None
    attrs: tuple[str, ...] = ()
    node_type: str | None = None
    values: tuple[Attribute, ...] = ()

    def value_of(self, name: str, default: Any = None) -> Any:
        """The value the event carries for attribute ``name`` (``default`` if it carries none;
        None for a deleted attribute)."""
        for n, a in zip(self.attrs, self.values, strict=False):
            if n == name:
                return a.value
        return default
