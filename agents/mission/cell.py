"""The robot cell in one process, on simulated time: every agent of the deliberative loop
stepped in turn on one graph, for tests, benchmarks and sweeps that need no network.

The same pieces the agent processes run: the simulated Gen3, its wrist camera rendering the
truth world and the gripper acting on it (:mod:`agents.arm_controller`'s devices, carried out
by :class:`~agents.mission.executor.PlanExecutor`), the scene estimator's tag detection, the
simulation handler with its place predictions, the planner and the mission manager. Nothing
waits for wall time: :meth:`Cell.run` steps the clock by ``tick_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from agents.arm_controller import run_truth_script
from agents.mission.executor import PlanExecutor
from agents.mission.plan import Action
from agents.mission.planner import INTENTION, Planner, PlannerParams
from agents.mission.predictions import predict_pending
from agents.mission_manager import MissionManager
from agents.perception.scene import SceneEstimator, camera_intrinsics, depth_metres
from agents.perception.tags import CubeTagEstimator
from dsr import Graph
from dsr.rtmath import Array, euler_from_matrix
from dsr.world import load_world, packaged_worlds
from sim.arm import SimulatedGen3
from sim.gripper import SimulatedGripper
from sim.handler import SimulationHandler
from sim.wrist_camera import SimulatedWristCamera

__all__ = ["Cell", "CellResult"]


@dataclass
class CellResult:
    status: str
    seconds: float  # simulated time the mission took
    plan: list[str] = field(default_factory=list)  # each action as it ended


class Cell:
    """The simulated cell with ``cubes`` cubes laid out by ``seed``."""

    def __init__(
        self,
        cubes: int = 3,
        seed: int = 0,
        *,
        tick_s: float = 0.05,
        speed_mm_s: float = 250.0,
        camera_every: int = 2,
        planner: PlannerParams | None = None,
        script: tuple[str, ...] = (),
    ) -> None:
        self.time = 0.0
        self.tick_s = tick_s
        self.camera_every = camera_every
        g = self.g = Graph(1, "cell")
        load_world(g, packaged_worlds()["kinova_table"])
        self.intr = camera_intrinsics(g, "camera")
        self.arm = SimulatedGen3(g.rt.transform("arm_base", "gripper"))
        self.arm.start()
        hand_eye = g.rt.transform("gripper", "camera")
        base = g.rt.transform("root", "arm_base")
        self.camera = SimulatedWristCamera(
            self.intr, lambda: base @ self.arm.tool_pose() @ hand_eye, cubes=cubes, seed=seed
        )
        self.camera.start()
        self.gripper = SimulatedGripper(
            lambda: (self.camera.truth, self.camera.bodies), lambda: base @ self.arm.tool_pose()
        )
        self.gripper.start()
        self.script = list(script)  # the lines not done yet (each is done once)
        self.executor = PlanExecutor(
            g,
            self.arm,
            self.gripper,
            speed_mm_s=speed_mm_s,
            on_action=self._script,
        )
        self.tags = CubeTagEstimator(self.intr)
        self.scene = SceneEstimator(g, "camera", 3, parent="table")
        self.handler = SimulationHandler(g, tick_s=tick_s)
        self.planner = Planner(g, planner, clock=lambda: self.time)
        self.manager = MissionManager(g, clock=lambda: self.time)
        self.ticks = 0

    def _script(self, action: Action) -> None:
        run_truth_script(self.camera, self.script, action.kind, action.obj)

    def truth(self, name: str) -> Array:
        """The truth world's pose of ``cube_<i>`` (4x4, mm)."""
        pose: Array = self.camera.truth.pose(self.camera.bodies[int(name.split("_")[1])])
        return pose

    def tick(self) -> None:
        g, dt = self.g, self.tick_s
        self.executor.step(dt)
        self.gripper.advance(dt)
        tool = self.arm.tool_pose()
        g.rt.insert_or_assign("arm_base", "gripper", tool[:3, 3], euler_from_matrix(tool[:3, :3]))
        if self.ticks % self.camera_every == 0:
            rgb, depth = self.camera.frame()
            self.scene.update(self.tags.estimate(rgb, depth_metres(depth)))
        self.handler.tick()
        predict_pending(g, self.handler)
        self.planner.poll()
        self.manager.poll()
        self.ticks += 1
        self.time += dt

    def settle(self, seconds: float = 1.5) -> None:
        """Let perception and the simulator see the scene before any mission."""
        for _ in range(int(seconds / self.tick_s)):
            self.tick()

    def run(self, text: str, timeout_s: float = 60.0) -> CellResult:
        """Ask for the mission ``text`` and step until it ends (or ``timeout_s`` of simulated
        time): its final ``mission_status`` and duration."""
        g = self.g
        g.set_attr("mind", "mission_request", text)
        t0 = self.time
        self.manager.poll()
        ended: list[str] = []
        seen: set[int] = set()
        while self.time - t0 < timeout_s:
            status = str(g.get_attr("mind", "mission_status", ""))
            if not g.has_node(INTENTION) and not status.startswith("active"):
                break
            self.tick()
            for e in g.out_edges(INTENTION, "has_action") if g.has_node(INTENTION) else []:
                n = g.find_node(e.destination)
                if (
                    n is not None
                    and n.get("action_status") in ("done", "failed")
                    and n.id not in seen
                ):
                    seen.add(n.id)
                    ended.append(
                        f"{n.get('action_kind')} {n.get('action_object')}: {n.get('action_status')}"
                    )
        return CellResult(str(g.get_attr("mind", "mission_status", "")), self.time - t0, ended)

    def close(self) -> None:
        self.handler.close()
        self.camera.close()
        self.arm.close()
