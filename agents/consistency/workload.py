"""The benchmark's workload: a seeded mix of graph writes, each one recorded.

A :class:`Workload` belongs to one replica. Each :meth:`Workload.step` issues one operation
through an :class:`Api` (the native :class:`dsr.Graph` or pydsr's copy-edit-writeback) and
returns what the checker needs about it: a :class:`Write` naming the registers it wrote and
the stamp they got, when it was issued and when the local replica acknowledged it. An
operation the graph refused (its node was deleted meanwhile, say) is returned with ``ok``
False: it was never acknowledged, and the checker does not ask for it.

Register keys are tuples, as the replica stores them (``dsr._core``): ``("N", id)`` a node
record, ``("G", id)`` its grave, ``("E", from, to, type)`` an edge record, ``("A", id, name)``
a node attribute, ``("B", from, to, type, name)`` an edge attribute.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from dsr import RT, DSRError, Graph, ValueType

__all__ = [
    "MIX_PRESETS",
    "OPS",
    "Api",
    "Mix",
    "NativeApi",
    "Pool",
    "PydsrApi",
    "Workload",
    "Write",
    "seed_world",
]

Key = tuple[Any, ...]
Done = tuple[list[Key], Key] | None  # the registers written and the probe; None: refused

OPS = ("node+", "node-", "edge+", "edge-", "attr", "hot", "rt", "large")
"""The operation kinds: insert / delete a node, insert / delete an edge, an attribute on a key
only this replica writes, one of the few hot attributes every replica writes, a cube moved
between the table and the gripper (RT re-parenting), and a large attribute."""

MIX_PRESETS: dict[str, dict[str, float]] = {
    "mixed": {
        "node+": 8,
        "node-": 4,
        "edge+": 8,
        "edge-": 4,
        "attr": 40,
        "hot": 25,
        "rt": 10,
        "large": 1,
    },
    "attrs": {"attr": 60, "hot": 40},
    "structure": {"node+": 30, "node-": 20, "edge+": 30, "edge-": 20},
    "hot": {"hot": 100},
    "rt": {"rt": 80, "attr": 20},
}

HOT_NODE = "hot"
TABLE, GRIPPER = "table", "gripper"
CUBES = 8
HOT_ATTRS = 4
UNIQUE_ATTRS = 32
LARGE_BYTES = 16 << 10
EDGE_TYPE = "in"


@dataclass(frozen=True)
class Mix:
    """Relative weights of the operation kinds (:data:`OPS`)."""

    weights: dict[str, float] = field(default_factory=lambda: dict(MIX_PRESETS["mixed"]))

    def __post_init__(self) -> None:
        bad = set(self.weights) - set(OPS)
        if bad:
            raise ValueError(f"unknown operations {sorted(bad)} in the mix; known: {list(OPS)}")
        if any(not w >= 0 for w in self.weights.values()) or sum(self.weights.values()) <= 0:
            raise ValueError(f"mix weights must be >= 0 and not all 0, got {self.weights}")

    @classmethod
    def parse(cls, text: str) -> Mix:
        """A preset name (:data:`MIX_PRESETS`) or ``op=weight,...`` (``attr=5,hot=2,rt=1``)."""
        text = text.strip()
        if text in MIX_PRESETS:
            return cls(dict(MIX_PRESETS[text]))
        weights: dict[str, float] = {}
        for part in filter(None, (p.strip() for p in text.split(","))):
            name, eq, value = part.partition("=")
            if not eq:
                raise ValueError(
                    f"a mix is a preset ({', '.join(MIX_PRESETS)}) or op=weight,..., got {text!r}"
                )
            try:
                weights[name.strip()] = float(value)
            except ValueError:
                raise ValueError(f"the weight of {name!r} is not a number: {value!r}") from None
        return cls(weights)


@dataclass
class Write:
    """One operation as the checker sees it. ``keys``: the registers it wrote (all under
    ``stamp``); ``probe``: the register whose arrival at a replica shows the write there."""

    agent: int
    seq: int
    op: str
    t_issue: int  # CLOCK_MONOTONIC ns, shared by every process of the host
    t_ack: int
    ok: bool
    stamp: tuple[int, int] = (0, 0)
    keys: list[Key] = field(default_factory=list)
    probe: Key = ()

    def row(self) -> list[Any]:
        return [
            self.agent,
            self.seq,
            self.op,
            self.t_issue,
            self.t_ack,
            self.ok,
            list(self.stamp),
            [list(k) for k in self.keys],
            list(self.probe),
        ]

    @classmethod
    def from_row(cls, r: list[Any]) -> Write:
        return cls(
            r[0],
            r[1],
            r[2],
            r[3],
            r[4],
            r[5],
            (r[6][0], r[6][1]),
            [tuple(k) for k in r[7]],
            tuple(r[8]),
        )


class Pool:
    """A set with O(1) insert, remove and seeded random choice (the workload's targets),
    thread-safe: the replica's event thread feeds it while the workload draws from it."""

    def __init__(self) -> None:
        self._items: list[Any] = []
        self._where: dict[Any, int] = {}
        self._lock = threading.Lock()

    def add(self, x: Any) -> None:
        with self._lock:
            if x not in self._where:
                self._where[x] = len(self._items)
                self._items.append(x)

    def discard(self, x: Any) -> None:
        with self._lock:
            i = self._where.pop(x, None)
            if i is None:
                return
            last = self._items.pop()
            if i < len(self._items):
                self._items[i] = last
                self._where[last] = i

    def choice(self, rng: random.Random) -> Any:
        with self._lock:
            return self._items[rng.randrange(len(self._items))] if self._items else None

    def __len__(self) -> int:
        return len(self._items)

    def __contains__(self, x: object) -> bool:
        return x in self._where


class Api:
    """How the workload writes: the native API by default. Each method returns True if the
    write was acknowledged. Called with the graph's lock held, so the clock's last stamp is
    the write's."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph

    def insert_node(self, type: str, name: str, attrs: dict[str, Any]) -> int:
        return self.graph.insert_node(type, name, attrs)

    def delete_node(self, nid: int) -> bool:
        self.graph.delete_node(nid)
        return True

    def set_attr(self, nid: int, name: str, value: Any) -> bool:
        self.graph.set_attr(nid, name, value)
        return True

    def insert_edge(self, fr: int, to: int, type: str, attrs: dict[str, Any]) -> bool:
        self.graph.insert_or_assign_edge(fr, to, type, attrs)
        return True

    def delete_edge(self, fr: int, to: int, type: str) -> bool:
        return self.graph.delete_edge(fr, to, type)

    def move(self, parent: int, child: int, t: list[float]) -> bool:
        self.graph.rt.insert_or_assign(parent, child, t, [0.0, 0.0, 0.0])
        return True


NativeApi = Api


class PydsrApi(Api):
    """Writes as ported CORTEX agents do: fetch a copy, edit it, write it back (pydsr)."""

    def __init__(self, pg: Any) -> None:
        super().__init__(pg.graph)
        import pydsr

        self._pydsr = pydsr
        self.pg = pg
        self.rt = pydsr.rt_api(pg)

    def insert_node(self, type: str, name: str, attrs: dict[str, Any]) -> int:
        p = self._pydsr
        n = p.Node(self.pg.agent_id, type, name)
        for k, v in attrs.items():
            n.attrs[k] = p.Attribute(v, self.pg.agent_id)
        nid = self.pg.insert_node(n)
        if nid is None:
            raise DSRError(f"pydsr refused to insert node {name!r}")
        return int(nid)

    def delete_node(self, nid: int) -> bool:
        return bool(self.pg.delete_node(nid))

    def set_attr(self, nid: int, name: str, value: Any) -> bool:
        node = self.pg.get_node(nid)
        if node is None:
            return False
        if name in node.attrs:  # edit the copy's attribute (its type stays), as agents do
            if _same(node.attrs[name].value, value):
                return False  # pydsr writes what changed: nothing, so nothing to check
            node.attrs[name].value = value
        else:
            node.attrs[name] = self._pydsr.Attribute(value, self.pg.agent_id)
        return bool(self.pg.update_node(node))

    def insert_edge(self, fr: int, to: int, type: str, attrs: dict[str, Any]) -> bool:
        old = self.pg.get_edge(fr, to, type)
        if old is not None and all(
            k in old.attrs and _same(old.attrs[k].value, v) for k, v in attrs.items()
        ):
            return False  # (nothing changed: pydsr writes nothing)
        e = self._pydsr.Edge(to, fr, type, self.pg.agent_id)
        for k, v in attrs.items():
            e.attrs[k] = self._pydsr.Attribute(v, self.pg.agent_id)
        return bool(self.pg.insert_or_assign_edge(e))

    def delete_edge(self, fr: int, to: int, type: str) -> bool:
        return bool(self.pg.delete_edge(fr, to, type))

    def move(self, parent: int, child: int, t: list[float]) -> bool:
        p = self.pg.get_node(parent)
        if p is None:
            return False
        self.rt.insert_or_assign_edge_RT(p, child, t, [0.0, 0.0, 0.0])
        return True


def _same(a: Any, b: Any) -> bool:
    return type(a) is type(b) and a == b


def seed_world(graph: Graph) -> None:
    """The shared part of the benchmark's graph: a root, a table and a gripper under it, the
    cubes on the table, and the node of the hot attributes."""
    with graph.batch():
        root = graph.insert_node("root", "root")
        for name, kind in ((TABLE, "table"), (GRIPPER, "gripper")):
            graph.rt.insert_or_assign(root, graph.insert_node(kind, name), [0, 0, 0], [0, 0, 0])
        table = graph.get_node(TABLE).id
        for j in range(CUBES):
            graph.rt.insert_or_assign(
                table, graph.insert_node("cube", f"cube_{j}"), [j * 50.0, 0, 0], [0, 0, 0]
            )
        graph.insert_node("testtype", HOT_NODE, {f"h{i}": 0 for i in range(HOT_ATTRS)})


class Workload:
    """The operations of one replica (agent ``agent``, process incarnation ``incarnation``,
    workload thread ``stream``), drawn from ``mix`` under ``seed``. Not thread-safe: one per
    thread."""

    def __init__(
        self,
        api: Api,
        mix: Mix,
        seed: int,
        incarnation: int = 0,
        clock: Callable[[], int] = time.monotonic_ns,
        stream: int = 0,
    ) -> None:
        self.api = api
        self.mix = mix
        self.g = api.graph
        self.agent = self.g.agent_id
        self.incarnation = incarnation
        self.stream = stream  # one of several workload threads of the replica
        self.rng = random.Random(f"{seed}/{self.agent}/{incarnation}/{stream}")
        self.clock = clock
        ops = [o for o in OPS if mix.weights.get(o, 0) > 0]
        self._ops = ops
        self._cum = _cumulative([mix.weights[o] for o in ops])
        self._do: dict[str, Callable[[int], Done]] = {
            "node+": self._node_ins,
            "node-": self._node_del,
            "edge+": self._edge_ins,
            "edge-": self._edge_del,
            "attr": self._attr,
            "hot": self._hot,
            "rt": self._rt,
            "large": self._large,
        }
        self.seq = stream * 1_000_000  # (agent, incarnation, seq) names a write
        self.nodes = Pool()  # workload nodes (type object) known to exist
        self.edges = Pool()
        self.me = self._own_node()
        self.hot = self._need(HOT_NODE)
        self.table, self.gripper = self._need(TABLE), self._need(GRIPPER)
        self.cubes = [self._need(f"cube_{j}") for j in range(CUBES)]
        for n in self.g.nodes("object"):
            self.nodes.add(n.id)
        for e in self.g.edges(EDGE_TYPE):
            self.edges.add((e.origin, e.destination))

    def _need(self, name: str) -> int:
        nid = self.g.id_of(name)
        if nid is None:
            raise DSRError(f"the benchmark's world has no node {name!r}: was it seeded?")
        return nid

    def _own_node(self) -> int:
        name = f"replica_{self.agent}"
        with self.g.batch():
            nid = self.g.id_of(name)
            if nid is None:
                nid = self.g.insert_node(
                    "agent", name, {"beat": 0}, attr_types={"beat": ValueType.UINT64}
                )
        return nid

    # --- feeding from events (the recorder calls these) ---------------------------------------

    def node_seen(self, nid: int, type: str | None) -> None:
        if type == "object":
            self.nodes.add(nid)

    def node_gone(self, nid: int) -> None:
        self.nodes.discard(nid)

    def edge_seen(self, fr: int, to: int) -> None:
        self.edges.add((fr, to))

    def edge_gone(self, fr: int, to: int) -> None:
        self.edges.discard((fr, to))

    # --- operations ------------------------------------------------------------------------

    def pick(self) -> str:
        x = self.rng.random() * self._cum[-1]
        for op, c in zip(self._ops, self._cum, strict=True):
            if x < c:
                return op
        return self._ops[-1]

    def step(self, op: str | None = None) -> Write:
        """Issue one operation (``op``, else one drawn from the mix) and record it."""
        op = op or self.pick()
        self.seq += 1
        seq = self.seq
        w = Write(self.agent, seq, op, self.clock(), 0, False)
        g = self.g
        done = None
        try:
            with g.batch():
                done = self._do[op](seq)
                stamp = (g.clock.last, self.agent)
        except DSRError:
            done = None  # refused (its node was deleted meanwhile, say): never acknowledged
        w.t_ack = self.clock()
        if done is not None:
            w.ok, w.stamp, (w.keys, w.probe) = True, stamp, done
        return w

    def beat(self) -> Write:
        """The replica's heartbeat: its own node's ``beat`` set to the monotonic time (other
        replicas read their lag from it)."""
        self.seq += 1
        w = Write(self.agent, self.seq, "beat", self.clock(), 0, False)
        with self.g.batch():
            ok = self.api.set_attr(self.me, "beat", w.t_issue)
            stamp = (self.g.clock.last, self.agent)
        w.t_ack = self.clock()
        key = ("A", self.me, "beat")
        if ok:
            w.ok, w.stamp, w.keys, w.probe = True, stamp, [key], key
        return w

    def _node_ins(self, seq: int) -> Done:
        name = f"w{self.agent}_{self.incarnation}_{self.stream}_{seq}"
        nid = self.api.insert_node("object", name, {"w": seq})
        self.nodes.add(nid)
        return [("N", nid), ("A", nid, "w")], ("A", nid, "w")

    def _node_del(self, seq: int) -> Done:
        nid = self.nodes.choice(self.rng)
        if nid is None:
            return self._node_ins(seq)
        self.nodes.discard(nid)
        if not self.api.delete_node(nid):
            return None
        return [("G", nid)], ("G", nid)

    def _edge_ins(self, seq: int) -> Done:
        a, b = self.nodes.choice(self.rng), self.nodes.choice(self.rng)
        if a is None or a == b:
            return self._node_ins(seq)
        existed = self.g.find_edge(a, b, EDGE_TYPE) is not None  # then only its attribute
        if not self.api.insert_edge(a, b, EDGE_TYPE, {"w": seq}):
            return None
        self.edges.add((a, b))
        key = (a, b, EDGE_TYPE)
        keys: list[Key] = [] if existed else [("E", *key)]
        return [*keys, ("B", *key, "w")], ("B", *key, "w")

    def _edge_del(self, seq: int) -> Done:
        e = self.edges.choice(self.rng)
        if e is None:
            return self._edge_ins(seq)
        self.edges.discard(e)
        if not self.api.delete_edge(e[0], e[1], EDGE_TYPE):
            return None
        return [("E", e[0], e[1], EDGE_TYPE)], ("E", e[0], e[1], EDGE_TYPE)

    def _attr(self, seq: int) -> Done:
        name = f"u{seq % UNIQUE_ATTRS}"
        if not self.api.set_attr(self.me, name, seq):
            return None
        return [("A", self.me, name)], ("A", self.me, name)

    def _hot(self, seq: int) -> Done:
        name = f"h{self.rng.randrange(HOT_ATTRS)}"
        if not self.api.set_attr(self.hot, name, seq):
            return None
        return [("A", self.hot, name)], ("A", self.hot, name)

    def _rt(self, seq: int) -> Done:
        cube = self.cubes[self.rng.randrange(CUBES)]
        parent = self.gripper if self.g.rt.parent_of(cube) == self.table else self.table
        t = [float(seq % 1000), 0.0, 40.0]
        if not self.api.move(parent, cube, t):
            return None
        # (the edge record is written only if the edge was not alive: a concurrent move may
        # have made it already, invisible behind the tree's choice; the pose is always written)
        key = (parent, cube, RT)
        return [("B", *key, "rt_translation")], ("B", *key, "rt_translation")

    def _large(self, seq: int) -> Done:
        blob = seq.to_bytes(8, "little") * (LARGE_BYTES // 8)
        if not self.api.set_attr(self.me, "blob", blob):
            return None
        return [("A", self.me, "blob")], ("A", self.me, "blob")


def _cumulative(ws: list[float]) -> list[float]:
    out, s = [], 0.0
    for w in ws:
        s += w
        out.append(s)
    return out
