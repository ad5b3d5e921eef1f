"""A drop-in for CORTEX's ``pydsr`` module, backed by :mod:`dsr`.

It keeps pydsr's signatures and quirks (``Edge(to, from, ...)``, ``inner_api.transform``'s first
positional argument being the destination frame, methods working on copies, None or False
instead of exceptions). New code should use :mod:`dsr` directly. It sits on :mod:`dsr` alone
(Zenoh through :mod:`dsr.zenoh`) and imports nothing of :mod:`hw`, :mod:`sim` or
:mod:`agents`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

import dsr
from dsr.clock import DEFAULT_MAX_CLOCK_DRIFT_S
from dsr.errors import DSRError
from dsr.presence import Presence
from dsr.rtmath import Array, euler_from_matrix
from dsr.world import load_world, save_world
from pydsr import signals
from pydsr._values import Attribute, Edge, Node

__all__ = ["Attribute", "DSRGraph", "Edge", "Node", "inner_api", "rt_api", "signals"]

log = logging.getLogger("pydsr")
# The upper bound of the "who holds the graph?" query of a graph given a file (the query ends
# as soon as every linked Zenoh node answered, at once when nobody is linked).
DISCOVERY_TIMEOUT_S = 2.0
Ref = int | str


def _to_native_attrs(attrs: Any, registry: dsr.Registry) -> tuple[dict[str, Any], dict[str, Any]]:
    values: dict[str, Any] = {}
    types: dict[str, Any] = {}
    for k, a in attrs.items():
        values[k] = a.value
        if k not in registry.attribute_types:
            types[k] = a._type
    return values, types


def _changed(
    attrs: Any, current: Any, registry: dsr.Registry
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The values (and types of unregistered names) of ``attrs`` that differ from ``current``:
    an update writes only those, so readers see the attributes really written."""
    values, types = _to_native_attrs(attrs, registry)
    changed = {
        k: v
        for k, v in values.items()
        if k not in current
        or not _same(current[k].value, v)
        or (k in types and int(current[k].type) != int(types[k]))
    }
    return changed, {k: t for k, t in types.items() if k in changed}


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    return type(a) is type(b) and bool(a == b)


def _from_native_attrs(target: Any, attrs: Any) -> None:
    for k, a in attrs.items():
        target._d[k] = Attribute._typed(a.value, a.type, a.timestamp, a.agent_id)


