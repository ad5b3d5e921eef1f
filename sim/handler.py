"""The simulation handler: a PyBullet mirror of the graph, kept in sync both ways.

Graph -> simulation: every node whose type (or ``sim_object_model`` attribute) names a model,
and that hangs in the RT tree under the world root, becomes a body at its pose. A body follows
its node when the node's RT pose changes, through filters whose gains follow the noise
perception states (``perception_sigma_mm`` for objects; for fingertips the hand node's own
``noise_sigma_mm`` and ``smoothing_ema``, as the hand detector writes them, else
``fingertip_sigma_mm`` and ``fingertip_ema``; see :mod:`sim.tracking`): a free object seen
again moves part of the way, by a Kalman gain, or all of it when the reading is too far to be
noise (a real move), and never into another body; a body a hand moves (a box) is pulled along
a resting / moving track of its readings; a fingertip's contact is held through noisy
readings until the evidence against it is strong. A node
deleted takes its body along.

Simulation -> graph: after each tick, the simulator's pose of every dynamic body is written as
a ``virtual_RT`` edge from the root, a symbolic edge that never enters the RT tree.

Physics runs at 240 Hz in sub-steps of the tick (20 Hz default). Simulated time is the clock:
nothing here waits for wall time.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dsr import DSRError, Graph
from dsr.rtmath import Array, euler_from_matrix
from sim.bullet import BulletWorld
from sim.models import Model, load_models
from sim.tracking import ContactTest, Fusion, Rest, Track, ema_noise

__all__ = ["Body", "SimulationHandler"]

log = logging.getLogger("sim.handler")

SQUEEZE_READINGS = 2
"""Ticks in a row on which two fingertips must squeeze an object for a grasp to begin by the
pair's evidence (:meth:`SimulationHandler._squeezed`). One alone gave 3.5 % false grasps at
a 25 mm near miss; two, no more than the per-tip rule (benchmarks/README.md)."""

_MOVED_MM = 0.5
_MOVED_RAD = 0.002
_GATE_RAD = np.radians(5.0)
_INSIDE_MM = 1.0  # a fused pose deeper than this in another body is refused


@dataclass
class Body:
    node: int
    model: Model
    body: int
    consumed: Array  # the graph pose the body was last put at (root <- node, mm)
    written: Array | None = None  # the last virtual_RT pose written
    constraint: int | None = None  # a driven body's hold (boxes moved by a hand)
    track: Track | None = None  # a driven body's readings, filtered
    fusion: Fusion | None = None  # a free body's belief against its readings
    seen_at: float = 0.0  # simulated time of the last reading


@dataclass
class Grasp:
    """An object held by a hand: it follows the fingertips' midpoint and feels no gravity."""

    hand: int
    obj: int
    offset: Array  # object pose relative to the fingertip midpoint at onset (translation)
    track: Track  # the fingertips' midpoint, filtered
    rest: Rest  # where the midpoint rests along the table (it is put down there)
    missed: int = 0  # ticks in a row without a pinch
    ema: float = 1.0  # the weight the detector's EMA gives a new fingertip reading
    last: dict[int, Array] = field(default_factory=dict)  # each fingertip's last reading
    held_at: Array | None = None  # its pose the last tick a fingertip held it
    held_reading: int = 0  # the rest's reading count then


