"""The exception hierarchy of the graph library.

Every error names the node, edge or attribute it is about and, where there is one, says what to
do. All of them derive from :class:`DSRError`; the ones that correspond to a Python built-in also
derive from it (``NodeNotFound`` is a ``KeyError``), so callers can catch either.
"""

from __future__ import annotations

__all__ = [
    "AttributeTypeError",
    "ClockError",
    "DSRError",
    "DuplicateName",
    "EdgeNotFound",
    "JoinTimeout",
    "MalformedMessage",
    "MalformedWorld",
    "NodeNotFound",
    "OutsideHistory",
    "RTCycle",
    "RenameRefused",
    "UnknownType",
]


class DSRError(Exception):
    """Base of every error raised by the graph library."""


class NodeNotFound(DSRError, KeyError):
    """A node named by id or name does not exist in this replica."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want the sentence.
        return str(self.args[0]) if self.args else "node not found"


class EdgeNotFound(DSRError, KeyError):
    """An edge (from, to, type) does not exist in this replica."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "edge not found"


class UnknownType(DSRError, ValueError):
    """A node, edge or attribute type is not in the registry."""


class AttributeTypeError(DSRError, TypeError):
    """A value does not fit the attribute's registered type (type-changing write, bad shape)."""


class DuplicateName(DSRError, ValueError):
    """A node name is already taken: names are unique in a graph."""


class RenameRefused(DSRError, ValueError):
    """A node's name or type cannot change once inserted."""


class MalformedWorld(DSRError, ValueError):
    """A CORTEX JSON world file does not follow the format."""


class RTCycle(DSRError, ValueError):
    """An RT edge would close a cycle in the RT tree (a node its own ancestor, or parent)."""


class OutsideHistory(DSRError, LookupError):
    """A pose was asked for at an instant an RT edge's pose history does not hold (before its
    first recorded pose). ``edge`` names the edge, ``span`` is the (first, last) stamp it
    holds (ns), ``at`` the instant asked for."""

    def __init__(self, message: str, edge: str, span: tuple[int, int] | None, at: int) -> None:
        super().__init__(message)
        self.edge, self.span, self.at = edge, span, at


class JoinTimeout(DSRError, TimeoutError):
    """No live replica of the graph answered in time: nothing to join."""


class ClockError(DSRError):
    """The hybrid clock cannot issue a stamp (the wall clock is past the wire's range)."""


class MalformedMessage(DSRError, ValueError):
    """A replication message could not be decoded or validated; it was rejected."""
