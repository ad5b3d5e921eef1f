"""CORTEX JSON world files: load into a graph, save a graph.

The format (``{"DSRModel": {"symbols": {...}}}``) is CORTEX's: ids are strings, each symbol has
``attribute`` (``{name: {"type": tag, "value": ...}}``) and ``links`` (``src``, ``dst``,
``label``, ``linkAttribute``); uint64 values are written as strings.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from dsr.errors import AttributeTypeError, DSRError, MalformedWorld
from dsr.graph import Graph
from dsr.values import ValueType, from_json, to_json

__all__ = ["dump_world", "load_world", "packaged_worlds", "parse_world", "save_world"]

log = logging.getLogger("dsr.world")


def _attrs(raw: Any, where: str) -> tuple[dict[str, Any], dict[str, ValueType]]:
    if not isinstance(raw, dict):
        raise MalformedWorld(f"{where}: 'attribute' must be an object")
    values: dict[str, Any] = {}
    types: dict[str, ValueType] = {}
    for name, spec in raw.items():
        if not isinstance(spec, dict) or "type" not in spec or "value" not in spec:
            raise MalformedWorld(f"{where} attribute {name!r}: needs 'type' and 'value'")
        try:
            tag = ValueType(spec["type"])
        except (ValueError, TypeError):
            raise MalformedWorld(
                f"{where} attribute {name!r}: unknown type tag {spec['type']!r}"
            ) from None
        try:
            values[name] = from_json(tag, spec["value"], f"{where} attribute {name!r}")
        except AttributeTypeError as exc:
            raise MalformedWorld(str(exc)) from None
        types[name] = tag
    return values, types


def _id(raw: Any, where: str) -> int:
    try:
        i = int(raw)
    except (TypeError, ValueError):
        raise MalformedWorld(f"{where}: id {raw!r} is not an integer") from None
    if not 0 <= i < 1 << 64:
        raise MalformedWorld(f"{where}: id {i} is not an unsigned 64-bit int")
    return i


def parse_world(doc: Any) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:  # noqa: C901 - one check after the other of a document's fields
    """Validate a parsed world document; returns (nodes, edges) in plain Python form."""
    if not isinstance(doc, dict) or not isinstance(doc.get("DSRModel"), dict):
        raise MalformedWorld("a world file is an object with a 'DSRModel' object")
    symbols = doc["DSRModel"].get("symbols")
    if not isinstance(symbols, dict):
        raise MalformedWorld("'DSRModel' needs a 'symbols' object")
    nodes: list[dict[str, Any]] = []
    edges: list[dict[str, Any]] = []
    seen: set[int] = set()
    for key, sym in symbols.items():
        where = f"symbol {key!r}"
        if not isinstance(sym, dict):
            raise MalformedWorld(f"{where}: must be an object")
        for req in ("id", "name", "type"):
            if req not in sym:
                raise MalformedWorld(f"{where}: missing {req!r}")
        nid = _id(sym["id"], where)
        if nid in seen:
            raise MalformedWorld(f"{where}: duplicate id {nid}")
        seen.add(nid)
        if not isinstance(sym["name"], str) or not isinstance(sym["type"], str):
            raise MalformedWorld(f"{where}: 'name' and 'type' must be strings")
        where = f"node {sym['name']!r} ({nid})"
        values, types = _attrs(sym.get("attribute", {}), where)
        nodes.append(
            {"id": nid, "name": sym["name"], "type": sym["type"], "attrs": values, "types": types}
        )
        links = sym.get("links", [])
        if not isinstance(links, list):
            raise MalformedWorld(f"{where}: 'links' must be a list")
        for link in links:
            if not isinstance(link, dict) or not {"src", "dst", "label"} <= link.keys():
                raise MalformedWorld(f"{where}: a link needs 'src', 'dst' and 'label'")
            ew = f"edge {link.get('src')}->{link.get('dst')} [{link.get('label')}]"
            evals, etypes = _attrs(link.get("linkAttribute", {}), ew)
            if not isinstance(link["label"], str):
                raise MalformedWorld(f"{ew}: 'label' must be a string")
            edges.append(
                {
                    "src": _id(link["src"], ew),
                    "dst": _id(link["dst"], ew),
                    "type": link["label"],
                    "attrs": evals,
                    "types": etypes,
                }
            )
    for e in edges:
        for end in ("src", "dst"):
            if e[end] not in seen:
                raise MalformedWorld(
                    f"edge {e['src']}->{e['dst']} [{e['type']}]: {end} {e[end]} is not a symbol"
                )
    return nodes, edges


def _check_types(graph: Graph, kinds: Iterable[str], what: str, register: bool) -> None:
    known = graph.registry.node_types if what == "node" else graph.registry.edge_types
    unknown = sorted(set(kinds) - known)
    if not unknown:
        return
    if not register:
        raise MalformedWorld(
            f"unknown {what} types {unknown}: register them first or load with register_types=True"
        )
    for t in unknown:
        log.info("registering %s type %r from the world file", what, t)
        known.add(t)


def _adopt_foreign_ids(
    graph: Graph, nodes: list[dict[str, Any]], edges: list[dict[str, Any]]
) -> None:
    """Give the nodes whose id names another agent (a graph dumped while agents ran) fresh
    ids of this agent, edges and ``parent`` references following: a node id's high 32 bits
    are its creator's, and replicas refuse a record that claims otherwise."""
    new: dict[int, int] = {}
    # fresh ids must not collide with this agent's own ids in the file
    avoid: list[int] = [n["id"] for n in nodes]
    for n in nodes:
        owner = n["id"] >> 32
        if owner and owner != graph.agent_id:
            new[n["id"]] = graph.new_node_id(avoid)
            avoid = []  # (noted once)
    if not new:
        return
    log.info(
        "world file: %d nodes created by other agents get ids of agent %d", len(new), graph.agent_id
    )
    for n in nodes:
        n["id"] = new.get(n["id"], n["id"])
        parent = n["attrs"].get("parent")
        if isinstance(parent, int) and parent in new:
            n["attrs"]["parent"] = new[parent]
    for e in edges:
        e["src"] = new.get(e["src"], e["src"])
        e["dst"] = new.get(e["dst"], e["dst"])


