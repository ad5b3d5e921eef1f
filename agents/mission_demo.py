"""The mission part of ``cortex demo``: the deliberative loop closed, as agent processes.

1. The arm controller (a simulated Gen3 and gripper; three tagged cubes in its truth world),
   the scene estimator (cubes hung from the table), the simulation handler, the planner and
   the mission manager start on loopback at a rendezvous port of their own.
2. A person asks for "place cube_2 on cube_0" (what ``cortex mission set`` writes). The planner
   writes the plan under the intention, the simulation handler predicts the place, the arm
   carries the plan out, the planner sees the tower in the perceived world and the mission
   manager ends the mission. The plan is printed as it progresses.
3. A second place, half off the tower ("place cube_1 on cube_2 at 30 0"), is predicted to fall
   and refused before the arm moves.

Every wait is bounded; the exit status says whether both went as they should.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents._demo_procs import DemoRun, wait_for
from agents.mission.plan import plan_actions
from agents.mission.planner import INTENTION
from agents.mission_manager import read_history
from dsr import Graph

__all__ = ["MISSIONS", "MissionDemoResult", "run_mission_demo"]

MISSIONS = ("place cube_2 on cube_0", "place cube_1 on cube_2 at 30 0")


@dataclass
class MissionDemoResult:
    ok: bool
    statuses: list[str] = field(default_factory=list)
    set_to_moving_s: float | None = None  # mission asked -> the gripper's pose changes
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def _status_after(g: Graph, asked: int) -> str | None:
    """``mission_status`` if the mission manager wrote it after the request stamped ``asked``."""
    node = g.find_node("mind")
    a = None if node is None else node.attrs.get("mission_status")
    return str(a.value) if a is not None and a.hlc > asked else None


def _follow(
    g: Graph, say: Callable[..., Any], timeout: float, asked: int
) -> tuple[str, float | None]:
    """Print the plan's progress until the mission asked for at stamp ``asked`` ends; its
    status and when the arm first moved (s after the start of the wait)."""
    t0 = time.monotonic()
    start = g.rt.transform("root", "gripper")
    moved: float | None = None
    shown: dict[int, str] = {}
    version, state = None, None
    while time.monotonic() - t0 < timeout:
        status = _status_after(g, asked)
        if moved is None and not np.allclose(g.rt.transform("root", "gripper"), start, atol=0.01):
            moved = time.monotonic() - t0
        node = g.find_node(INTENTION)
        if node is not None:
            v, s = node.get("plan_version"), node.get("plan_state")
            actions = plan_actions(g, INTENTION)
            if v != version and actions:
                version = v
                why = node.get("plan_reason") or ""
                say(
                    f"[planner]            plan {v}: "
                    + ", ".join(f"{a.kind}" for a in actions)
                    + (f"   ({why})" if why else "")
                )
            for a in actions:
                tag = a.status + (f" ({a.predicted})" if a.predicted else "")
                if shown.get(a.id) != tag and (a.status != "pending" or a.predicted):
                    shown[a.id] = tag
                    who = (
                        "[simulation-handler]" if a.status == "pending" else "[arm-controller]    "
                    )
                    what = f"predicted: {a.predicted}" if a.status == "pending" else a.status
                    say(f"{who} {a.index + 1:>2}. {a.kind} {a.obj}: {what}")
            if s != state:
                state = s
                say(f"[planner]            {s}")
        elif status is not None and not status.startswith("active"):
            return status, moved
        time.sleep(0.05)
    return "(the mission did not end in time)", moved


def run_mission_demo(quiet: bool = False) -> MissionDemoResult:
    say: Callable[..., Any] = (lambda *_: None) if quiet else print
    t0 = time.monotonic()
    res = MissionDemoResult(ok=False)
    run = DemoRun()
    agents = [
        (
            "arm-controller",
            "1",
            "seed_world=kinova_table",
            "join_timeout=0.5",
            "rate_hz=20",
            "params.cubes=3",
            "params.seed=11",
            "params.max_speed_mm_s=250",
            "params.camera_every=2",
        ),
        ("scene-estimator", "2", "params.parent=table"),
        ("simulation-handler", "3"),
        ("planner", "4"),
        ("mission-manager", "5"),
    ]
    try:
        for kind, aid, *sets in agents:
            sets_args = [x for s in sets for x in ("--set", s)]
            if run.start(kind, "--id", aid, "--graph", "demo", *sets_args) is None:
                res.problems.append(f"the {kind} did not start")
                return res
            say(f"[{kind}]".ljust(21) + " up")
        g = run.observe(9)
        cubes = ("cube_0", "cube_1", "cube_2")
        if not wait_for(
            lambda: all(g is not None and g.find_edge("root", c, "virtual_RT") for c in cubes), 60
        ):
            res.problems.append("the three cubes were not perceived and simulated in 60 s")
            return res
        say("[scene-estimator]     cube_0, cube_1, cube_2 perceived; simulated on the table")
        for i, text in enumerate(MISSIONS):
            say(f"\n[person]             cortex mission set '{text}'")
            g.set_attr("mind", "mission_request", text)
            asked = g.get_node("mind").attrs["mission_request"].hlc
            status, moved = _follow(g, say, 90.0, asked)
            res.statuses.append(status)
            say(f"[mission-manager]    {status}")
            if i == 0:
                res.set_to_moving_s = None if moved is None else round(moved, 3)
                if not status.startswith(f"done: {text}"):
                    res.problems.append(f"'{text}' did not succeed: {status}")
            else:
                if "predicted to fall" not in status:
                    res.problems.append(f"'{text}' was not refused by prediction: {status}")
                if moved is not None:
                    res.problems.append("the arm moved for a place predicted to fall")
        say("\n[mission-manager]    history:")
        for h in read_history(g):
            say(f"                     {h['outcome']:>9}  {h['seconds']:5.1f} s  {h['text']}")
        res.ok = not res.problems
        return res
    finally:
        run.close()
        res.seconds = round(time.monotonic() - t0, 2)
        say(
            f"\nmission demo: {'OK' if res.ok else 'FAILED: ' + '; '.join(res.problems)} "
            f"({res.seconds:.1f} s)"
        )


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(run_mission_demo().__dict__, default=str))
