"""The live part of ``cortex demo``: agent processes over Zenoh with the simulator in the loop.

1. A keeper agent seeds the graph with the Kinova table world.
2. The arm controller (a simulated Kinova Gen3) writes the gripper pose and renders its wrist
   RealSense: three AprilTag cubes on the table of a truth world of its own.
3. The scene estimator detects the tags and hangs the cubes from the camera node - with the
   paper's perception failure switched on (every estimate 20 mm towards the camera along its
   ray, so the cubes float).
4. The simulation handler settles them on the table and writes its opinion back as
   virtual_RT edges, next to the truth the arm's world knows.
5. The simulation handler is killed with SIGKILL: its agent node vanishes from the graph. It
   is restarted with the same id, rejoins, rebuilds its bodies from perception and settles
   them again.

Everything runs on loopback at a rendezvous port of its own; every wait is bounded.
"""

from __future__ import annotations

import json
import math
import signal
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents._demo_procs import DemoProc, DemoRun, wait_for
from dsr import Graph

__all__ = ["LiveResult", "run_live_demo"]

CUBES = ["cube_0", "cube_1", "cube_2"]
HOVER_MM = 20.0


@dataclass
class LiveResult:
    ok: bool
    cubes: dict[str, dict[str, float]] = field(default_factory=dict)
    kill_noticed_s: float | None = None
    restarted_rejoined: bool = False
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)
    viewer_url: str | None = None


