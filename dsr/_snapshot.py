"""Columnar snapshots of a whole replica, and their bulk load into an empty one (private).

A joiner applies tens of thousands of entries at once; going through the per-operation path
costs several microseconds an entry. A snapshot instead carries one column per field and
kind of entry, validated column by column, and an empty replica builds its tables directly.
A replica that is not empty merges the same entries one by one, with the usual rules.
"""

from __future__ import annotations

from typing import Any

from dsr._admit import ROOT_TYPE, cut
from dsr._core import Core, EdgeRec, NodeRec, keep_newer
from dsr._fields import wire_attribute
from dsr._ops import (
    KIND_A,
    KIND_B,
    KIND_E,
    KIND_G,
    KIND_N,
    EdgeAttrOp,
    EdgeOp,
    GraveOp,
    NodeAttrOp,
    NodeOp,
    Op,
    new_op,
)
from dsr.errors import MalformedMessage
from dsr.model import RT, Attribute
from dsr.registry import Registry
from dsr.values import to_wire

__all__ = ["bulk_load", "decode_columns", "encode_columns", "ops_from_columns"]

_U64 = 1 << 64
_U32 = 1 << 32
# (name, number of columns) of each group, in body order
_GROUPS = (("G", 3), ("N", 6), ("A", 7), ("E", 6), ("B", 9))


def encode_columns(core: Core, reg: Registry) -> list[list[Any]]:
    codes = reg.attribute_codes
    g_id, g_h, g_a = [], [], []
    for nid, (h, a) in core.graves.items():
        g_id.append(nid)
        g_h.append(h)
        g_a.append(a)
    n_id, n_name, n_type, n_cr, n_h, n_a = [], [], [], [], [], []
    for nid, r in core.nodes.items():
        n_id.append(nid)
        n_name.append(r.name)
        n_type.append(r.type)
        n_cr.append(r.creator)
        n_h.append(r.hlc)
        n_a.append(r.agent)
    a_cols: list[list[Any]] = [[] for _ in range(7)]
    a_id, a_name, a_tag, a_val, a_ts, a_h, a_ag = a_cols
    for nid, attrs in core.nattrs.items():
        for name, at in attrs.items():
            a_id.append(nid)
            a_name.append(codes.get(name, name))
            a_tag.append(int(at.type))
            a_val.append(None if at.value is None else to_wire(at.type, at.value))
            a_ts.append(None if at.timestamp == at.hlc else at.timestamp)
            a_h.append(at.hlc)
            a_ag.append(at.agent_id)
    e_cols: list[list[Any]] = [[] for _ in range(6)]
    e_fr, e_to, e_ty, e_al, e_h, e_a = e_cols
    for (fr, to, ty), er in core.edges.items():
        e_fr.append(fr)
        e_to.append(to)
        e_ty.append(ty)
        e_al.append(er.alive)
        e_h.append(er.hlc)
        e_a.append(er.agent)
    b_cols: list[list[Any]] = [[] for _ in range(9)]
    b_fr, b_to, b_ty, b_name, b_tag, b_val, b_ts, b_h, b_ag = b_cols
    for (fr, to, ty), attrs in core.eattrs.items():
        for name, at in attrs.items():
            b_fr.append(fr)
            b_to.append(to)
            b_ty.append(ty)
            b_name.append(codes.get(name, name))
            b_tag.append(int(at.type))
            b_val.append(None if at.value is None else to_wire(at.type, at.value))
            b_ts.append(None if at.timestamp == at.hlc else at.timestamp)
            b_h.append(at.hlc)
            b_ag.append(at.agent_id)
    return [g_id, g_h, g_a, n_id, n_name, n_type, n_cr, n_h, n_a, *a_cols, *e_cols, *b_cols]


# --- validation ------------------------------------------------------------------------------


def _ints(col: Any, hi: int, what: str) -> list[int]:
    if type(col) is not list:
        raise MalformedMessage(f"snapshot column {what} must be a list")
    if col and (set(map(type, col)) != {int} or min(col) < 0 or max(col) >= hi):
        raise MalformedMessage(f"snapshot column {what} must hold ints in [0, {hi})")
    return col


def _strs(col: Any, what: str) -> list[str]:
    if type(col) is not list:
        raise MalformedMessage(f"snapshot column {what} must be a list")
    if col and (set(map(type, col)) != {str} or not all(col) or max(map(len, col)) > 1024):
        raise MalformedMessage(f"snapshot column {what} must hold non-empty strings")
    return col


def _names(col: Any, reg: Registry, what: str) -> list[str]:
    if type(col) is not list:
        raise MalformedMessage(f"snapshot column {what} must be a list")
    codes = reg.code_names
    out = []
    for x in col:
        if type(x) is int:
            if not 0 <= x < len(codes):
                raise MalformedMessage(f"snapshot: unknown attribute code {x}")
            out.append(codes[x])
        elif type(x) is str and x and len(x) <= 1024:
            out.append(x)
        else:
            raise MalformedMessage(f"snapshot column {what}: bad attribute name {cut(x)}")
    return out


