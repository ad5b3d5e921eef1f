"""dsr: the Deep State Representation, a replicated graph working memory for robots."""

from dsr.errors import (
    AttributeTypeError,
    DSRError,
    DuplicateName,
    EdgeNotFound,
    JoinTimeout,
    MalformedMessage,
    MalformedWorld,
    NodeNotFound,
    RenameRefused,
    UnknownType,
)
from dsr.graph import Graph, Subscription
from dsr.model import RT, VIRTUAL_RT, Attribute, ChangeEvent, Edge, EdgeKey, EventKind, Node
from dsr.registry import Registry, default_registry
from dsr.rt import RTAPI
from dsr.testing.hub import Faults, Hub, HubTransport
from dsr.transport import Transport
from dsr.values import ValueType

__all__ = [
    "RT",
    "RTAPI",
    "VIRTUAL_RT",
    "Attribute",
    "AttributeTypeError",
    "ChangeEvent",
    "DSRError",
    "DuplicateName",
    "Edge",
    "EdgeKey",
    "EdgeNotFound",
    "EventKind",
    "Faults",
    "Graph",
    "Hub",
    "HubTransport",
    "JoinTimeout",
    "MalformedMessage",
    "MalformedWorld",
    "Node",
    "NodeNotFound",
    "Registry",
    "RenameRefused",
    "Subscription",
    "Transport",
    "UnknownType",
    "ValueType",
    "default_registry",
]
