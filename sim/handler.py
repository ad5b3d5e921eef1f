"""The simulation handler: a PyBullet mirror of the graph, kept in sync both ways.

Graph -> simulation: every node whose type (or ``sim_object_model`` attribute) names a model,
and that hangs in the RT tree under the world root, becomes a body at its pose. A body follows
its node when the node's RT pose changes (new perception: the body is put there at rest; a
perception within a few mm of the simulator's pose is the same object seen again with noise,
and moves it only part of the way);
a node deleted takes its body along.

Simulation -> graph: after each tick, the simulator's pose of every dynamic body is written as
a ``virtual_RT`` edge from the root, a symbolic edge that never enters the RT tree.

Physics runs at 240 Hz in sub-steps of the tick (20 Hz default). Simulated time is the clock:
nothing here waits for wall time.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dsr import DSRError, Graph
from dsr.rtmath import Array, euler_from_matrix
from sim.bullet import BulletWorld
from sim.models import Model, load_models

__all__ = ["Body", "SimulationHandler"]

log = logging.getLogger("sim.handler")

_MOVED_MM = 0.5
_MOVED_RAD = 0.002
_GATE_RAD = np.radians(5.0)


@dataclass
class Body:
    node: int
    model: Model
    body: int
    consumed: Array  # the graph pose the body was last put at (root <- node, mm)
    written: Array | None = None  # the last virtual_RT pose written
    constraint: int | None = None  # a driven body's hold (boxes moved by a hand)


@dataclass
class Grasp:
    """An object held by a hand: it follows the fingertips' midpoint and feels no gravity."""

    hand: int
    obj: int
    offset: Array  # object pose relative to the fingertip midpoint at onset (translation)
    missed: int = 0  # ticks in a row without a pinch


def _changed(a: Array, b: Array, mm: float, rad: float) -> bool:
    if float(np.linalg.norm(a[:3, 3] - b[:3, 3])) > mm:
        return True
    c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
    return float(np.arccos(np.clip(c, -1.0, 1.0))) > rad