def _attrs(
    tags: Any, vals: Any, ts: Any, hlcs: list[int], agents: list[int], what: str
) -> list[Attribute]:
    if not all(type(c) is list for c in (tags, vals, ts)):
        raise MalformedMessage(f"snapshot {what}: tags, values and timestamps must be lists")
    return [
        wire_attribute(tag, raw, t, h, a, what, "snapshot")
        for tag, raw, t, h, a in zip(tags, vals, ts, hlcs, agents, strict=True)
    ]


def decode_columns(body: Any, reg: Registry) -> dict[str, list[Any]]:
    """Validate a snapshot body; returns its columns by name. Raises MalformedMessage."""
    total = sum(n for _, n in _GROUPS)
    if type(body) is not list or len(body) != total:
        raise MalformedMessage(f"a snapshot has {total} columns")
    i = 0
    groups: dict[str, list[Any]] = {}
    for name, n in _GROUPS:
        cols = body[i : i + n]
        i += n
        if any(type(c) is not list for c in cols) or len({len(c) for c in cols}) > 1:
            raise MalformedMessage(f"snapshot group {name}: columns of unequal length")
        groups[name] = cols
    g_id, g_h, g_a = groups["G"]
    n_id, n_name, n_type, n_cr, n_h, n_a = groups["N"]
    a_id, a_name, a_tag, a_val, a_ts, a_h, a_a = groups["A"]
    e_fr, e_to, e_ty, e_al, e_h, e_a = groups["E"]
    b_fr, b_to, b_ty, b_name, b_tag, b_val, b_ts, b_h, b_a = groups["B"]
    if e_al and set(map(type, e_al)) != {bool}:
        raise MalformedMessage("snapshot column E.alive must hold bools")
    out = {
        "g_id": _ints(g_id, _U64, "G.id"),
        "g_hlc": _ints(g_h, _U64, "G.hlc"),
        "g_agent": _ints(g_a, _U32, "G.agent"),
        "n_id": _ints(n_id, _U64, "N.id"),
        "n_name": _strs(n_name, "N.name"),
        "n_type": _strs(n_type, "N.type"),
        "n_creator": _ints(n_cr, _U32, "N.creator"),
        "n_hlc": _ints(n_h, _U64, "N.hlc"),
        "n_agent": _ints(n_a, _U32, "N.agent"),
        "a_id": _ints(a_id, _U64, "A.id"),
        "a_name": _names(a_name, reg, "A.name"),
        "e_from": _ints(e_fr, _U64, "E.from"),
        "e_to": _ints(e_to, _U64, "E.to"),
        "e_type": _strs(e_ty, "E.type"),
        "e_alive": e_al,
        "e_hlc": _ints(e_h, _U64, "E.hlc"),
        "e_agent": _ints(e_a, _U32, "E.agent"),
        "b_from": _ints(b_fr, _U64, "B.from"),
        "b_to": _ints(b_to, _U64, "B.to"),
        "b_type": _strs(b_ty, "B.type"),
        "b_name": _names(b_name, reg, "B.name"),
    }
    out["a_attr"] = _attrs(
        a_tag, a_val, a_ts, _ints(a_h, _U64, "A.hlc"), _ints(a_a, _U32, "A.agent"), "A"
    )
    out["b_attr"] = _attrs(
        b_tag, b_val, b_ts, _ints(b_h, _U64, "B.hlc"), _ints(b_a, _U32, "B.agent"), "B"
    )
    return out


def ops_from_columns(c: dict[str, list[Any]]) -> list[Op]:
    """The same entries as parsed operations, node records first (for a non-empty replica)."""
    ops: list[Op] = [
        new_op(GraveOp, (KIND_G, i, h, a))
        for i, h, a in zip(c["g_id"], c["g_hlc"], c["g_agent"], strict=True)
    ]
    ops += [
        new_op(NodeOp, (KIND_N, *row))
        for row in zip(
            c["n_id"],
            c["n_name"],
            c["n_type"],
            c["n_creator"],
            c["n_hlc"],
            c["n_agent"],
            strict=True,
        )
    ]
    ops += [
        new_op(NodeAttrOp, (KIND_A, i, n, a))
        for i, n, a in zip(c["a_id"], c["a_name"], c["a_attr"], strict=True)
    ]
    ops += [
        new_op(EdgeOp, (KIND_E, (f, t, ty), al, h, a))
        for f, t, ty, al, h, a in zip(
            c["e_from"], c["e_to"], c["e_type"], c["e_alive"], c["e_hlc"], c["e_agent"], strict=True
        )
    ]
    ops += [
        new_op(EdgeAttrOp, (KIND_B, (f, t, ty), n, a))
        for f, t, ty, n, a in zip(
            c["b_from"], c["b_to"], c["b_type"], c["b_name"], c["b_attr"], strict=True
        )
    ]
    return ops


