"""dsr: the Deep State Representation, a replicated graph working memory for robots.

The bottom floor: it imports nothing of :mod:`hw`, :mod:`sim`, :mod:`agents` or
:mod:`pydsr`. :class:`Graph` is the API and the replica (:mod:`~dsr.graph`, its state and
merge rules in the private :mod:`dsr._core`); :mod:`~dsr.sync` is the protocol that keeps
replicas in step (anti-entropy, joining, snapshots) through a :mod:`~dsr.transport`;
:mod:`dsr.zenoh` is the one package that speaks Zenoh; :mod:`dsr.testing` has the in-memory
hub, fake clocks and the transport conformance suite.
"""

from dsr.errors import (
    AttributeTypeError,
    DSRError,
    DuplicateName,
    EdgeNotFound,
    JoinTimeout,
    MalformedMessage,
    MalformedWorld,
    NodeNotFound,
    OutsideHistory,
    RenameRefused,
    RTCycle,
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
    "OutsideHistory",
    "RTCycle",
    "Registry",
    "RenameRefused",
    "Subscription",
    "Transport",
    "UnknownType",
    "ValueType",
    "default_registry",
]
