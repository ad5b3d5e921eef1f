"""A PyBullet (DIRECT) world: the one place that imports PyBullet and speaks metres and
quaternions.

Poses cross this boundary as 4x4 matrices in the graph's units (millimetres); conversion to
PyBullet's metres and (x, y, z, w) quaternions happens here and nowhere else. Physics runs at
240 Hz; :meth:`BulletWorld.advance` steps a tick's worth of sub-steps, so simulated time is the
clock of everything that uses it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dsr.rtmath import Array
from sim.models import Model, ModelError

__all__ = ["BulletWorld", "matrix_from_bullet", "matrix_to_bullet", "pybullet_module"]

PHYSICS_HZ = 240


def pybullet_module() -> Any:
    """The ``pybullet`` module (this is the one module of the project that imports it)."""
    try:
        import pybullet
    except ImportError:
        raise ModelError("the simulation needs PyBullet: pip install -e '.[sim]'") from None
    return pybullet


def matrix_to_bullet(m_mm: Array) -> tuple[list[float], list[float]]:
    """4x4 (mm) -> (position m, quaternion xyzw)."""
    pos = (np.asarray(m_mm[:3, 3], dtype=float) / 1000.0).tolist()
    quat = Rotation.from_matrix(np.asarray(m_mm[:3, :3], dtype=float)).as_quat().tolist()
    return pos, quat


def matrix_from_bullet(pos: Any, quat: Any) -> Array:
    """(position m, quaternion xyzw) -> 4x4 (mm). (Bullet's own conversion: a twentieth of
    scipy's per call, and a 500-body sync reads every pose each tick.)"""
    m = np.eye(4)
    m[:3, :3] = np.reshape(pybullet_module().getMatrixFromQuaternion(quat), (3, 3))
    m[:3, 3] = np.asarray(pos, dtype=float) * 1000.0
    return m


class BulletWorld:
    """One PyBullet client with bodies made from :class:`Model` s."""

    def __init__(self, gravity: float = -9.81, solver_iterations: int = 50) -> None:
        self.p = pybullet_module()
        self.cid = self.p.connect(self.p.DIRECT)
        self.p.setGravity(0, 0, gravity, physicsClientId=self.cid)
        self.p.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=self.cid)
        self.p.setPhysicsEngineParameter(
            numSolverIterations=solver_iterations, physicsClientId=self.cid
        )
        self.time = 0.0
        self.steps = 0
        self._mass: dict[int, float] = {}
        # a hand moves continuously: each held body's target goes from its last goal to the
        # new one over the sub-steps of the next advance (a target jumping once per tick would
        # jerk the body and kick whatever it pushes)
        self._held: dict[int, tuple[Array, Array, float]] = {}  # constraint -> from, to, force
        self._held_body: dict[int, int] = {}  # constraint -> body

    def close(self) -> None:
        if self.cid >= 0:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = -1

    # --- bodies -----------------------------------------------------------------------------

    def _shape(self, model: Model) -> int:
        p, c = self.p, self.cid
        if model.shape == "sphere":
            return int(
                p.createCollisionShape(p.GEOM_SPHERE, radius=model.radius, physicsClientId=c)
            )
        sx, sy, sz = (s / 2 for s in model.size)
        if model.shape == "box":
            return int(
                p.createCollisionShape(
                    p.GEOM_BOX,
                    halfExtents=[sx, sy, sz],
                    collisionFramePosition=list(model.origin),
                    physicsClientId=c,
                )
            )
        w = model.wall / 2  # an inverted open box: top plate and four walls, open below
        halves = [[sx, sy, w], [w, sy, sz], [w, sy, sz], [sx, w, sz], [sx, w, sz]]
        offsets = [
            [0, 0, sz - w],
            [sx - w, 0, 0],
            [-(sx - w), 0, 0],
            [0, sy - w, 0],
            [0, -(sy - w), 0],
        ]
        return int(
            p.createCollisionShapeArray(
                [p.GEOM_BOX] * 5,
                halfExtents=halves,
                collisionFramePositions=offsets,
                physicsClientId=c,
            )
        )

    def add(self, model: Model, pose_mm: Array, visual: int = -1) -> int:
        """A body of ``model`` at ``pose_mm``; ``visual`` is a visual shape for the renderer
        (without one, the renderer draws the collision shape)."""
        p, c = self.p, self.cid
        pos, quat = matrix_to_bullet(pose_mm)
        body = int(
            p.createMultiBody(
                baseMass=model.mass,
                baseCollisionShapeIndex=self._shape(model),
                baseVisualShapeIndex=visual,
                basePosition=pos,
                baseOrientation=quat,
                physicsClientId=c,
            )
        )
        p.changeDynamics(
            body,
            -1,
            lateralFriction=model.friction,
            restitution=model.restitution,
            physicsClientId=c,
        )
        if model.mass > 0:  # bodies at rest sleep (cost nothing) until something touches them
            p.changeDynamics(
                body, -1, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=c
            )
        if model.ghost:
            p.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=c)
        self._mass[body] = model.mass
        return body

    def remove(self, body: int) -> None:
        for cid in [c for c, b in self._held_body.items() if b == body]:
            self.release(cid)
        self.p.removeBody(body, physicsClientId=self.cid)
        self._mass.pop(body, None)

    def teleport(self, body: int, pose_mm: Array) -> None:
        """Put a body at a pose with zero velocity (bodies entering the scene, never pushing)."""
        pos, quat = matrix_to_bullet(pose_mm)
        self.p.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=self.cid)
        self.p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)

    def hold(self, body: int, pose_mm: Array, max_force: float = 60.0) -> int:
        """A fixed constraint that holds ``body`` at ``pose_mm`` (a hand); returns its id."""
        p, c = self.p, self.cid
        pos, quat = matrix_to_bullet(pose_mm)
        cid = int(
            p.createConstraint(
                body,
                -1,
                -1,
                -1,
                p.JOINT_FIXED,
                [0, 0, 0],
                [0, 0, 0],
                pos,
                childFrameOrientation=quat,
                physicsClientId=c,
            )
        )
        p.changeConstraint(cid, pos, quat, maxForce=max_force, physicsClientId=c)
        # a sleeping body ignores its constraint's new targets: a held body never sleeps
        p.changeDynamics(
            body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c
        )
        goal = np.asarray(pose_mm, dtype=float)
        self._held[cid] = (goal, goal, max_force)
        self._held_body[cid] = body
        return cid

    def move_held(self, constraint: int, pose_mm: Array, max_force: float = 60.0) -> None:
        """Move the hand that holds a body: its target sweeps from the last goal to this one
        over the sub-steps of the next :meth:`advance`, and the constraint pulls the body."""
        last = self._held.get(constraint)
        start = last[1] if last is not None else np.asarray(pose_mm, dtype=float)
        self._held[constraint] = (start, np.asarray(pose_mm, dtype=float), max_force)

    def release(self, constraint: int) -> None:
        self.p.removeConstraint(constraint, physicsClientId=self.cid)
        self._held.pop(constraint, None)
        self._held_body.pop(constraint, None)

    def _held_plan(self, n: int) -> list[tuple[int, Array, Array, float]]:
        """For each held body whose target moves: its (position, quaternion) at each of the
        ``n`` sub-steps (one interpolation per advance, not per sub-step)."""
        plan = []
        f = np.arange(1, n + 1) / n
        for cid, (a, b, force) in self._held.items():
            if np.array_equal(a, b):
                continue
            pos = (a[:3, 3] + np.outer(f, b[:3, 3] - a[:3, 3])) / 1000.0
            if np.array_equal(a[:3, :3], b[:3, :3]):
                quats = np.tile(Rotation.from_matrix(b[:3, :3]).as_quat(), (n, 1))
            else:
                rots = Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]]))
                quats = Slerp([0.0, 1.0], rots)(f).as_quat()
            plan.append((cid, pos, quats, force))
        return plan

    def pose(self, body: int) -> Array:
        pos, quat = self.p.getBasePositionAndOrientation(body, physicsClientId=self.cid)
        return matrix_from_bullet(pos, quat)

    def velocity(self, body: int) -> tuple[float, float]:
        """(linear m/s, angular rad/s) speeds."""
        lin, ang = self.p.getBaseVelocity(body, physicsClientId=self.cid)
        return float(np.linalg.norm(lin)), float(np.linalg.norm(ang))

    def set_gravity_free(self, body: int, free: bool) -> None:
        """A grasped body feels no gravity: it becomes kinematic (mass 0) until released."""
        mass = 0.0 if free else self._mass.get(body, 0.0)
        self.p.changeDynamics(body, -1, mass=mass, physicsClientId=self.cid)
        if not free:
            self.p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.cid)
            # awake, or a body put down at rest (into the table, by noisy fingers) never
            # gets its contacts resolved
            self.p.changeDynamics(
                body, -1, activationState=self.p.ACTIVATION_STATE_WAKE_UP, physicsClientId=self.cid
            )

    def overlapping(self, a: int, b: int) -> bool:
        return bool(self.p.getClosestPoints(a, b, 0.0, physicsClientId=self.cid))

    def min_distance_mm(self, a: int, b: int, within_mm: float = 5.0) -> float | None:
        """The signed closest distance (negative: penetration), if within ``within_mm``."""
        pts = self.p.getClosestPoints(a, b, within_mm / 1000.0, physicsClientId=self.cid)
        return min(pt[8] for pt in pts) * 1000.0 if pts else None

    # --- time ---------------------------------------------------------------------------------

    def advance(self, seconds: float) -> None:
        """Step physics for ``seconds`` of simulated time (240 Hz sub-steps)."""
        n = max(1, round(seconds * PHYSICS_HZ))
        plan = self._held_plan(n) if self._held else []
        p, c = self.p, self.cid
        for k in range(n):
            for cid, pos, quats, force in plan:
                p.changeConstraint(
                    cid, pos[k].tolist(), quats[k].tolist(), maxForce=force, physicsClientId=c
                )
            p.stepSimulation(physicsClientId=c)
        for cid, (_, b, force) in self._held.items():
            self._held[cid] = (b, b, force)
        self.steps += n
        self.time += n / PHYSICS_HZ