def bulk_load(core: Core, c: dict[str, list[Any]]) -> None:
    """Load validated snapshot columns into the empty replica ``core``: the same state as
    merging every entry in turn (the same checks included), built table by table. Fires no
    events."""
    if not core.is_empty():
        raise RuntimeError("bulk_load needs an empty replica")
    parked: list[Op] = []
    top = max(
        core.max_hlc,
        _load_graves(core, c),
        _load_nodes(core, c),
        _load_node_attrs(core, c, parked),
        _load_edges(core, c, parked),
        _load_edge_attrs(core, c, parked),
    )
    for key, attrs in core.eattrs.items():
        if key[2] == RT and "rt_translation" in attrs:
            core.rt.pose_changed(key, attrs)
    want, core.want_events = core.want_events, False
    try:
        for child in {k[1] for k in core.edges_by_type.get(RT, ())}:
            core.rt.refresh(child)
    finally:
        core.want_events = want
    core.buckets = core.recompute_buckets()
    core.touched.forget_all()  # (loaded without touches)
    core.max_hlc = top
    for op in parked:  # entries whose node or edge the snapshot lacks: the usual path
        core.merge(op)


def _load_graves(core: Core, c: dict[str, list[Any]]) -> int:
    top = 0
    graves = core.graves
    for nid, h, a in zip(c["g_id"], c["g_hlc"], c["g_agent"], strict=True):
        st = (h, a)
        entry: Any = (KIND_G, nid, h, a)  # (checked by position: no named tuple needed)
        if core.op_refused(entry):
            continue
        top = max(top, h)
        if graves.get(nid, st) <= st:
            graves[nid] = st
    return top


def _load_nodes(core: Core, c: dict[str, list[Any]]) -> int:
    top = 0
    graves, nodes = core.graves, core.nodes
    for nid, name, typ, cr, h, a in zip(
        c["n_id"], c["n_name"], c["n_type"], c["n_creator"], c["n_hlc"], c["n_agent"], strict=True
    ):
        entry: Any = (KIND_N, nid, name, typ, cr, h, a)  # (checked by position)
        if core.op_refused(entry):
            continue
        if nid in graves:
            if typ != ROOT_TYPE:
                continue
            del graves[nid]  # the root outlives its grave (as in Core._merge_node)
        top = max(top, h)
        old = nodes.get(nid)
        if old is None or (old.hlc, old.agent) > (h, a):
            nodes[nid] = NodeRec(name, typ, cr, h, a)
    for nid, rec in nodes.items():
        core.by_type.setdefault(rec.type, set()).add(nid)
        core.name_members.setdefault(rec.name, []).append(nid)
    for name in core.name_members:
        core.owner[name] = core.pick_owner(name)
    return top


def _load_node_attrs(core: Core, c: dict[str, list[Any]], parked: list[Op]) -> int:
    top = 0
    graves, nodes, nattrs = core.graves, core.nodes, core.nattrs
    for nid, name, at in zip(c["a_id"], c["a_name"], c["a_attr"], strict=True):
        if nid in graves:
            continue
        op: Any = (KIND_A, nid, name, at)  # (checked by position; typed if parked)
        if nid not in nodes:
            parked.append(new_op(NodeAttrOp, op))
        elif not core.op_refused(op):
            top = max(top, at.hlc)
            keep_newer(nattrs, nid, name, at)
    return top


def _load_edges(core: Core, c: dict[str, list[Any]], parked: list[Op]) -> int:
    top = 0
    graves, nodes, edges = core.graves, core.nodes, core.edges
    for fr, to, ty, alive, h, a in zip(
        c["e_from"], c["e_to"], c["e_type"], c["e_alive"], c["e_hlc"], c["e_agent"], strict=True
    ):
        if fr in graves or to in graves:
            continue
        key = (fr, to, ty)
        op: Any = (KIND_E, key, alive, h, a)
        if fr not in nodes or to not in nodes:
            parked.append(new_op(EdgeOp, op))
            continue
        if core.op_refused(op):
            continue
        top = max(top, h)
        old = edges.get(key)
        if old is None or (old.hlc, old.agent) < (h, a):
            edges[key] = EdgeRec(alive, h, a)
    for key, erec in edges.items():
        core.out_keys.setdefault(key[0], set()).add(key)
        core.in_keys.setdefault(key[1], set()).add(key)
        if erec.alive:
            core.edges_by_type.setdefault(key[2], set()).add(key)
    return top


def _load_edge_attrs(core: Core, c: dict[str, list[Any]], parked: list[Op]) -> int:
    top = 0
    graves, edges, eattrs = core.graves, core.edges, core.eattrs
    for fr, to, ty, name, at in zip(
        c["b_from"], c["b_to"], c["b_type"], c["b_name"], c["b_attr"], strict=True
    ):
        if fr in graves or to in graves:
            continue
        key = (fr, to, ty)
        op: Any = (KIND_B, key, name, at)
        owner = edges.get(key)
        if owner is None:
            parked.append(new_op(EdgeAttrOp, op))
        elif (at.hlc, at.agent_id) >= (owner.hlc, owner.agent) and not core.op_refused(op):
            top = max(top, at.hlc)
            keep_newer(eattrs, key, name, at)
    return top
