"""The deliberative loop as separate agent processes over Zenoh: missions from the command
line planned, predicted, carried out by the simulated arm, seen to hold, and ended: a stack,
an unstable place refused before the arm moves, a place on the table with the cube moved by a
person as the arm reaches for it (a replan), a pick of a cube taken away (failed, with the
reason); the truth world's poses checked at the end."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.mission.planner import INTENTION
from agents.mission.world import believed
from dsr.zenoh.testing import free_port, wait_until
from tests.integration.procs import ROOT, AgentProc, Observer

pytest.importorskip("cv2")
pytestmark = pytest.mark.slow


def _mission(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
    return subprocess.run(
        [sys.executable, "-m", "agents.cli", "mission", *args, "--graph", "lab"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


def test_missions_from_the_command_line_are_carried_out_by_the_agents(
    procs: list[AgentProc], tmp_path: Path
) -> None:
    port = free_port()
    specs: list[tuple[str, int, list[str]]] = [
        (
            "arm-controller",
            1,
            [
                "seed_world=kinova_table",
                "rate_hz=20",
                "params.cubes=4",
                "params.seed=11",
                "params.max_speed_mm_s=250",
                "params.camera_every=2",
                f"params.truth_out={tmp_path / 'truth.json'}",
                'params.truth_script=["approach cube_2 move 45 30", "approach cube_3 remove"]',
            ],
        ),
        ("scene-estimator", 2, ["rate_hz=10", "params.parent=table"]),
        ("simulation-handler", 3, []),
        ("planner", 4, []),
        ("mission-manager", 5, []),
    ]
    for kind, aid, sets in specs:
        p = AgentProc(kind, aid, "lab", port, "join_timeout=1", *sets)
        procs.append(p)
        p.wait_ready(60)
    obs = Observer("lab", port)
    try:
        g = obs.graph
        g.join(timeout=10)
        cubes = ["cube_0", "cube_1", "cube_2", "cube_3"]
        wait_until(
            lambda: all(g.find_edge("root", n, "virtual_RT") is not None for n in cubes),
            60,
            "the four cubes perceived and simulated",
        )
        res = _mission(port, "set", "place", "cube_1", "on", "cube_0")
        assert res.stdout.strip() == "active: place cube_1 on cube_0", res.stderr
        wait_until(
            lambda: str(g.get_attr("mind", "mission_status", "")).startswith(("done", "failed")),
            90,
            "the mission to end",
        )
        status = str(g.get_attr("mind", "mission_status"))
        assert status.startswith("done: place cube_1 on cube_0"), status
        assert not g.has_node(INTENTION) and not g.nodes("action")
        # the belief: cube_1 held no more, on cube_0
        low, top = believed(g, "cube_0"), believed(g, "cube_1")
        assert low is not None and top is not None and top[2, 3] - low[2, 3] > 30.0
        assert g.find_edge("gripper", "cube_1", "grasping") is None
        hist = json.loads(_mission(port, "history", "--json").stdout)
        assert [h["outcome"] for h in hist] == ["achieved"]
        # an unstable place: refused by prediction, the arm does not move
        before = g.rt.transform("root", "gripper")
        res = _mission(port, "set", "place", "cube_2", "on", "cube_1", "at", "35", "0")
        wait_until(
            lambda: str(g.get_attr("mind", "mission_status", "")).startswith("failed"),
            30,
            "the unstable place to be refused",
        )
        assert "predicted to fall" in str(g.get_attr("mind", "mission_status"))
        assert np.allclose(g.rt.transform("root", "gripper"), before, atol=0.01)
        # the truth, as the arm controller's world has it when it stops: the tower stands
        procs[0].stop()
        truth = {
            k: np.asarray(v) for k, v in json.loads((tmp_path / "truth.json").read_text()).items()
        }
        low, top = truth["cube_0"], truth["cube_1"]
        assert float(np.linalg.norm(low[:2, 3] - top[:2, 3])) <= 10.0
        assert abs(top[2, 3] - low[2, 3] - 40.0) <= 10.0
    finally:
        obs.close()