def run_live_demo(  # noqa: C901 - the demo's script, stage after stage
    quiet: bool = False, viewer_port: int | None = None, hold_s: float = 0.0
) -> LiveResult:
    """Run the live demo. With ``viewer_port`` a viewer agent serves the graph on that port
    from the start; ``hold_s`` keeps every agent up that long after the script (``inf``:
    until Ctrl-C), for a person to look."""
    say: Callable[..., Any] = (lambda *_: None) if quiet else print
    t0 = time.monotonic()
    res = LiveResult(ok=False)
    run = DemoRun()
    g: Graph | None = None
    tmp = tempfile.TemporaryDirectory(prefix="cortex-demo-")
    truth_file = Path(tmp.name) / "truth.json"

    def start(
        what: str, *args: str, command: tuple[str, ...] = ("agent", "run")
    ) -> DemoProc | None:
        p = run.start(*args, command=command)
        if p is None:
            res.problems.append(f"{what} did not start")
        return p

    try:
        if run.keeper("demo", "kinova_table") is None:
            res.problems.append("the keeper agent did not start")
            return res
        say("[keeper]             seeded graph 'demo' with the kinova_table world")
        if viewer_port is not None:
            if (
                start(
                    "the viewer",
                    "--graph",
                    "demo",
                    "--port",
                    str(viewer_port),
                    "--id",
                    "9",
                    command=("viewer",),
                )
                is None
            ):
                return res
            res.viewer_url = f"http://127.0.0.1:{viewer_port}/"
            say(f"[viewer]             the live graph in a browser: {res.viewer_url}")
        if (
            start(
                "the arm controller",
                "arm-controller",
                "--id",
                "4",
                "--graph",
                "demo",
                "--set",
                "rate_hz=5",
                "--set",
                "params.cubes=3",
                "--set",
                "params.seed=11",
                "--set",
                f"params.truth_out={truth_file}",
            )
            is None
        ):
            return res
        say("[arm-controller]     simulated Gen3 at the top view; wrist RGB-D rendered at 5 Hz")
        if (
            start(
                "the scene estimator",
                "scene-estimator",
                "--id",
                "5",
                "--graph",
                "demo",
                "--set",
                f"params.optical_offset_mm={-HOVER_MM}",
            )
            is None
        ):
            return res
        say(
            f"[scene-estimator]    AprilTag 36h11 cubes under the camera (perception failure on:"
            f" {HOVER_MM:.0f} mm towards the camera)"
        )
        sim = start("the simulation handler", "simulation-handler", "--id", "2", "--graph", "demo")
        if sim is None:
            return res
        say("[simulation-handler] joined: PyBullet mirrors the graph at 20 Hz")
        g = run.observe(3)

        def settled(after_ns: int = 0) -> bool:
            assert g is not None
            for name in CUBES:
                e = g.find_edge("root", name, "virtual_RT")
                if e is None or abs(float(e["rt_translation"][2]) - 20.0) > 1.0:
                    return False
                if e.attrs["rt_translation"].timestamp < after_ns:
                    return False
            return True

        if not wait_for(settled, 30):
            res.problems.append("the simulator did not settle the perceived cubes in 30 s")
        truth = json.loads(truth_file.read_text()) if truth_file.exists() else {}
        say("\n cube     truth z   perceived z   simulated z   |simulated - truth| (mm)")
        for name in CUBES:
            e = g.find_edge("root", name, "virtual_RT")
            sim_t = [float(x) for x in e["rt_translation"]] if e else [float("nan")] * 3
            seen = (
                g.rt.transform("root", name)[:3, 3]
                if g.has_node(name) and g.rt.parent_of(name) is not None
                else [float("nan")] * 3
            )
            true_t = truth.get(name, [[0, 0, 0, float("nan")]] * 3)
            true_xyz = [float(true_t[i][3]) for i in range(3)]
            err = math.dist(sim_t, true_xyz)
            res.cubes[name] = {
                "truth_z": true_xyz[2],
                "perceived_z": float(seen[2]),
                "sim_z": sim_t[2],
                "sim_error_mm": err,
            }
            say(
                f" {name}  {true_xyz[2]:>7.1f}   {float(seen[2]):>11.1f}   {sim_t[2]:>11.2f}"
                f"   {err:>8.2f}"
            )
            if not err <= 5.0:
                res.problems.append(f"{name}: the simulator's opinion is {err:.1f} mm off")
        t_kill = time.monotonic()
        sim.stop(signal.SIGKILL)
        say("\n[demo]               kill -9 the simulation handler")
        if wait_for(lambda: g is not None and not g.has_node("agent_2"), 10):
            res.kill_noticed_s = round(time.monotonic() - t_kill, 3)
            say(
                f"[presence]           agent_2 removed from the graph after "
                f"{res.kill_noticed_s:.2f} s; its cubes and their virtual_RT stay"
            )
        else:
            res.problems.append("the killed agent's node was not removed")
        restart_ns = time.time_ns()
        sim2 = start(
            "the restarted simulation handler", "simulation-handler", "--id", "2", "--graph", "demo"
        )
        if sim2 is not None:
            res.restarted_rejoined = wait_for(lambda: settled(restart_ns), 30)
            say(
                "[simulation-handler] restarted with the same id: rejoined, rebuilt the cubes "
                f"from perception and settled them again: {res.restarted_rejoined}"
            )
        if not res.restarted_rejoined:
            res.problems.append("the restarted simulation handler did not take over")
        res.ok = not res.problems
        _hold(say, hold_s)
        return res
    finally:
        run.close()
        tmp.cleanup()
        res.seconds = round(time.monotonic() - t0, 2)
        say(
            f"\nlive demo: {'OK' if res.ok else 'FAILED: ' + '; '.join(res.problems)} "
            f"({res.seconds:.1f} s)"
        )


def _hold(say: Callable[..., Any], hold_s: float) -> None:
    """Keep the agents up ``hold_s`` seconds (``inf``: until Ctrl-C)."""
    if hold_s <= 0:
        return
    say(
        "\n[demo]               the agents stay up for the viewer "
        + ("until Ctrl-C" if math.isinf(hold_s) else f"for {hold_s:.0f} s (Ctrl-C ends it)")
    )
    deadline = time.monotonic() + hold_s
    try:
        while time.monotonic() < deadline:
            time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
    except KeyboardInterrupt:
        say("[demo]               Ctrl-C: stopping the agents")
