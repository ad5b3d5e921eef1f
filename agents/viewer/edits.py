"""Edits made in the page, checked and written through the graph API with the viewer's id.

What a person types arrives as text. :class:`Editor` turns it into a value of the attribute's
own type, refusing what does not fit (a word in a float cell, a fraction in an int, a value out
of range, a name already taken) with a message the page shows; nothing is written then. A
read-only editor refuses every write. Every accepted edit is one ordinary graph write, so it
replicates, wins or loses and fires events like any agent's.
"""

from __future__ import annotations

import math
from typing import Any

from agents.viewer.views import EDITABLE_TYPES
from dsr import EdgeKey, Graph
from dsr.errors import DSRError
from dsr.model import NodeRef
from dsr.values import ValueType, coerce

__all__ = ["EditRefused", "Editor", "parse_text"]

_TRUE = {"true", "1", "yes", "on"}
_FALSE = {"false", "0", "no", "off"}


class EditRefused(DSRError, ValueError):
    """An edit from the page that was not written; the message says why."""


def parse_text(vtype: ValueType, text: Any, what: str) -> Any:
    """The value ``text`` means for an attribute of type ``vtype`` (EditRefused if none)."""
    if vtype not in EDITABLE_TYPES:
        raise EditRefused(f"{what} is a {vtype.name.lower()}: it is shown, not edited here")
    if vtype is ValueType.STRING:
        return str(text)
    s = str(text).strip()
    if vtype is ValueType.BOOL:
        if s.lower() in _TRUE:
            return True
        if s.lower() in _FALSE:
            return False
        raise EditRefused(f"{what} is a bool: {s!r} is not true or false")
    if vtype in (ValueType.FLOAT, ValueType.DOUBLE):
        try:
            v = float(s)
        except ValueError:
            raise EditRefused(f"{what} is a {vtype.name.lower()}: {s!r} is not a number") from None
        if not math.isfinite(v):
            raise EditRefused(f"{what} is a {vtype.name.lower()}: {s!r} is not a finite number")
        return v
    try:
        v_int = int(s)
    except ValueError:
        raise EditRefused(
            f"{what} is an integer ({vtype.name.lower()}): {s!r} is not one"
        ) from None
    try:
        return coerce(vtype, v_int, what)
    except DSRError as exc:
        raise EditRefused(str(exc)) from None


class Editor:
    """The page's writes to ``graph`` (which carries the viewer's agent id)."""

    def __init__(self, graph: Graph, *, read_only: bool = False) -> None:
        self.graph = graph
        self.read_only = read_only

    def _writable(self, what: str) -> None:
        if self.read_only:
            raise EditRefused(f"read-only viewer: {what} was not written")

    def _parsed(self, label: str, attrs: Any, name: str, text: Any) -> Any:
        """The value ``text`` means for attribute ``name`` of an element (its ``attrs``)."""
        self._writable(label)
        current = attrs.get(name)
        if current is None:
            raise EditRefused(f"{label} does not exist")
        return parse_text(current.type, text, label)

    def set_node_attr(self, ref: NodeRef, name: str, text: Any) -> str:
        """Write node attribute ``name`` from the text typed for it; the message to show."""
        g = self.graph
        node = g.find_node(ref)
        if node is None:
            raise EditRefused(f"node {ref!r} is gone")
        label = f"{node.name}.{name}"
        value = self._parsed(label, node.attrs, name, text)
        try:
            g.set_attr(node.id, name, value)
        except DSRError as exc:
            raise EditRefused(f"{label}: {exc}") from None
        return f"{label} = {value!r}"

    def set_edge_attr(self, key: EdgeKey, name: str, text: Any) -> str:
        """Write an edge attribute from the text typed for it; the message to show."""
        g = self.graph
        edge = g.find_edge(*key)
        if edge is None:
            raise EditRefused(f"edge {key} is gone")
        label = f"{g.name_of(key[0])} -[{key[2]}]-> {g.name_of(key[1])}: {name}"
        value = self._parsed(label, edge.attrs, name, text)
        try:
            g.insert_or_assign_edge(key[0], key[1], key[2], {name: value})
        except DSRError as exc:
            raise EditRefused(f"{label}: {exc}") from None
        return f"{label} = {value!r}"

    def insert_node(self, node_type: str, name: str, parent: NodeRef | None = None) -> int:
        """A new node (under ``parent`` by an identity RT edge, if given); its id."""
        g = self.graph
        name = name.strip()
        self._writable(f"node {name!r}")
        if not name:
            raise EditRefused("a node needs a name")
        if g.has_node(name):
            raise EditRefused(f"a node named {name!r} exists already: choose another name")
        if node_type not in g.registry.node_types:
            raise EditRefused(f"unknown node type {node_type!r}")
        try:
            with g.batch():
                nid = g.insert_node(node_type, name)
                if parent is not None:
                    g.rt.insert_or_assign(parent, nid, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        except DSRError as exc:
            raise EditRefused(str(exc)) from None
        return nid

    def delete_node(self, ref: NodeRef) -> str:
        """Delete a node everywhere (its edges and attributes with it)."""
        g = self.graph
        node = g.find_node(ref)
        if node is None:
            raise EditRefused(f"node {ref!r} is gone already")
        self._writable(f"the delete of {node.name}")
        g.delete_node(node.id)
        return f"{node.name} deleted"

    def move(self, ref: NodeRef, x: float, y: float) -> str:
        """Store a node's place in the graph view (``pos_x``/``pos_y``), shared by every
        viewer."""
        g = self.graph
        node = g.find_node(ref)
        if node is None:
            raise EditRefused(f"node {ref!r} is gone")
        self._writable(f"the layout of {node.name}")
        if not (math.isfinite(x) and math.isfinite(y)):
            raise EditRefused(f"{node.name}: a layout position must be finite")
        g.update_node(node.id, {"pos_x": float(x), "pos_y": float(y)})
        return f"{node.name} at ({x:.0f}, {y:.0f})"