def load_world(
    graph: Graph, source: str | Path | dict[str, Any], *, register_types: bool = False
) -> int:
    """Insert a world (a path or a parsed document) into ``graph``, keeping its ids.

    Returns the number of nodes inserted. Raises MalformedWorld for a bad file, and DSRError if
    an id or name is already in the graph.
    """
    if isinstance(source, dict):
        doc = source
    else:
        path = Path(source)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise MalformedWorld(f"world file {path} does not exist") from None
        except json.JSONDecodeError as exc:
            raise MalformedWorld(f"world file {path} is not valid JSON: {exc}") from None
    nodes, edges = parse_world(doc)
    _check_types(graph, (n["type"] for n in nodes), "node", register_types)
    _check_types(graph, (e["type"] for e in edges), "edge", register_types)
    for item in [*nodes, *edges]:
        for name, tag in item["types"].items():
            reg = graph.registry.attribute_types.get(name)
            if reg is not None and reg != tag:
                raise MalformedWorld(
                    f"attribute {name!r} has type {tag.name} in the file but is registered as "
                    f"{reg.name}"
                )
    _adopt_foreign_ids(graph, nodes, edges)
    with graph.batch():
        for n in nodes:
            try:
                graph.insert_node(
                    n["type"], n["name"], n["attrs"], id=n["id"], attr_types=n["types"]
                )
            except DSRError as exc:
                raise DSRError(f"cannot load node {n['name']!r} ({n['id']}): {exc}") from None
        for e in edges:
            graph.insert_or_assign_edge(
                e["src"], e["dst"], e["type"], e["attrs"], attr_types=e["types"]
            )
    return len(nodes)


def _attr_json(attrs: Any, skip: set[str]) -> dict[str, Any]:
    return {
        name: {"type": int(a.type), "value": to_json(a.type, a.value)}
        for name, a in sorted(attrs.items())
        if name not in skip
    }


def dump_world(graph: Graph, skip_attrs: Iterable[str] = ()) -> dict[str, Any]:
    """The graph as a CORTEX world document."""
    skip = set(skip_attrs)
    symbols: dict[str, Any] = {}
    edges = graph.edges()
    by_src: dict[int, list[Any]] = {}
    for e in edges:
        by_src.setdefault(e.origin, []).append(e)
    for n in graph.nodes():
        symbols[str(n.id)] = {
            "attribute": _attr_json(n.attrs, skip),
            "id": str(n.id),
            "links": [
                {
                    "dst": str(e.destination),
                    "label": e.type,
                    "linkAttribute": _attr_json(e.attrs, skip),
                    "src": str(e.origin),
                }
                for e in by_src.get(n.id, [])
            ],
            "name": n.name,
            "type": n.type,
        }
    return {"DSRModel": {"symbols": symbols}}


def save_world(graph: Graph, path: str | Path, skip_attrs: Iterable[str] = ()) -> None:
    """Write the graph to ``path`` in the CORTEX world format (written atomically)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(dump_world(graph, skip_attrs), indent=4) + "\n", encoding="utf-8")
    tmp.replace(path)


def packaged_worlds() -> dict[str, Path]:
    """The example worlds shipped with the package, by name (``kinova_table``, ...)."""
    from importlib import resources

    folder = resources.files("dsr").joinpath("data", "worlds")
    out = {}
    for entry in folder.iterdir():
        if entry.name.endswith(".simscene.json"):
            out[entry.name.removesuffix(".simscene.json")] = Path(str(entry))
    return out
