"""pydsr's signals: ``signals.connect(g, signals.UPDATE_NODE, callback)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from dsr.graph import Graph
from dsr.model import ChangeEvent, EventKind


class SignalSource(Protocol):
    """What ``connect`` needs of a pydsr graph (a :class:`pydsr.DSRGraph`)."""

    graph: Graph
    per_update_signals: bool


__all__ = [
    "DELETE_EDGE",
    "DELETE_NODE",
    "UPDATE_EDGE",
    "UPDATE_EDGE_ATTR",
    "UPDATE_NODE",
    "UPDATE_NODE_ATTR",
    "SignalSource",
    "connect",
]

UPDATE_NODE = EventKind.UPDATE_NODE
UPDATE_NODE_ATTR = EventKind.UPDATE_NODE_ATTR
UPDATE_EDGE = EventKind.UPDATE_EDGE
UPDATE_EDGE_ATTR = EventKind.UPDATE_EDGE_ATTR
DELETE_EDGE = EventKind.DELETE_EDGE
DELETE_NODE = EventKind.DELETE_NODE


def _args(ev: ChangeEvent) -> tuple[Any, ...]:
    k = ev.kind
    if k is EventKind.UPDATE_NODE:
        return (ev.node, ev.node_type)
    if k is EventKind.UPDATE_NODE_ATTR:
        return (ev.node, list(ev.attrs))
    if k is EventKind.DELETE_NODE:
        return (ev.node,)
    assert ev.edge is not None  # edge events always carry their key
    if k is EventKind.UPDATE_EDGE_ATTR:
        return (*ev.edge, list(ev.attrs))
    return ev.edge


def connect(g: SignalSource, signal: EventKind, callback: Callable[..., Any]) -> None:
    """Call ``callback`` with pydsr's arguments for every ``signal`` event, local or remote.

    As in CORTEX, a handler that reads the graph sees it as the signal's update left it: the
    replica applies remote updates one at a time while such a handler is connected (see
    ``DSRGraph(per_update_signals=...)`` for the cost and how to turn it off)."""
    if not isinstance(signal, EventKind):
        raise TypeError(f"unknown signal {signal!r}")
    g.graph.subscribe(lambda ev: callback(*_args(ev)), {signal}, per_update=g.per_update_signals)
