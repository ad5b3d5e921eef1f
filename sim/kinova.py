"""A simulated Kinova Gen3: a URDF built from its published kinematics, FK and IK in PyBullet.

The joint chain comes from the Denavit-Hartenberg table of the Gen3 user guide
(``sim/data/kinova_gen3.json``); :func:`gen3_urdf` writes it as a URDF (one revolute joint per
row, a cylinder per link) into the cache directory. :class:`KinovaGen3` loads it into a PyBullet
client of its own with a fixed base and gives the tool pose (mm, from the arm base) for joint
angles, and joint angles for a tool pose (PyBullet's damped least-squares IK, refined until
the pose error is under a tolerance).
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dsr.rtmath import Array
from sim.bullet import matrix_from_bullet, matrix_to_bullet
from sim.tags import cache_dir

__all__ = ["KinovaGen3", "dh_forward", "gen3_urdf", "load_kinematics"]


def load_kinematics() -> dict[str, Any]:
    text = resources.files("sim").joinpath("data/kinova_gen3.json").read_text()
    data: dict[str, Any] = json.loads(text)
    return data


def _dh(alpha: float, a: float, d: float) -> Array:
    """Tz(d) * Tx(a) * Rx(alpha): the fixed part of a DH row (after the joint's rotation)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, d], [0, 0, 0, 1]], float)


def _rz(q: float) -> Array:
    c, s = math.cos(q), math.sin(q)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float)


def dh_forward(q: Any, kin: dict[str, Any] | None = None) -> Array:
    """The tool pose (4x4, metres) for joint angles ``q`` straight from the DH table."""
    kin = kin or load_kinematics()
    m = _dh(kin["base_alpha"], 0.0, 0.0)
    for qi, row in zip(q, kin["dh"], strict=True):
        m = m @ _rz(float(qi) + row["offset"]) @ _dh(row["alpha"], row["a"], row["d"])
    return m


def _origin(m: Array) -> str:
    rpy = Rotation.from_matrix(m[:3, :3]).as_euler("xyz")
    return '<origin xyz="{:.6f} {:.6f} {:.6f}" rpy="{:.6f} {:.6f} {:.6f}"/>'.format(*m[:3, 3], *rpy)


def gen3_urdf() -> Path:
    """Write (once) and return the URDF of the Gen3 arm."""
    kin = load_kinematics()
    rows = kin["dh"]
    r = kin["link_radius"]
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="kinova_gen3">',
        '<link name="base_link"><inertial><mass value="1.7"/>'
        '<inertia ixx="0.005" iyy="0.005" izz="0.003" ixy="0" ixz="0" iyz="0"/>'
        "</inertial></link>",
    ]
    fixed = _dh(kin["base_alpha"], 0.0, 0.0)  # from the previous link to this joint's frame
    for i, row in enumerate(rows):
        child = f"link_{i + 1}"
        # the joint's offset is folded into its origin, so q = 0 is the DH zero pose
        origin = fixed @ _rz(row["offset"])
        seg = _dh(row["alpha"], row["a"], row["d"])
        length = max(float(np.linalg.norm(seg[:3, 3])), 0.02)
        mid = seg[:3, 3] / 2
        geom = (
            f'<origin xyz="{mid[0]:.6f} {mid[1]:.6f} {mid[2]:.6f}"/>'
            f'<geometry><cylinder radius="{r}" length="{length:.6f}"/></geometry>'
        )
        mass = kin["link_mass"][i]
        parts.append(
            f'<link name="{child}"><inertial><mass value="{mass}"/>'
            f'<inertia ixx="0.004" iyy="0.004" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>'
            f"<visual>{geom}</visual><collision>{geom}</collision></link>"
        )
        lim = kin["limits"][i]
        kind = "continuous" if lim is None else "revolute"
        limit = (
            '<limit effort="39" velocity="1.39"/>'
            if lim is None
            else f'<limit lower="{lim[0]}" upper="{lim[1]}" effort="39" velocity="1.39"/>'
        )
        parent = "base_link" if i == 0 else f"link_{i}"
        parts.append(
            f'<joint name="joint_{i + 1}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/>{_origin(origin)}<axis xyz="0 0 1"/>{limit}'
            "</joint>"
        )
        fixed = seg
    parts.append(
        '<link name="tool_frame"><inertial><mass value="0.01"/>'
        '<inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/>'
        "</inertial></link>"
    )
    parts.append(
        '<joint name="tool" type="fixed"><parent link="link_7"/>'
        f'<child link="tool_frame"/>{_origin(fixed)}</joint>'
    )
    parts.append("</robot>")
    path = cache_dir("robots") / "kinova_gen3.urdf"
    text = "\n".join(parts) + "\n"
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