class SimulationHandler:
    """Keeps a :class:`BulletWorld` and ``graph`` in step; call :meth:`tick` at the tick rate."""

    def __init__(
        self,
        graph: Graph,
        *,
        world: BulletWorld | None = None,
        models: dict[str, Model] | None = None,
        root: str = "root",
        tick_s: float = 0.05,
        release_ticks: int = 5,
        carry_smoothing: float = 0.6,
        recentre: float = 0.1,
        onset_window: int = 3,
        perception_gate_mm: float = 8.0,
        perception_gain: float = 0.3,
    ) -> None:
        if not 0 < tick_s <= 1.0:
            raise DSRError(f"tick_s must be in (0, 1] s, got {tick_s}")
        if onset_window < 1:
            raise DSRError(f"onset_window must be >= 1 tick, got {onset_window}")
        if not 0 < carry_smoothing <= 1 or not 0 <= recentre <= 1:
            raise DSRError("need 0 < carry_smoothing <= 1 and 0 <= recentre <= 1")
        if perception_gate_mm < 0 or not 0 < perception_gain <= 1:
            raise DSRError("need perception_gate_mm >= 0 and 0 < perception_gain <= 1")
        self.graph = graph
        self.world = world or BulletWorld()
        self.models = models if models is not None else load_models()
        self.root = root
        self.tick_s = tick_s
        self.bodies: dict[int, Body] = {}
        self.grasps: dict[int, Grasp] = {}  # by object node
        self.release_ticks = release_ticks
        self.carry_smoothing = carry_smoothing
        self.recentre = recentre
        self.onset_window = onset_window
        self.perception_gate_mm = perception_gate_mm
        self.perception_gain = perception_gain
        self._last_touch: dict[tuple[int, int], int] = {}  # (tip, object) -> tick
        self.warnings: dict[tuple[int, str], str] = {}
        self.ticks = 0

    @property
    def time(self) -> float:
        return self.world.time

    def _warn(self, node: int, kind: str, msg: str) -> None:
        if (node, kind) not in self.warnings:
            self.warnings[(node, kind)] = msg
            log.warning("%s", msg)

    def _model_of(self, node: Any) -> Model | None:
        name = node.get("sim_object_model")
        if isinstance(name, str):
            m = self.models.get(name)
            if m is None:
                self._warn(
                    node.id,
                    "model",
                    f"node {node.name!r}: unknown object model {name!r}"
                    f"; known: {sorted(self.models)}",
                )
            return m
        return self.models.get(node.type)

    # --- graph -> simulation ------------------------------------------------------------------

    def sync_from_graph(self) -> None:
        g = self.graph
        seen: set[int] = set()
        root = g.id_of(self.root)
        if root is None:
            self._warn(0, "root", f"the graph has no {self.root!r} node: nothing to simulate")
            return
        for node in g.nodes():
            model = self._model_of(node)
            if model is None or node.id == root:
                continue
            b = self.bodies.get(node.id)
            try:
                pose = g.rt.transform(root, node.id)
            except DSRError:
                if b is not None:
                    # Object permanence: perception lost it (its RT edge went after the
                    # estimator's hysteresis) but the node stands, so the body goes on
                    # under physics alone, hidden under a box or falling off the table.
                    seen.add(node.id)
                    continue
                self._warn(
                    node.id,
                    "pose",
                    f"node {node.name!r} ({node.type}) has no RT path "
                    f"to {self.root!r}: it has no pose to simulate",
                )
                continue
            self.warnings.pop((node.id, "pose"), None)
            seen.add(node.id)
            if b is None:
                body = self.world.add(model, pose)
                b = self.bodies[node.id] = Body(node.id, model, body, pose)
                if model.driven:
                    b.constraint = self.world.hold(body, pose)
            elif _changed(pose, b.consumed, _MOVED_MM, _MOVED_RAD):
                if b.constraint is not None:  # a hand moves it: pull, never teleport
                    self.world.move_held(b.constraint, pose)
                elif b.node in self.grasps or model.ghost:
                    self.world.teleport(b.body, pose)
                else:
                    self.world.teleport(b.body, self._fuse(b, pose))
                b.consumed = pose
        for nid in [n for n in self.bodies if n not in seen]:
            if nid in self.grasps:
                self._release(nid)
            self.world.remove(self.bodies.pop(nid).body)
            for key in [k for k in self._last_touch if nid in k]:
                del self._last_touch[key]

    def _fuse(self, b: Body, perceived: Array) -> Array:
        """Where a free body goes on a new perception. Far from the simulator's pose (a real
        move, a floating estimate): there. Within ``perception_gate_mm``: it is the same
        object seen again with noise, so the simulator's pose moves only ``perception_gain``
        of the way - the belief averages successive views instead of jittering with each."""
        now = self.world.pose(b.body)
        if self.perception_gain >= 1.0 or _changed(
            perceived, now, self.perception_gate_mm, _GATE_RAD
        ):
            return perceived
        out = perceived.copy()
        out[:3, 3] = now[:3, 3] + self.perception_gain * (perceived[:3, 3] - now[:3, 3])
        rots = Rotation.from_matrix(np.stack([now[:3, :3], perceived[:3, :3]]))
        out[:3, :3] = Slerp([0.0, 1.0], rots)(self.perception_gain).as_matrix()
        return out

    # --- simulation -> graph ------------------------------------------------------------------

    def write_back(self) -> None:
        g = self.graph
        root = g.id_of(self.root)
        if root is None:
            return
        with g.batch():
            for b in self.bodies.values():
                if b.model.mass <= 0 or not g.has_node(b.node):  # static, kinematic, gone
                    continue
                pose = self.world.pose(b.body)
                if b.written is not None and not _changed(pose, b.written, 0.05, 0.0005):
                    continue
                g.rt.set_virtual(root, b.node, pose[:3, 3], euler_from_matrix(pose[:3, :3]))
                b.written = pose

    # --- grasping ------------------------------------------------------------------------------

    def _hands(self) -> dict[int, list[Body]]:
        """Fingertip bodies grouped by their RT parent (the hand node)."""
        hands: dict[int, list[Body]] = {}
        for b in self.bodies.values():
            if b.model.ghost:
                parent = self.graph.rt.parent_of(b.node)
                if parent is not None:
                    hands.setdefault(parent, []).append(b)
        return hands

    def update_grasps(self) -> None:
        """A hand whose fingertips (two or more) all touch an object grasps it: a ``grasping``
        edge from the hand, no gravity, the object follows the fingertips. It is released after
        ``release_ticks`` ticks in which no fingertip of that hand touches it.

        The onset is a pinch: one fingertip touches now and every other one has touched within
        the last ``onset_window`` ticks. Noisy fingertips flicker in and out of contact; asking
        for all of them on the very same tick misses pinches (2 % of them at 8 mm of noise),
        while 3 ticks (0.15 s) catch every one and still reject 25 mm near misses."""
        g, w = self.graph, self.world
        hands = self._hands()
        pinched: dict[int, int] = {}  # object -> hand: onset needs every fingertip
        touched: set[int] = set()  # held objects that a fingertip of their hand still touches
        for hand, tips in hands.items():
            if len(tips) < 2:
                continue
            for b in self.bodies.values():
                if b.model.mass <= 0:
                    continue
                contacts = [w.overlapping(t.body, b.body) for t in tips]
                for t, c in zip(tips, contacts, strict=True):
                    if c:
                        self._last_touch[(t.node, b.node)] = self.ticks
                recent = [
                    self.ticks - self._last_touch.get((t.node, b.node), -(10**9))
                    < self.onset_window
                    for t in tips
                ]
                held = self.grasps.get(b.node)
                if held is not None and held.hand == hand and any(contacts):
                    touched.add(b.node)
                elif held is None and all(recent) and any(contacts):
                    pinched[b.node] = hand
        for obj, hand in pinched.items():
            mid = np.mean([w.pose(t.body)[:3, 3] for t in hands[hand]], axis=0)
            offset = w.pose(self.bodies[obj].body)
            offset[:3, 3] -= mid
            self.grasps[obj] = Grasp(hand, obj, offset)
            w.set_gravity_free(self.bodies[obj].body, True)
            g.insert_or_assign_edge(hand, obj, "grasping")
            touched.add(obj)
        for obj, gr in list(self.grasps.items()):
            if obj not in self.bodies or gr.hand not in hands:
                self._release(obj)
                continue
            if obj in touched:
                gr.missed = 0
            else:  # no contact for a moment (noise): still held, still following the hand
                gr.missed += 1
                if gr.missed >= self.release_ticks:
                    self._release(obj)
                    continue
            # A held object sits between the fingertips: its offset from their midpoint (noise
            # at the onset, mostly) fades, and its position is smoothed against fingertip noise.
            gr.offset[:3, 3] *= 1.0 - self.recentre
            mid = np.mean([w.pose(t.body)[:3, 3] for t in hands[gr.hand]], axis=0)
            pose = gr.offset.copy()
            pose[:3, 3] += mid
            prev = w.pose(self.bodies[obj].body)[:3, 3]
            pose[:3, 3] = prev + self.carry_smoothing * (pose[:3, 3] - prev)
            w.teleport(self.bodies[obj].body, pose)

    def _release(self, obj: int) -> None:
        gr = self.grasps.pop(obj)
        b = self.bodies.get(obj)
        if b is not None:
            self.world.set_gravity_free(b.body, False)
        if self.graph.has_node(gr.hand) and self.graph.has_node(obj):
            self.graph.delete_edge(gr.hand, obj, "grasping")

    def tick(self) -> None:
        """One tick: graph -> simulation, grasps, physics for ``tick_s``, simulation -> graph."""
        self.sync_from_graph()
        self.update_grasps()
        self.world.advance(self.tick_s)
        self.write_back()
        self.ticks += 1

    def calm(self, lin: float = 0.002, ang: float = 0.05) -> bool:
        """Every dynamic body slower than ``lin`` m/s and ``ang`` rad/s."""
        for b in self.bodies.values():
            if b.model.mass > 0 and b.node not in self.grasps:
                v, w = self.world.velocity(b.body)
                if v > lin or w > ang:
                    return False
        return True

    def body_pose(self, node: int | str) -> Array:
        nid = self.graph.get_node(node).id
        return self.world.pose(self.bodies[nid].body)

    def close(self) -> None:
        self.world.close()
