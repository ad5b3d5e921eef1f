"""Checks of a replica's structural invariants (used by tests, benchmarks and ``cortex``).

``violations(graph)`` returns a list of sentences, empty when the replica is sound:
no dangling edges (invariant 3), the RT tree is a tree with one parent per child and made of RT
edges only (invariant 5), and the anti-entropy digest matches the stored entries.
``registers(graph)`` lists the stored registers with their stamps, for checkers that compare
what replicas hold with what was written.
"""

from __future__ import annotations

from typing import Any

from dsr._core import Core
from dsr.clock import Stamp
from dsr.graph import Graph
from dsr.model import RT

__all__ = ["Register", "registers", "violations"]

Register = tuple[Any, ...]
"""A register's key: ``("N", id)`` a node record, ``("G", id)`` a grave, ``("E", from, to,
type)`` an edge record, ``("A", id, name)`` a node attribute, ``("B", from, to, type, name)``
an edge attribute (a deleted attribute stays a register, with value None)."""


def violations(graph: Graph) -> list[str]:
    """What is wrong with the replica's stored state (empty: nothing)."""
    core = graph._core  # noqa: SLF001 - the checker reads the replica's stored state
    with graph._lock:  # noqa: SLF001
        return [*_stored(core), *_tree(core), *_digest(core)]


def registers(graph: Graph) -> dict[Register, Stamp]:
    """Every register the replica stores, with its stamp ``(hlc, agent)``."""
    core = graph._core  # noqa: SLF001 - the checker reads the replica's stored state
    out: dict[Register, Stamp] = {}
    with graph._lock:  # noqa: SLF001
        for nid, rec in core.nodes.items():
            out[("N", nid)] = (rec.hlc, rec.agent)
        for nid, stamp in core.graves.items():
            out[("G", nid)] = stamp
        for key, erec in core.edges.items():
            out[("E", *key)] = (erec.hlc, erec.agent)
        for nid, attrs in core.nattrs.items():
            for name, a in attrs.items():
                out[("A", nid, name)] = (a.hlc, a.agent_id)
        for key, attrs in core.eattrs.items():
            for name, a in attrs.items():
                out[("B", *key, name)] = (a.hlc, a.agent_id)
    return out


def _stored(core: Core) -> list[str]:
    out: list[str] = []
    for key in core.edges:
        fr, to, _ = key
        if fr not in core.nodes or to not in core.nodes:
            out.append(f"stored edge {key} names a node that is not stored")
        if fr in core.graves or to in core.graves:
            out.append(f"edge {key} survives a deleted endpoint")
    for nid in core.nattrs:
        if nid not in core.nodes:
            out.append(f"attributes of node {nid} survive without the node")
    for key in core.eattrs:
        if key not in core.edges:
            out.append(f"attributes of edge {key} survive without the edge")
    return out


def _tree(core: Core) -> list[str]:
    out: list[str] = []
    rt_in: dict[int, int] = {}
    for key in core.edges:
        if key[2] == RT and core.edge_visible(key):
            rt_in[key[1]] = rt_in.get(key[1], 0) + 1
    for child, n in rt_in.items():
        if n > 1:
            out.append(f"node {child} has {n} visible RT parents")
    tree = core.rt.tree
    for child, parent in tree.items():
        rec = core.edges.get((parent, child, RT))
        if rec is None or not rec.alive:
            out.append(f"tree edge {parent}->{child} is not a live RT edge")
        if not (core.visible(parent) and core.visible(child)):
            out.append(f"tree edge {parent}->{child} has an invisible end")
    for start in tree:
        seen = {start}
        cur = tree.get(start)
        while cur is not None:
            if cur in seen:
                out.append(f"RT cycle through node {start}")
                break
            seen.add(cur)
            cur = tree.get(cur)
    return out


def _digest(core: Core) -> list[str]:
    if core.recompute_buckets() != core.buckets:
        return ["anti-entropy digest does not match the stored entries"]
    return []
