"""The headless demo: replicas of one working memory surviving a faulty network.

Three agents hold replicas of the graph. The first loads the packaged Kinova world; the others
join late and bootstrap from it. A simulated arm controller streams gripper poses while a
perception agent inserts a cube under the camera; meanwhile the network drops, duplicates and
reorders messages and is partitioned for a while. After healing, anti-entropy brings every
replica to the same graph, and the structural invariants are checked.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass

from agents.treeview import render_tree
from dsr import Faults, Graph, Hub
from dsr.invariants import violations
from dsr.world import load_world, packaged_worlds

__all__ = ["DemoResult", "run_demo"]


@dataclass
class DemoResult:
    converged: bool
    violations: list[str]
    digest: str
    steps: int
    messages: int
    dropped: int
    seconds: float
    camera_in_world_mm: list[float]


def run_demo(seed: int = 0, steps: int = 600, drop: float = 0.2, quiet: bool = False) -> DemoResult:
    say = (lambda *_: None) if quiet else print
    rng = random.Random(seed)
    hub = Hub(seed, Faults(drop=drop, duplicate=0.05, reorder=True, max_delay=3))
    t0 = time.perf_counter()
    arm = Graph(1, "demo", transport=hub.transport())
    load_world(arm, packaged_worlds()["kinova_table"])
    say(f"[arm-controller] loaded the kinova_table world: {len(arm)} nodes")
    perception = Graph(2, "demo", transport=hub.transport())
    viewer = Graph(3, "demo", transport=hub.transport())
    for g in (perception, viewer):
        g.anti_entropy(peer=1)
    hub.run_until_quiet()
    say(
        f"[scene-estimator, viewer] joined: digests equal = "
        f"{perception.state_digest() == arm.state_digest() == viewer.state_digest()}"
    )
    cube = None
    for step in range(steps):
        # the arm streams the gripper pose (a slow circle over the table)
        a = 2 * math.pi * step / steps
        arm.rt.insert_or_assign(
            "arm_base",
            "gripper",
            [330 + 50 * math.cos(a), -20 + 50 * math.sin(a), 500],
            [0, math.pi, math.pi / 2],
        )
        if step == steps // 5 and perception.find_node("camera") is not None:
            cube = perception.insert_node("cube", "cube_0", {"tag_id": 0, "cube_size": 40.0})
            say(f"[scene-estimator] step {step}: cube_0 detected under the camera")
        if cube is not None and perception.has_node(cube) and perception.has_node("camera"):
            perception.rt.insert_or_assign(
                "camera",
                cube,
                [rng.gauss(0, 1.5), rng.gauss(0, 1.5), 630],
                [0, 0, rng.gauss(0, 0.02)],
            )
        if step == steps // 3:
            hub.partition([1], [2, 3])
            say(f"[network] step {step}: partition {{arm}} | {{scene-estimator, viewer}}")
        if step == 2 * steps // 3:
            hub.heal()
            say(f"[network] step {step}: healed")
        if step % 50 == 0:
            rng.choice([arm, perception, viewer]).anti_entropy()
        hub.pump(1)
    hub.heal()
    hub.faults = Faults()
    graphs = [arm, perception, viewer]
    rounds = 0
    while len({g.state_digest() for g in graphs}) > 1 and rounds < 10:
        for g in graphs:
            g.anti_entropy()
        hub.run_until_quiet()
        rounds += 1
    converged = len({g.state_digest() for g in graphs}) == 1
    bad = [f"agent {g.agent_id}: {v}" for g in graphs for v in violations(g)]
    cam = viewer.rt.transform_point("root", [0, 0, 0], "camera")
    say(f"[anti-entropy] {rounds} round(s) after healing")
    say("\nthe viewer's replica:\n" + render_tree(viewer))
    result = DemoResult(
        converged=converged,
        violations=bad,
        digest=viewer.state_digest(),
        steps=steps,
        messages=hub.delivered,
        dropped=hub.dropped,
        seconds=time.perf_counter() - t0,
        camera_in_world_mm=[round(float(x), 2) for x in cam],
    )
    say(
        f"\nconverged: {converged}   invariant violations: {len(bad)}   "
        f"messages delivered: {hub.delivered}, dropped: {hub.dropped}   "
        f"time: {result.seconds:.2f} s"
    )
    return result
