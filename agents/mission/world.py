"""What the deliberative agents believe about the world, read from the graph.

:func:`believed` is the pose an agent plans with: the simulation handler's opinion
(``virtual_RT``: perception corrected by physics, and kept while perception cannot see the
object) when there is one, else the perceived pose through the RT tree. :func:`perceived` is
what perception itself says, and only if it said it at or after a given time: the check that a
goal holds reads it, so a goal is never taken as reached from a belief or a plan.
"""

from __future__ import annotations

import numpy as np

from dsr import DSRError, Graph
from dsr.rtmath import Array, make_rt

__all__ = ["believed", "perceived", "tool_pose"]


def believed(g: Graph, name: str, root: str = "root") -> Array | None:
    """The object's pose from ``root`` (4x4, mm) as the agents believe it; None if unknown."""
    if not g.has_node(name):
        return None
    e = g.find_edge(root, name, "virtual_RT")
    if e is not None:
        t, r = e.attrs.get("rt_translation"), e.attrs.get("rt_rotation_euler_xyz")
        if t is not None and r is not None:
            tv, rv = np.asarray(t.value, float), np.asarray(r.value, float)
            if tv.shape == (3,) and rv.shape == (3,) and np.all(np.isfinite([*tv, *rv])):
                return make_rt(tv, rv)
    try:
        pose: Array = g.rt.transform(root, name)
    except DSRError:
        return None
    return pose


def perceived(g: Graph, name: str, since_ns: int, root: str = "root") -> Array | None:
    """The object's perceived pose from ``root``, if its RT edge was written at or after
    ``since_ns`` (wall ns of the writer); None otherwise."""
    if not g.has_node(name):
        return None
    parent = g.rt.parent_of(name)
    if parent is None:
        return None
    e = g.find_edge(parent, name, "RT")
    if e is None:
        return None
    t = e.attrs.get("rt_translation")
    if t is None or t.timestamp < since_ns:
        return None
    try:
        pose: Array = g.rt.transform(root, name)
    except DSRError:
        return None
    return pose


def tool_pose(g: Graph, gripper: str, root: str = "root") -> Array | None:
    """The gripper's pose from ``root`` as the arm controller last wrote it."""
    try:
        pose: Array = g.rt.transform(root, gripper)
    except DSRError:
        return None
    return pose