def _changed(a: Array, b: Array, mm: float, rad: float) -> bool:
    """Whether poses ``a`` and ``b`` are more than ``mm`` apart or turned by more than ``rad``
    (the angle of ``a^T b``, whose cosine is ``(trace - 1) / 2``; compared as cosines)."""
    d = a[:3, 3] - b[:3, 3]
    if float(d @ d) > mm * mm:
        return True
    trace = float((a[:3, :3] * b[:3, :3]).sum())  # (the trace of a^T b)
    return (trace - 1.0) / 2.0 < math.cos(rad) if rad < math.pi else False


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
        recentre: float = 0.1,
        onset_window: int = 3,
        perception_sigma_mm: float = 2.0,
        fingertip_sigma_mm: float = 0.0,
        fingertip_ema: float = 1.0,
        hand_accel_mm_s2: float = 3000.0,
    ) -> None:
        if not 0 < tick_s <= 1.0:
            raise DSRError(f"tick_s must be in (0, 1] s, got {tick_s}")
        if onset_window < 1:
            raise DSRError(f"onset_window must be >= 1 tick, got {onset_window}")
        if not 0 <= recentre <= 1:
            raise DSRError("need 0 <= recentre <= 1")
        if perception_sigma_mm < 0 or fingertip_sigma_mm < 0 or hand_accel_mm_s2 <= 0:
            raise DSRError(
                "need perception_sigma_mm >= 0, fingertip_sigma_mm >= 0 and hand_accel_mm_s2 > 0"
            )
        if not 0 < fingertip_ema <= 1:
            raise DSRError(f"fingertip_ema must be in (0, 1], got {fingertip_ema}")
        self.graph = graph
        self.world = world or BulletWorld()
        self.models = models if models is not None else load_models()
        self.root = root
        self.tick_s = tick_s
        self.bodies: dict[int, Body] = {}
        self.grasps: dict[int, Grasp] = {}  # by object node
        self.release_ticks = release_ticks
        self.recentre = recentre
        self.onset_window = onset_window
        self._squeeze: dict[tuple[int, int], int] = {}
        self.perception_sigma_mm = perception_sigma_mm
        self.fingertip_sigma_mm = fingertip_sigma_mm
        self.fingertip_ema = fingertip_ema
        self.hand_accel_mm_s2 = hand_accel_mm_s2
        self._last_touch: dict[tuple[int, int], int] = {}  # (tip, object) -> tick
        self._contacts: dict[tuple[int, int], ContactTest] = {}  # (tip, object)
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
                self._add(node.id, model, pose)
            elif _changed(pose, b.consumed, _MOVED_MM, _MOVED_RAD):
                if b.constraint is not None:  # a hand moves it: pull, never teleport
                    self.world.move_held(b.constraint, self._follow(b, pose))
                elif b.node in self.grasps or model.ghost:
                    self.world.teleport(b.body, pose)
                else:
                    self._fuse(b, pose)
                b.consumed = pose
                b.seen_at = self.time
        for nid in [n for n in self.bodies if n not in seen]:
            if nid in self.grasps:
                self._release(nid)
            self.world.remove(self.bodies.pop(nid).body)
            for table in (self._last_touch, self._contacts, self._squeeze):
                for key in [k for k in table if nid in k]:
                    del table[key]

    def _add(self, node: int, model: Model, pose: Array) -> None:
        """A new body for ``node``, at its first reading."""
        body = self.world.add(model, pose)
        b = self.bodies[node] = Body(node, model, body, pose, seen_at=self.time)
        if model.driven:
            b.constraint = self.world.hold(body, pose)
            b.track = Track(pose[:3, 3], self.perception_sigma_mm, self.hand_accel_mm_s2)
        elif not model.ghost:
            b.fusion = Fusion(self.perception_sigma_mm)
            if model.mass > 0:
                self._unstack(b)

    def _unstack(self, b: Body) -> None:
        """A new free body perceived deep inside another one stacked with it (their centres
        closer sideways than half their widths: one sits on the other, as in a tower whose
        lower cube is seen hovering) is not left for the solver, which would throw the two
        apart sideways: the higher of the two is lifted until they just touch, and gravity
        settles the stack. Sideways overlaps (a pair seen pushed into each other) stay for
        the solver, which resolves them along the overlap."""
        w = self.world
        for _ in range(8):  # (a lifted body may then touch a third)
            deepest: tuple[float, Body] | None = None
            for d, o in self._penetrated(b):
                if o.model.mass <= 0 or o.constraint is not None:
                    continue
                pa, pb = w.pose(b.body)[:3, 3], w.pose(o.body)[:3, 3]
                reach = 250.0 * min(min(b.model.size[:2]), min(o.model.size[:2]))  # (half, mm)
                if float(np.linalg.norm(pa[:2] - pb[:2])) < reach and (
                    deepest is None or d < deepest[0]
                ):
                    deepest = (d, o)
            if deepest is None:
                return
            d, o = deepest
            upper = b if w.pose(b.body)[2, 3] >= w.pose(o.body)[2, 3] else o
            lifted = w.pose(upper.body)
            lifted[2, 3] += -d + 0.5
            w.teleport(upper.body, lifted)

    def _follow(self, b: Body, perceived: Array) -> Array:
        """Where a driven body is pulled to on a new reading: its track's position (the
        readings filtered for their noise, along the hand's motion), the reading's rotation."""
        assert b.track is not None
        b.track.predict(self.time - b.seen_at)
        b.track.update(perceived[:3, 3])
        out = perceived.copy()
        out[:3, 3] = b.track.position
        return out

    def _fuse(self, b: Body, perceived: Array) -> None:
        """Move a free body on a new reading: by the Kalman gain of its :class:`Fusion` (all
        the way for a real move), rotations slerped by the same share. A fused pose that would
        leave it inside another body is refused (physics keeps it where it is): noise must
        not push a cube into a box's wall, from where the solver would throw it out."""
        assert b.fusion is not None
        now = self.world.pose(b.body)
        k = b.fusion.gain(
            float(np.linalg.norm(perceived[:3, 3] - now[:3, 3])), self.time - b.seen_at
        )
        if k >= 1.0 or _changed(perceived, now, float("inf"), _GATE_RAD):
            self.world.teleport(b.body, perceived)
            return
        out = perceived.copy()
        out[:3, 3] = now[:3, 3] + k * (perceived[:3, 3] - now[:3, 3])
        rots = Rotation.from_matrix(np.stack([now[:3, :3], perceived[:3, :3]]))
        out[:3, :3] = Slerp([0.0, 1.0], rots)(k).as_matrix()
        self.world.teleport(b.body, out)
        if self._inside_another(b):
            self.world.teleport(b.body, now)

    def _inside_another(self, b: Body) -> bool:
        return next(self._penetrated(b), None) is not None

    def _penetrated(self, b: Body) -> Iterator[tuple[float, Body]]:
        """The bodies (no ghosts) that ``b`` is more than :data:`_INSIDE_MM` inside, with the
        signed distance (mm, negative) between them."""
        for other in self.bodies.values():
            if other is b or other.model.ghost:
                continue
            d = self.world.min_distance_mm(b.body, other.body, 0.0)
            if d is not None and d < -_INSIDE_MM:
                yield d, other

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
        edge from the hand, no gravity, the object follows the fingertips (a gripper that
        states ``gripper_holding`` false, its own object detection, grasps nothing). It is
        released after ``release_ticks`` ticks in which no fingertip of that hand holds its
        contact (a :class:`~sim.tracking.ContactTest`, which rides through noisy readings near
        the surface and lets go after clearly distant ones).

        The onset is a pinch: one fingertip touches now and every other one has touched within
        the last ``onset_window`` ticks. Noisy fingertips flicker in and out of contact; asking
        for all of them on the very same tick misses pinches (2 % of them at 8 mm of noise),
        while 3 ticks (0.15 s) catch most and still reject 25 mm near misses. Or two
        fingertips squeeze the object between them on two readings in a row
        (:meth:`_squeezed`): that catches the pinch whose one tip reads a few mm off the face
        for the whole window (its readings off the same way, smoothed and dropped frames
        repeated)."""
        hands = self._hands()
        pinched, touched = self._read_contacts(hands)
        for obj, hand in pinched.items():
            self._grasp(obj, hand, hands[hand])
            touched.add(obj)
        for obj, gr in list(self.grasps.items()):
            if obj not in self.bodies or gr.hand not in hands:
                self._release(obj)
                continue
            if obj in touched:
                gr.missed = 0
            else:  # no contact for a moment (noise): still held
                gr.missed += 1
                if gr.missed >= self.release_ticks:
                    self._release(obj)
                    continue
            pose = self._carry(gr, hands[gr.hand])
            if obj in touched:  # (where it is put down if the fingers now leave it)
                gr.held_at = pose.copy()
                gr.held_at[:2, 3] = gr.offset[:2, 3] + gr.rest.position
                gr.held_reading = gr.rest.count

    def _read_contacts(self, hands: dict[int, list[Body]]) -> tuple[dict[int, int], set[int]]:
        """This tick's contacts: the objects pinched now (object -> hand), and the held
        objects that a fingertip of their hand still holds."""
        pinched: dict[int, int] = {}
        touched: set[int] = set()
        for hand, tips in hands.items():
            if len(tips) < 2:
                continue
            node = self.graph.find_node(hand)
            if node is not None and node.get("gripper_holding") is False:
                # a gripper whose own object detection says it holds nothing: fingers closed
                # through a believed object that is not there take nothing (and let go)
                continue
            sigma = self._tip_noise(hand)[0]
            for b in self.bodies.values():
                if b.model.mass <= 0:
                    continue
                tests = [self._contact(t, b, sigma) for t in tips]
                for t, c in zip(tips, tests, strict=True):
                    if c.now:
                        self._last_touch[(t.node, b.node)] = self.ticks
                recent = [
                    self.ticks - self._last_touch.get((t.node, b.node), -(10**9))
                    < self.onset_window
                    for t in tips
                ]
                held = self.grasps.get(b.node)
                squeezed = self._squeezed(hand, b, tips, tests)
                if held is not None and held.hand == hand and any(c.touching for c in tests):
                    touched.add(b.node)
                elif held is None and (squeezed or (all(recent) and any(c.now for c in tests))):
                    pinched[b.node] = hand
                    for c in tests:
                        c.engage()
        return pinched, touched

    def _squeezed(self, hand: int, obj: Body, tips: list[Body], tests: list[ContactTest]) -> bool:
        """Whether two fingertips on either side of ``obj`` squeeze it: the sum of their
        signed distances to it is <= 0 (the span between their surfaces is less than the
        object) on :data:`SQUEEZE_READINGS` ticks in a row. A pinch's evidence is the pair's:
        a tip that reads a few mm off the face while the other reads as far inside is a
        pinch whatever the noise put where, and the sum has twice the overlap for sqrt(2)
        times one reading's noise."""
        key = (hand, obj.node)
        n = 0
        if len(tips) == 2:
            d0, d1 = tests[0].distance, tests[1].distance
            if d0 is not None and d1 is not None and d0 + d1 <= 0.0:
                w = self.world
                a, b = (w.pose(t.body)[:3, 3] for t in tips)
                span = b - a
                along = float(np.dot(w.pose(obj.body)[:3, 3] - a, span))
                if 0.0 < along < float(np.dot(span, span)):  # (the object between them)
                    n = self._squeeze.get(key, 0) + 1
        self._squeeze[key] = n
        return n >= SQUEEZE_READINGS

    def _grasp(self, obj: int, hand: int, tips: list[Body]) -> None:
        w = self.world
        mid = np.mean([w.pose(t.body)[:3, 3] for t in tips], axis=0)
        offset = w.pose(self.bodies[obj].body)
        offset[:3, 3] -= mid
        sigma, a = self._tip_noise(hand)
        raw = sigma / ema_noise(1.0, a)  # (the readings' noise before the EMA)
        noise = raw / np.sqrt(len(tips))  # (a mean of the fingertips)
        last = {t.node: w.pose(t.body)[:3, 3] for t in tips}
        track, rest = Track(mid, noise, self.hand_accel_mm_s2), Rest(mid[:2], noise)
        self.grasps[obj] = Grasp(hand, obj, offset, track, rest, ema=a, last=last)
        w.set_gravity_free(self.bodies[obj].body, True)
        self.graph.insert_or_assign_edge(hand, obj, "grasping")

    def _carry(self, gr: Grasp, tips: list[Body]) -> Array:
        """A held object sits between the fingertips: its offset from their midpoint (noise at
        the onset, mostly) fades, and it follows the midpoint's track (the fingertips' readings
        filtered for their noise along the hand's motion). Only fresh readings feed the track:
        a fingertip whose pose did not change this tick (a dropped frame keeps the last one)
        would pull the midpoint towards where it was.

        The readings come smoothed by the detector's EMA (:meth:`_tip_noise`), whose noise is
        coloured: a few readings in a row off the same way look like motion to a filter that
        takes them as independent. So the track is fed the raw readings the EMA was given,
        ``(y - (1 - a) y_last) / a`` per fingertip, whose noise is white."""
        w = self.world
        gr.offset[:3, 3] *= 1.0 - self.recentre
        gr.track.predict(self.tick_s)
        a, raws = gr.ema, []
        for t in tips:
            y = w.pose(t.body)[:3, 3]
            if t.seen_at >= self.time:
                last = gr.last.get(t.node, y)
                raws.append((y - (1.0 - a) * last) / a)
                gr.last[t.node] = y
        if len(raws) == len(tips):
            mid = np.mean(raws, axis=0)
            gr.track.update(mid)
            gr.rest.update(mid[:2])
        pose = gr.offset.copy()
        pose[:3, 3] += gr.track.position
        w.teleport(self.bodies[gr.obj].body, pose)
        return pose

    def _tip_noise(self, hand: int) -> tuple[float, float]:
        """The noise of ``hand``'s fingertip readings (mm per axis, as written) and the weight
        the detector's EMA gives a new reading: what the hand node states (``noise_sigma_mm``,
        ``smoothing_ema``, as the hand detector writes them), else this handler's
        ``fingertip_sigma_mm`` and ``fingertip_ema``. A stated value out of range is not
        used (and warned of once): it comes from another process."""
        sigma, ema = self.fingertip_sigma_mm, self.fingertip_ema
        node = self.graph.get_node(hand)
        if node is None:
            return sigma, ema
        s, e = node.get("noise_sigma_mm"), node.get("smoothing_ema")
        if s is not None:
            if isinstance(s, float) and math.isfinite(s) and 0.0 <= s <= 100.0:
                sigma = s
            else:
                self._warn(hand, "noise", f"hand {node.name!r}: noise_sigma_mm {s!r} ignored")
        if e is not None:
            if isinstance(e, float) and 0.0 < e <= 1.0:
                ema = e
            else:
                self._warn(hand, "ema", f"hand {node.name!r}: smoothing_ema {e!r} ignored")
        return sigma, ema

    def _contact(self, tip: Body, obj: Body, sigma: float) -> ContactTest:
        """The :class:`ContactTest` of ``tip`` on ``obj`` with the stated noise ``sigma``, after
        this tick's reading of their signed distance (looked for up to 3 deviations away)."""
        test = self._contacts.get((tip.node, obj.node))
        if test is None:
            test = self._contacts[(tip.node, obj.node)] = ContactTest(sigma)
        test.sigma = sigma
        within = max(1.0, 3.0 * sigma)
        test.read(self.world.min_distance_mm(tip.body, obj.body, within))
        return test

    def _release(self, obj: int) -> None:
        """Let go of ``obj``: it is left where a fingertip last held it, along the table where
        the fingertips' midpoint rested then (a :class:`~sim.tracking.Rest`: a released object
        was put down). If the midpoint has rested there since (fingers opening around the
        object), the readings since count as well; if it moved, they are no evidence of
        where the object is (fingers leaving it). It feels gravity again."""
        gr = self.grasps.pop(obj)
        b = self.bodies.get(obj)
        if b is not None:
            if gr.held_at is not None:
                since = gr.rest.since(gr.held_reading)
                if since is not None:  # (the midpoint stayed: fingers opening around it)
                    gr.held_at[:2, 3] = gr.offset[:2, 3] + since
                self.world.teleport(b.body, gr.held_at)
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