class KinovaGen3:
    """The arm in a PyBullet client of its own: kinematics only (no dynamics is stepped)."""

    def __init__(self) -> None:
        from sim.bullet import pybullet_module

        self.p = p = pybullet_module()
        self.cid = p.connect(p.DIRECT)
        self.body = p.loadURDF(str(gen3_urdf()), useFixedBase=True, physicsClientId=self.cid)
        n = p.getNumJoints(self.body, physicsClientId=self.cid)
        self.joints = [
            j
            for j in range(n)
            if p.getJointInfo(self.body, j, physicsClientId=self.cid)[2] == p.JOINT_REVOLUTE
        ]
        self.tool_link = n - 1
        info = [p.getJointInfo(self.body, j, physicsClientId=self.cid) for j in self.joints]
        self.lower = [i[8] if i[8] < i[9] else -2 * math.pi for i in info]
        self.upper = [i[9] if i[8] < i[9] else 2 * math.pi for i in info]

    def set_joints(self, q: Any) -> None:
        for j, qi in zip(self.joints, q, strict=True):
            self.p.resetJointState(self.body, j, float(qi), physicsClientId=self.cid)

    def joints_now(self) -> Array:
        return np.array(
            [self.p.getJointState(self.body, j, physicsClientId=self.cid)[0] for j in self.joints]
        )

    def tool_pose(self, q: Any | None = None) -> Array:
        """The tool flange pose from the arm base (4x4, mm), at ``q`` or at the current joints."""
        if q is not None:
            self.set_joints(q)
        st = self.p.getLinkState(
            self.body, self.tool_link, computeForwardKinematics=True, physicsClientId=self.cid
        )
        return matrix_from_bullet(st[4], st[5])

    def ik(
        self,
        target_mm: Array,
        tol_mm: float = 0.1,
        tol_rad: float = 1e-3,
        rounds: int = 20,
        restarts: int = 8,
    ) -> Array:
        """Joint angles that put the tool at ``target_mm``; ValueError if unreachable.

        Damped least squares can stall in a poor configuration: after ``rounds`` refinements
        it restarts from other (seeded, so reproducible) joint configurations."""
        rng = np.random.default_rng(0)
        best = (math.inf, math.inf)
        for attempt in range(restarts + 1):
            if attempt:
                self.set_joints(rng.uniform(-1.5, 1.5, len(self.joints)))
            q, dt, dr = self._ik_from_here(target_mm, rounds, tol_mm, tol_rad)
            if dt <= tol_mm and dr <= tol_rad:
                return q
            best = min(best, (dt, dr))
        raise ValueError(
            f"tool pose out of reach: {best[0]:.1f} mm / {math.degrees(best[1]):.2f} deg off"
        )

    def _ik_from_here(
        self, target_mm: Array, rounds: int, tol_mm: float, tol_rad: float
    ) -> tuple[Array, float, float]:
        pos, quat = matrix_to_bullet(target_mm)
        dt = dr = math.inf
        q: Any = self.joints_now()
        for _ in range(rounds):
            q = self.p.calculateInverseKinematics(
                self.body,
                self.tool_link,
                pos,
                quat,
                lowerLimits=self.lower,
                upperLimits=self.upper,
                jointRanges=[u - lo for lo, u in zip(self.lower, self.upper, strict=True)],
                restPoses=list(self.joints_now()),
                maxNumIterations=200,
                residualThreshold=1e-6,
                physicsClientId=self.cid,
            )
            self.set_joints(q)
            got = self.tool_pose()
            dt = float(np.linalg.norm(got[:3, 3] - target_mm[:3, 3]))
            dr = float(
                np.linalg.norm(Rotation.from_matrix(got[:3, :3].T @ target_mm[:3, :3]).as_rotvec())
            )
            if dt <= tol_mm and dr <= tol_rad:
                break
        return np.asarray(q, float), dt, dr

    def close(self) -> None:
        if self.cid >= 0:
            self.p.disconnect(physicsClientId=self.cid)
            self.cid = -1
