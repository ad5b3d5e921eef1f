"""pydsr's mutable value classes: Attribute, Node, Edge and their dict-like maps."""

from __future__ import annotations

import time
from collections.abc import Iterator, MutableMapping
from typing import Any

import numpy as np

from dsr.errors import AttributeTypeError
from dsr.registry import default_registry
from dsr.values import ValueType, coerce, infer_type

__all__ = ["Attribute", "Edge", "Node"]

_REGISTRY = default_registry()


class Attribute:
    """``Attribute(value, agent_id)`` or ``Attribute(value, timestamp, agent_id)``."""

    __slots__ = ("_agent_id", "_timestamp", "_type", "_value")

    def __init__(self, value: Any, *args: int) -> None:
        if len(args) == 1:
            timestamp, agent_id = time.time_ns(), args[0]
        elif len(args) == 2:
            timestamp, agent_id = args
        else:
            raise TypeError("Attribute(value, agent_id) or Attribute(value, timestamp, agent_id)")
        try:
            self._type = infer_type(value)
            self._value = coerce(self._type, value)
        except AttributeTypeError as exc:
            raise TypeError(str(exc)) from None
        self._timestamp = int(timestamp)
        self._agent_id = int(agent_id)

    @classmethod
    def _typed(cls, value: Any, vtype: ValueType, timestamp: int, agent_id: int) -> Attribute:
        a = cls.__new__(cls)
        a._value, a._type, a._timestamp, a._agent_id = value, vtype, timestamp, agent_id
        return a

    def _retype(self, vtype: ValueType) -> None:
        """Adopt the registered type of the attribute name this value was stored under."""
        if vtype != self._type:
            try:
                self._value = coerce(vtype, self._value)
            except AttributeTypeError as exc:
                raise TypeError(str(exc)) from None
            self._type = vtype

    @property
    def value(self) -> Any:
        return self._value

    @value.setter
    def value(self, new: Any) -> None:
        if isinstance(new, bool) != (self._type == ValueType.BOOL):
            kind = type(new).__name__
            raise TypeError(f"cannot assign a {kind} to a {self._type.name} attribute")
        try:
            self._value = coerce(self._type, new)
        except AttributeTypeError as exc:
            raise TypeError(str(exc)) from None
        self._timestamp = time.time_ns()

    @property
    def timestamp(self) -> int:
        return self._timestamp

    @property
    def agent_id(self) -> int:
        return self._agent_id

    def __repr__(self) -> str:
        return (
            f"<Attribute value={self._value!r} timestamp={self._timestamp} agent={self._agent_id}>"
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Attribute):
            return NotImplemented
        a, b = self._value, other._value
        same = (
            np.array_equal(a, b)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray)
            else a == b
        )
        return bool(same) and self._type == other._type


class Attrs(MutableMapping[str, Attribute]):
    """The dict-like ``attrs`` of a Node or Edge; values must be Attribute objects."""

    def __init__(self, items: dict[str, Attribute] | None = None) -> None:
        self._d: dict[str, Attribute] = dict(items or {})

    def __getitem__(self, key: str) -> Attribute:
        return self._d[key]

    def __setitem__(self, key: str, value: Attribute) -> None:
        if not isinstance(value, Attribute):
            raise TypeError(f"attrs[{key!r}] must be an Attribute, got {type(value).__name__}")
        registered = _REGISTRY.attribute_types.get(key)
        if registered is not None:
            value._retype(registered)
        self._d[key] = value

    def __delitem__(self, key: str) -> None:
        del self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return repr(self._d)


class Edge:
    """``Edge(to, from, type, agent_id)`` - destination first, as in CORTEX."""

    def __init__(self, to: int, frm: int, type: str, agent_id: int) -> None:
        self._to, self._from, self._type = int(to), int(frm), type
        self.agent_id = agent_id
        self._attrs = Attrs()

    @property
    def type(self) -> str:
        return self._type

    @property
    def origin(self) -> int:
        return self._from

    @property
    def destination(self) -> int:
        return self._to

    @property
    def attrs(self) -> Attrs:
        return self._attrs

    def __repr__(self) -> str:
        return f"<Edge {self._from} -[{self._type}]-> {self._to} attrs={list(self._attrs)}>"


class Node:
    """``Node(agent_id, type, name="")``; the type must be a registered node type."""

    def __init__(self, agent_id: int, type: str, name: str = "") -> None:
        if type not in _REGISTRY.node_types:
            raise RuntimeError(f"Error creating Node: {type!r} is not a valid node type")
        self.agent_id = agent_id
        self._type = type
        self._name = name
        self._id = 0
        self._attrs = Attrs()
        self._edges: dict[tuple[int, str], Edge] = {}

    @property
    def id(self) -> int:
        return self._id

    @property
    def name(self) -> str:
        return self._name

    @property
    def type(self) -> str:
        return self._type

    @property
    def attrs(self) -> Attrs:
        return self._attrs

    @property
    def edges(self) -> dict[tuple[int, str], Edge]:
        return self._edges

    def __repr__(self) -> str:
        return f"<Node {self._id} {self._name!r} ({self._type}) attrs={list(self._attrs)}>"
