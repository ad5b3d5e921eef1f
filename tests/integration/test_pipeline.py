"""The paper's pipeline as separate processes over Zenoh: the simulated arm renders its wrist
camera, the scene estimator puts the tagged cubes under the camera, the simulation handler
writes its virtual_RT opinion back - everything headless, on loopback, bounded waits."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsr.zenoh.testing import free_port, wait_until
from tests.integration.procs import AgentProc, Observer

pytest.importorskip("cv2")
pytestmark = pytest.mark.slow


def _start(procs: list[AgentProc], port: int, specs: list[tuple[Any, ...]]) -> Observer:
    """Start the agents (kind, id, --set items...) one after the other, then an observer: a
    live peer, so that a delta it misses under load (a grasp's edge is there for a few
    seconds only) is repaired by anti-entropy, which answers live peers only."""
    for kind, aid, *sets in specs:
        p = AgentProc(kind, aid, "lab", port, "join_timeout=1", *sets)
        procs.append(p)
        p.wait_ready(60)
    return Observer("lab", port, presence=True)


def test_rendered_tags_become_cubes_in_the_graph_and_in_the_simulation(
    procs: list[AgentProc], tmp_path: Path
) -> None:
    port = free_port()
    truth_file = tmp_path / "truth.json"
    specs = [
        (
            "arm-controller",
            1,
            "seed_world=kinova_table",
            "rate_hz=5",
            "params.cubes=3",
            "params.seed=4",
            f"params.truth_out={truth_file}",
        ),
        ("scene-estimator", 2, "rate_hz=10"),
        ("simulation-handler", 3),
    ]
    obs = _start(procs, port, specs)
    try:
        g = obs.graph
        g.join(timeout=10)
        names = ["cube_0", "cube_1", "cube_2"]

        def believed() -> bool:
            return all(g.find_edge("root", n, "virtual_RT") is not None for n in names)

        wait_until(believed, 60, "three cubes in the simulator's opinion")
        cam = g.id_of("camera")
        assert all(g.rt.parent_of(n) == cam for n in names)  # perception hangs them there
        assert g.find_edge("arm_base", "gripper", "RT") is not None
        truth = {k: np.asarray(v) for k, v in json.loads(truth_file.read_text()).items()}

        def close_to_truth() -> bool:
            for n in names:
                e = g.find_edge("root", n, "virtual_RT")
                if e is None:
                    return False
                if np.linalg.norm(np.asarray(e["rt_translation"]) - truth[n][:3, 3]) > 5.0:
                    return False
            return True

        wait_until(close_to_truth, 20, "the belief within 5 mm of the truth")
        stream = g.get_attr("camera", "stream_key")
        assert isinstance(stream, str) and stream.endswith("/camera/rgbd")
        # a target tool pose on the gripper node: the simulated arm goes there by IK
        g.set_attr("gripper", "arm_target", [330.0, -20.0, 470.0, 0.0, math.pi, math.pi / 2])

        def arrived() -> bool:
            e = g.find_edge("arm_base", "gripper", "RT")
            return e is not None and abs(float(e["rt_translation"][2]) - 470.0) < 1.0

        wait_until(arrived, 30, "the gripper 30 mm lower")
    finally:
        obs.close()


def test_a_scripted_hand_grasps_a_perceived_cube_across_processes(procs: list[AgentProc]) -> None:
    port = free_port()
    specs = [
        (
            "arm-controller",
            1,
            "seed_world=kinova_table",
            "rate_hz=5",
            "params.cubes=1",
            "params.seed=2",
        ),
        ("scene-estimator", 2, "rate_hz=10"),
        ("simulation-handler", 3),
        ("hand-detector", 4, "params.target=cube_0", "params.seed=1"),
    ]
    obs = _start(procs, port, specs)
    try:
        g = obs.graph
        g.join(timeout=10)
        wait_until(
            lambda: g.find_edge("right_hand", "cube_0", "grasping") is not None,
            60,
            "the hand grasping the cube",
        )
        assert g.rt.parent_of("thumb_tip") == g.id_of("right_hand")
        assert g.rt.parent_of("right_hand") == g.id_of("camera")
        wait_until(
            lambda: g.find_edge("right_hand", "cube_0", "grasping") is None,
            30,
            "the grasp released",
        )
    finally:
        obs.close()
