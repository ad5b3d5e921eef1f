"""Text rendering of a graph: the RT tree, then the symbolic edges (like CORTEX's viewer)."""

from __future__ import annotations

from typing import Any

from dsr import Graph

__all__ = ["graph_summary", "render_tree"]


def _fmt(v: Any) -> str:
    if hasattr(v, "tolist"):
        return "[" + ", ".join(f"{x:.4g}" for x in v.tolist()) + "]"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, bytes):
        return f"<{len(v)} bytes>"
    return repr(v)


def render_tree(g: Graph, attrs: bool = False) -> str:
    """The RT forest as indented text, then every non-RT edge."""
    lines: list[str] = []
    nodes = {n.id: n for n in g.nodes()}
    roots = [i for i in nodes if g.rt.parent_of(i) is None]

    def walk(nid: int, depth: int) -> None:
        n = nodes[nid]
        pose = ""
        p = g.rt.parent_of(nid)
        if p is not None:
            t, r = g.rt.get_pose(p, nid)
            pose = f"  t={_fmt(t)} mm r={_fmt(r)} rad"
        lines.append(f"{'  ' * depth}{n.name} ({n.type}, {nid}){pose}")
        if attrs:
            for k, a in sorted(n.attrs.items()):
                lines.append(f"{'  ' * depth}    .{k} = {_fmt(a.value)}")
        for c in g.rt.children_of(nid):
            walk(c, depth + 1)

    for r in sorted(roots, key=lambda i: (nodes[i].name != "root", i)):
        walk(r, 0)
    sym = [e for e in g.edges() if e.type != "RT"]
    if sym:
        lines.append("symbolic edges:")
        for e in sym:
            lines.append(f"  {nodes[e.origin].name} -[{e.type}]-> {nodes[e.destination].name}")
    return "\n".join(lines)


def graph_summary(g: Graph) -> dict[str, Any]:
    return {
        "nodes": len(g),
        "edges": len(g.edges()),
        "rt_edges": len(g.edges("RT")),
        "digest": g.state_digest(),
    }
