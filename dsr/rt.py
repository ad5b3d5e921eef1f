"""The RT (geometric) API of a graph: frames, poses and transforms between any two frames.

Units are CORTEX's: millimetres and radians, rotation ``T * Rx * Ry * Rz``. RT edges go from
parent to child and form a tree (see :mod:`dsr._rttree`); ``virtual_RT`` edges carry the same
attributes but are symbolic and never enter the tree.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import AbstractContextManager
from typing import Any, Protocol

import numpy as np

from dsr._posehist import compose, inverse, matrix_of
from dsr._rttree import BeforeHistory, RTTree
from dsr.errors import DSRError, EdgeNotFound, OutsideHistory, RTCycle
from dsr.model import RT, VIRTUAL_RT, Attribute, EdgeKey, NodeRef
from dsr.rtmath import Array, invert, make_rt, pose_from_matrix
from dsr.values import ValueType

__all__ = ["RTAPI", "RTHost"]

_POSE_TYPES = {"rt_translation": ValueType.FLOAT_VEC, "rt_rotation_euler_xyz": ValueType.FLOAT_VEC}


def _vec3(v: Sequence[float] | Array, what: str) -> list[float]:
    arr = np.asarray(v, dtype=float).reshape(-1)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise DSRError(f"{what} must be 3 finite numbers, got {v!r}")
    return [float(x) for x in arr]


class RTHost(Protocol):
    """What the RT API uses of its graph, all through one declared accessor (the graph's):
    the replica's lock, resolving a node, the RT tree and the stored attributes (read under
    the lock), and the graph's public writes."""

    @property
    def lock(self) -> AbstractContextManager[Any]: ...
    @property
    def tree(self) -> RTTree: ...

    def resolve(self, ref: NodeRef) -> int: ...

    def node_attrs(self, nid: int) -> Mapping[str, Attribute]: ...

    def edge_attrs(self, key: EdgeKey) -> Mapping[str, Attribute]: ...

    def pose_history(self, key: EdgeKey) -> list[tuple[int, Array, Array]]: ...

    def name_of(self, nid: int) -> str: ...

    def batch(self) -> AbstractContextManager[Any]: ...

    def update_node(self, ref: NodeRef, attrs: Mapping[str, Any]) -> None: ...

    def delete_edge(self, fr: NodeRef, to: NodeRef, type: str) -> bool: ...

    def insert_or_assign_edge(
        self,
        fr: NodeRef,
        to: NodeRef,
        type: str,
        attrs: Mapping[str, Any] | None = None,
        *,
        attr_types: Mapping[str, ValueType | int] | None = None,
        timestamp: int | None = None,
    ) -> EdgeKey: ...


def _outside(g: RTHost, exc: BeforeHistory, stamp: int) -> OutsideHistory:
    p, c, _ = exc.key
    edge = f"{g.name_of(p)!r} -> {g.name_of(c)!r}"
    if exc.span is None:
        return OutsideHistory(
            f"RT edge {edge} has no recorded pose: none at {stamp}", edge, None, stamp
        )
    first, last = exc.span
    return OutsideHistory(
        f"RT edge {edge} holds poses from {first} to {last} ns (its history: "
        f"{(last - first) / 1e9:.3f} s); {stamp} is {(first - stamp) / 1e9:.3f} s before "
        "the first (a later stamp, or a longer history_s / history for the graph)",
        edge,
        exc.span,
        stamp,
    )


