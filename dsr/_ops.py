"""The operations a replica merges: one named tuple per kind of entry (private).

Every op starts with its kind, so code may dispatch on ``op.kind`` (or ``op[0]``) without an
isinstance check; hot paths build them with ``tuple.__new__`` (:data:`new_op`), which skips
the named tuple's Python-level constructor.

=============  ==============================================  ===============================
kind           fields                                          the entry
=============  ==============================================  ===============================
``KIND_N``     :class:`NodeOp` id, name, type, creator, hlc,   a node record (first claim wins)
               agent
``KIND_G``     :class:`GraveOp` id, hlc, agent                 a deleted node (a grave)
``KIND_E``     :class:`EdgeOp` key, alive, hlc, agent          an edge record (an incarnation)
``KIND_A``     :class:`NodeAttrOp` id, name, attr              a node attribute register
``KIND_B``     :class:`EdgeAttrOp` key, name, attr             an edge attribute register
=============  ==============================================  ===============================
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple, Protocol, TypeAlias, TypeVar

from dsr.model import Attribute, EdgeKey

__all__ = [
    "KIND_A",
    "KIND_B",
    "KIND_E",
    "KIND_G",
    "KIND_N",
    "EdgeAttrOp",
    "EdgeOp",
    "GraveOp",
    "NodeAttrOp",
    "NodeOp",
    "Op",
    "new_op",
]

KIND_N, KIND_G, KIND_E, KIND_A, KIND_B = range(5)

T = TypeVar("T")


class _NewOp(Protocol):
    def __call__(self, cls: type[T], fields: Iterable[Any], /) -> T: ...


new_op: _NewOp = tuple.__new__  # type: ignore[assignment]
"""``new_op(NodeAttrOp, (KIND_A, nid, name, attr))``: a named tuple built without its
Python-level ``__new__`` (the fields are given in order, unchecked)."""


class NodeOp(NamedTuple):
    kind: int
    id: int
    name: str
    type: str
    creator: int
    hlc: int
    agent: int


class GraveOp(NamedTuple):
    kind: int
    id: int
    hlc: int
    agent: int


class EdgeOp(NamedTuple):
    kind: int
    key: EdgeKey
    alive: bool
    hlc: int
    agent: int


class NodeAttrOp(NamedTuple):
    kind: int
    id: int
    name: str
    attr: Attribute


class EdgeAttrOp(NamedTuple):
    kind: int
    key: EdgeKey
    name: str
    attr: Attribute


Op: TypeAlias = NodeOp | GraveOp | EdgeOp | NodeAttrOp | EdgeAttrOp