class DSRGraph:
    """``DSRGraph(root, name, agent_id, dsr_input_file="", all_same_host=True)``.

    Without a file, the replica joins the live graph ``name`` over Zenoh, bootstrapping from any
    live agent (waiting up to ``join_timeout`` s, default ``$CORTEX_JOIN_TIMEOUT`` or 5;
    ``dsr.JoinTimeout`` if nobody answers). With a file, it seeds graph ``name`` with that world
    (ids kept as in the file) when nobody holds the graph; when the graph is live (an agent
    restarted with its file), it joins it instead and leaves the file unread, so the live
    values stay. Either way the constructor returns once the replica is ready: it has the
    graph and every peer has answered it (``dsr.Graph.join``), so no write of the agent is
    left for anti-entropy. ``root`` and ``all_same_host`` are accepted and ignored, as in
    CORTEX. Extensions: ``transport`` (None: the process's shared Zenoh session; pass
    ``local=True`` for a graph that talks to nobody), ``per_update_signals``, the replica's
    ``clock`` (wall time in ns) and ``max_clock_drift`` (s; see :class:`dsr.Graph`), and
    ``close()``.

    Signals behave as in CORTEX: a handler that reads the graph (``get_node`` in an
    ``UPDATE_NODE_ATTR`` handler, say) sees it as that signal's update left it, also when
    updates arrived coalesced. For this the replica applies remote updates one at a time
    while a signal is connected, which costs about a lock round and a dispatch per update.
    ``per_update_signals=False`` (set it before connecting) applies a coalesced bundle
    whole, then fires its signals: faster under a flood, but a handler then reads the
    bundle's last values (the native events still carry every value: ``dsr.ChangeEvent``).
    """

    def __init__(
        self,
        root: int,
        name: str,
        agent_id: int,
        dsr_input_file: str = "",
        all_same_host: bool = True,
        *,
        transport: dsr.Transport | None = None,
        local: bool = False,
        join_timeout: float | None = None,
        per_update_signals: bool = True,
        clock: Callable[[], int] | None = None,
        max_clock_drift: float = DEFAULT_MAX_CLOCK_DRIFT_S,
    ) -> None:
        self.agent_id = agent_id
        self.per_update_signals = per_update_signals
        self.presence: Presence | None = None
        name = name or "world"
        if transport is None and not local:
            from dsr.zenoh.transport import ZenohTransport
            from pydsr import _net

            transport = ZenohTransport(_net.session(), name)
        self.graph = dsr.Graph(
            agent_id, name, transport=transport, clock=clock, max_clock_drift=max_clock_drift
        )
        timeout = (
            float(os.environ.get("CORTEX_JOIN_TIMEOUT", "5"))
            if join_timeout is None
            else join_timeout
        )
        try:
            if dsr_input_file:
                self._join_or_seed(dsr_input_file, timeout)
            elif transport is not None:
                self.graph.join(timeout=timeout)
        except Exception:
            self.graph.close()
            raise
        caps = self.graph.caps
        if caps is not None and caps.scheduler is not None:
            self.graph.start_anti_entropy(1.0)
            self.presence = Presence(self.graph, f"pydsr_{agent_id}")
            self.presence.start()

    def _join_or_seed(self, path: str, timeout: float) -> None:
        """A file seeds a new graph; a live graph is joined and the file left unread (the live
        graph is newer than any file: an agent restarted with its file must not turn the
        others' values back)."""
        g = self.graph
        caps = g.caps
        if caps is not None:
            peers = (
                caps.snapshots.discover_peers(min(timeout, DISCOVERY_TIMEOUT_S))
                if caps.snapshots is not None
                else caps.transport.peers()
            )
            if peers:
                try:
                    g.join(timeout=timeout)
                    log.info(
                        "graph %r is live (agents %s): joined it; %s not loaded",
                        g.name,
                        sorted(peers),
                        path,
                    )
                    return
                except dsr.JoinTimeout:
                    pass  # only joiners around (agents started together): seed
        load_world(g, path, register_types=True)

    @property
    def ready(self) -> bool:
        """Whether the replica has the graph and reached its peers (an extension; the
        constructor returns only once it is)."""
        return self.graph.ready

    def __enter__(self) -> DSRGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Leave the graph (an extension: CORTEX's DSRGraph lives as long as the process)."""
        if self.presence is not None:
            self.presence.leave()
            self.presence = None
        self.graph.close()

    # --- conversion -----------------------------------------------------------------------

    def _node(self, n: dsr.Node) -> Node:
        out = Node.__new__(Node)
        out.agent_id = n.creator
        out._type, out._name, out._id = n.type, n.name, n.id
        out._attrs = type(Node(0, "world").attrs)()
        _from_native_attrs(out._attrs, n.attrs)
        out._edges = {}
        for e in self.graph.out_edges(n.id):
            out._edges[(e.destination, e.type)] = self._edge(e)
        return out

    def _edge(self, e: dsr.Edge) -> Edge:
        out = Edge(e.destination, e.origin, e.type, self.agent_id)
        for a in e.attrs.values():
            out.agent_id = a.agent_id
            break
        _from_native_attrs(out.attrs, e.attrs)
        return out

    # --- nodes ----------------------------------------------------------------------------

    def get_node(self, ref: Ref) -> Node | None:
        n = self.graph.find_node(ref)
        return None if n is None else self._node(n)

    def get_node_root(self) -> Node | None:
        return self.get_node("root")

    def insert_node(self, node: Node) -> int | None:
        if node.name and self.graph.id_of(node.name) is not None:
            return None
        values, types = _to_native_attrs(node.attrs, self.graph.registry)
        try:
            nid = self.graph.insert_node(node.type, node.name or None, values, attr_types=types)
        except DSRError as exc:
            log.warning("insert_node(%r) failed: %s", node.name, exc)
            return None
        node._id = nid
        if not node.name:
            node._name = self.graph.name_of(nid) or ""
        return nid

    def update_node(self, node: Node) -> bool:
        """Write back an edited copy: what changed is written, what the caller removed from
        its copy is deleted, everything else is left alone (as CORTEX does)."""
        g = self.graph
        current = g.find_node(node.id) if node.id else g.find_node(node.name)
        if current is None or current.name != node.name or current.type != node.type:
            return False
        values, types = _changed(node.attrs, current.attrs, g.registry)
        removed = [k for k in current.attrs if k not in node.attrs]
        try:
            with g.batch():
                if values:
                    g.update_node(current.id, values, attr_types=types)
                for k in removed:
                    g.delete_attr(current.id, k)
        except DSRError as exc:
            log.warning("update_node(%r) failed: %s", node.name, exc)
            return False
        return True

    def delete_node(self, ref: Ref) -> bool:
        try:
            self.graph.delete_node(ref)
        except DSRError:
            return False
        return True

    def get_nodes_by_type(self, type: str) -> list[Node]:
        return [self._node(n) for n in self.graph.nodes(type)]

    def get_name_from_id(self, nid: int) -> str | None:
        return self.graph.name_of(nid)

    def get_id_from_name(self, name: str) -> int | None:
        return self.graph.id_of(name)

    # --- edges ----------------------------------------------------------------------------

    def get_edge(self, frm: Ref, to: Ref, type: str) -> Edge | None:
        e = self.graph.find_edge(frm, to, type)
        return None if e is None else self._edge(e)

    def insert_or_assign_edge(self, edge: Edge) -> bool:
        """Insert the edge, or write the attributes of the copy that changed."""
        current = self.graph.find_edge(edge.origin, edge.destination, edge.type)
        values, types = _changed(edge.attrs, current.attrs if current else {}, self.graph.registry)
        try:
            self.graph.insert_or_assign_edge(
                edge.origin, edge.destination, edge.type, values, attr_types=types
            )
        except DSRError as exc:
            log.warning("insert_or_assign_edge(%r) failed: %s", edge, exc)
            return False
        return True

    def delete_edge(self, frm: Ref, to: Ref, type: str) -> bool:
        return self.graph.delete_edge(frm, to, type)

    def get_edges_by_type(self, type: str) -> list[Edge]:
        return [self._edge(e) for e in self.graph.edges(type)]

    def get_edges_to_id(self, nid: int) -> list[Edge]:
        try:
            return [self._edge(e) for e in self.graph.in_edges(nid)]
        except DSRError:
            return []

    def write_to_json_file(self, path: str, skip_attrs: Sequence[str] = ()) -> None:
        save_world(self.graph, path, skip_attrs)


class rt_api:
    """``rt_api(g)``: RT edges with CORTEX's ``parent``/``level`` bookkeeping."""

    def __init__(self, g: DSRGraph) -> None:
        self._g = g
        self._rt = g.graph.rt

    def insert_or_assign_edge_RT(
        self, node: Node, to: int, translation: Sequence[float], rotation_euler: Sequence[float]
    ) -> None:
        try:
            self._rt.insert_or_assign(node.id, to, translation, rotation_euler)
        except DSRError as exc:
            raise RuntimeError(str(exc)) from None

    def get_edge_RT(self, node: Node, to: int) -> Edge | None:
        return self._g.get_edge(node.id, to, "RT")

    def get_RT_pose_from_parent(self, node: Node) -> Array | None:
        p = self._rt.parent_of(node.id)
        return None if p is None else self._rt.edge_matrix(p, node.id)

    def get_edge_RT_as_rtmat(self, edge: Edge, timestamp: int = 0) -> Array | None:
        try:
            return self._rt.edge_matrix(edge.origin, edge.destination, timestamp)
        except DSRError:
            return None

    def get_translation(self, node_id: int, to: int, timestamp: int = 0) -> Array | None:
        try:
            return self._rt.edge_matrix(node_id, to, timestamp)[:3, 3].copy()
        except DSRError:
            return None


class inner_api:
    """``inner_api(g)``. Quirk kept: the FIRST positional argument (named ``orig``) is the frame
    the result is expressed in; a vector given is a point in the second frame."""

    def __init__(self, g: DSRGraph) -> None:
        self._rt = g.graph.rt

    def get_transformation_matrix(self, orig: Ref, dest: Ref, timestamp: int = 0) -> Array | None:
        try:
            return self._rt.transform(orig, dest, timestamp)
        except DSRError:
            return None

    def get_transformation_matrix_at(self, orig: Ref, dest: Ref, stamp: int) -> Array:
        """(An extension, as tf2's ``lookupTransform(target, source, time)``.) ``orig <- dest``
        as the graph had it at ``stamp`` (ns), each RT edge interpolated between its recorded
        poses (:meth:`dsr.rt.RTAPI.transform_at`). Raises :class:`dsr.OutsideHistory`, naming
        the edge and the span it holds, rather than returning None: the caller learns why."""
        return self._rt.transform_at(orig, dest, stamp)

    def transform(self, orig: Ref, *args: Any, timestamp: int = 0, **kw: Any) -> Array | None:
        vector, dest, ts = _split_args(args, kw, 3, timestamp)
        m = self.get_transformation_matrix(orig, dest, ts)
        if m is None:
            return None
        if vector is None:
            return m[:3, 3].copy()
        p = np.append(np.asarray(vector, dtype=float).reshape(3), 1.0)
        out: Array = (m @ p)[:3]
        return out

    def transform_axis(self, orig: Ref, *args: Any, timestamp: int = 0, **kw: Any) -> Array | None:
        vector, dest, ts = _split_args(args, kw, 6, timestamp)
        if vector is None:
            vector = np.zeros(6)
        try:
            return self._rt.transform_pose(orig, vector, dest, ts)
        except DSRError:
            return None

    def get_rotation_matrix(self, orig: Ref, dest: Ref, timestamp: int = 0) -> Array | None:
        m = self.get_transformation_matrix(orig, dest, timestamp)
        return None if m is None else m[:3, :3].copy()

    def get_translation_vector(self, orig: Ref, dest: Ref, timestamp: int = 0) -> Array | None:
        m = self.get_transformation_matrix(orig, dest, timestamp)
        return None if m is None else m[:3, 3].copy()

    def get_euler_xyz_angles(self, orig: Ref, dest: Ref, timestamp: int = 0) -> Array | None:
        m = self.get_transformation_matrix(orig, dest, timestamp)
        return None if m is None else euler_from_matrix(m[:3, :3])


def _split_args(
    args: tuple[Any, ...], kw: dict[str, Any], size: int, timestamp: int
) -> tuple[Any, Ref, int]:
    """Accept ``(dest[, ts])`` or ``(vector, dest[, ts])`` and the ``dest=`` keyword."""
    vector = kw.pop("vector", None)
    dest = kw.pop("dest", None)
    if kw:
        raise TypeError(f"unexpected keyword arguments {sorted(kw)}")
    rest = list(args)
    if rest and not isinstance(rest[0], int | str):
        vector = rest.pop(0)
    if dest is None:
        if not rest:
            raise TypeError("missing the second frame")
        dest = rest.pop(0)
    if rest:
        timestamp = int(rest.pop(0))
    if vector is not None and np.asarray(vector).size != size:
        raise TypeError(f"the vector must have {size} values")
    return vector, dest, timestamp