class RTAPI:
    """``graph.rt``: set and read RT edges, and transform between frames."""

    def __init__(self, host: RTHost) -> None:
        self._g = host

    # --- writing ------------------------------------------------------------------------------

    def check_no_cycle(self, parent: int, child: int) -> None:
        """RTCycle if an RT edge ``parent -> child`` would close a cycle."""
        tree = self._g.tree
        if child in tree.chain(parent):
            raise RTCycle(
                f"an RT edge {parent} -> {child} would close a cycle: {child} is an ancestor "
                f"of {parent}"
            )

    def insert_or_assign(
        self,
        parent: NodeRef,
        child: NodeRef,
        translation: Sequence[float] | Array,
        rotation: Sequence[float] | Array,
        *,
        timestamp: int | None = None,
    ) -> None:
        """Set ``child``'s pose in ``parent`` (re-parenting it if needed); keeps the child's
        ``parent`` and ``level`` attributes right, as CORTEX does."""
        g = self._g
        t = _vec3(translation, "translation")
        r = _vec3(rotation, "rotation")
        with g.batch():
            p = g.resolve(parent)
            c = g.resolve(child)
            if p == c:
                raise RTCycle(f"node {p} cannot be its own RT parent")
            self.check_no_cycle(p, c)
            old = g.tree.parent_of(c)
            if old is not None and old != p:
                g.delete_edge(old, c, RT)
            level = g.node_attrs(p).get("level")
            plevel = level.value if level is not None and level.value is not None else 0
            cattrs = g.node_attrs(c)
            want = {"parent": p, "level": plevel + 1}
            stale = {k: v for k, v in want.items() if (a := cattrs.get(k)) is None or a.value != v}
            if stale:
                g.update_node(c, stale)
            g.insert_or_assign_edge(
                p,
                c,
                RT,
                {"rt_translation": t, "rt_rotation_euler_xyz": r},
                attr_types=_POSE_TYPES,
                timestamp=timestamp,
            )

    def set_virtual(
        self,
        parent: NodeRef,
        child: NodeRef,
        translation: Sequence[float] | Array,
        rotation: Sequence[float] | Array,
        *,
        timestamp: int | None = None,
    ) -> None:
        """Write a ``virtual_RT`` edge (a pose opinion outside the RT tree)."""
        self._g.insert_or_assign_edge(
            parent,
            child,
            VIRTUAL_RT,
            {
                "rt_translation": _vec3(translation, "translation"),
                "rt_rotation_euler_xyz": _vec3(rotation, "rotation"),
            },
            attr_types=_POSE_TYPES,
            timestamp=timestamp,
        )

    # --- reading ------------------------------------------------------------------------------

    def parent_of(self, child: NodeRef) -> int | None:
        g = self._g
        with g.lock:
            return g.tree.parent_of(g.resolve(child))

    def children_of(self, parent: NodeRef) -> list[int]:
        g = self._g
        with g.lock:
            return sorted(g.tree.children_of(g.resolve(parent)))

    def get_pose(self, parent: NodeRef, child: NodeRef, timestamp: int = 0) -> tuple[Array, Array]:
        """(translation mm, euler xyz rad) of ``child`` in ``parent``; EdgeNotFound if absent.

        Without a timestamp the stored values are returned as written (Euler angles are not
        unique: a decomposition of the matrix could give an equivalent triple)."""
        g = self._g
        if not timestamp:
            with g.lock:
                p, c = g.resolve(parent), g.resolve(child)
                attrs = g.edge_attrs((p, c, RT))
                t, r = attrs.get("rt_translation"), attrs.get("rt_rotation_euler_xyz")
                if (
                    g.tree.parent_of(c) == p
                    and t is not None
                    and r is not None
                    and t.value is not None
                    and r.value is not None
                ):
                    return t.value.astype(float), r.value.astype(float)
        m = self.edge_matrix(parent, child, timestamp)
        pose = pose_from_matrix(m)
        return pose[:3], pose[3:]

    def edge_matrix(self, parent: NodeRef, child: NodeRef, timestamp: int = 0) -> Array:
        g = self._g
        with g.lock:
            p, c = g.resolve(parent), g.resolve(child)
            if g.tree.parent_of(c) != p:
                raise EdgeNotFound(f"no RT edge {parent!r} -> {child!r}")
            if not timestamp:
                attrs = g.edge_attrs((p, c, RT))
                t, r = attrs.get("rt_translation"), attrs.get("rt_rotation_euler_xyz")
                if t is not None and r is not None and t.value is not None and r.value is not None:
                    return make_rt(t.value, r.value)
            return g.tree.edge_matrix((p, c, RT), timestamp)

    def history(self, parent: NodeRef, child: NodeRef) -> list[tuple[int, Array, Array]]:
        """The stored poses of an RT edge, oldest first: (timestamp ns, translation, euler)."""
        g = self._g
        with g.lock:
            key = (g.resolve(parent), g.resolve(child), RT)
            return g.pose_history(key)

    def transform(self, dest: NodeRef, src: NodeRef, timestamp: int = 0) -> Array:
        """The 4x4 matrix mapping points in frame ``src`` to frame ``dest``.

        With ``timestamp`` (ns), each RT edge on the path uses its stored pose nearest to it.
        Raises DSRError if the two frames are not in the same RT tree.
        """
        g = self._g
        with g.lock:
            d, s = g.resolve(dest), g.resolve(src)
            m = g.tree.transform(d, s, timestamp)
        if m is None:
            raise DSRError(f"frames {dest!r} and {src!r} are not connected by RT edges")
        return m.copy()

    def transform_at(self, dest: NodeRef, src: NodeRef, stamp: int) -> Array:
        """The 4x4 matrix mapping points in frame ``src`` to frame ``dest`` as the graph had
        it at ``stamp`` (ns, on the writers' wall clocks, as attribute timestamps are), like
        tf2's ``lookupTransform(target, source, time)``: each RT edge on the path is
        interpolated between the two poses of its history around ``stamp`` (translation
        linearly, rotation by slerp); at or after its last pose, that pose (it holds until
        changed). The path is the RT tree as it is now.

        Raises OutsideHistory, naming the edge and the span it holds, when an edge's history
        begins after ``stamp`` (it was written later, or its older poses have been dropped:
        see the graph's ``history`` and ``history_s``), and DSRError when the two frames are
        not in the same RT tree."""
        if isinstance(stamp, bool) or not isinstance(stamp, int | np.integer):
            raise DSRError(f"a stamp is an int of ns, got {stamp!r}")
        g = self._g
        with g.lock:
            d, s = g.resolve(dest), g.resolve(src)
            try:
                root_d, wd = g.tree.pose_at(d, int(stamp))
                root_s, ws = g.tree.pose_at(s, int(stamp))
            except BeforeHistory as exc:
                raise _outside(g, exc, int(stamp)) from None
        if root_d != root_s:
            raise DSRError(f"frames {dest!r} and {src!r} are not connected by RT edges")
        return np.array(matrix_of(compose(inverse(wd), ws)))

    def transform_point(
        self, dest: NodeRef, point: Sequence[float] | Array, src: NodeRef, timestamp: int = 0
    ) -> Array:
        """A point (mm) given in ``src`` expressed in ``dest``."""
        p = np.ones(4)
        p[:3] = _vec3(point, "point")
        return (self.transform(dest, src, timestamp) @ p)[:3]

    def transform_pose(
        self, dest: NodeRef, pose: Sequence[float] | Array, src: NodeRef, timestamp: int = 0
    ) -> Array:
        """A 6-DoF pose ``[x, y, z, a, b, c]`` given in ``src`` expressed in ``dest``."""
        arr = np.asarray(pose, dtype=float).reshape(-1)
        if arr.shape != (6,):
            raise DSRError(f"a pose is 6 numbers [x, y, z, a, b, c], got {pose!r}")
        m = self.transform(dest, src, timestamp) @ make_rt(arr[:3], arr[3:])
        return pose_from_matrix(m)

    def world_pose(self, node: NodeRef, timestamp: int = 0) -> Array:
        """The 4x4 pose of ``node`` in the root of its RT tree."""
        g = self._g
        with g.lock:
            return g.tree.world(g.resolve(node), timestamp)[1].copy()

    @staticmethod
    def invert(m: Array) -> Array:
        return invert(m)
