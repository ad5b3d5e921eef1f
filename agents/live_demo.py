"""The live part of ``cortex demo``: agent processes over Zenoh with the simulator in the loop.

1. A keeper agent seeds the graph with the Kinova table world; the simulation handler joins.
2. This process plays the scene estimator: it hangs three perceived cubes from the camera,
   floating 5-30 mm above the table and two of them interpenetrating, as perception does.
3. The simulator settles them and writes its opinion back as virtual_RT edges.
4. The simulation handler is killed with SIGKILL: its agent node vanishes from the graph. It
   is restarted with the same id, rejoins, rebuilds its bodies and goes on.

Everything runs on loopback at a rendezvous port of its own; every wait is bounded.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsr import Graph
from dsr.zenoh_transport import ZenohTransport
from dsr.zsession import ZenohSettings, open_session

__all__ = ["LiveResult", "run_live_demo"]

ROOT = Path(__file__).resolve().parents[1]
CUBES = [  # perceived centres in the world (mm): floating, and cube_1 / cube_2 interpenetrating
    ("cube_0", [380.0, -60.0, 45.0]),
    ("cube_1", [440.0, 40.0, 32.0]),
    ("cube_2", [472.0, 40.0, 28.0]),
]


@dataclass
class LiveResult:
    ok: bool
    cubes: dict[str, dict[str, float]] = field(default_factory=dict)
    kill_noticed_s: float | None = None
    restarted_rejoined: bool = False
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(pred: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


class _Proc:
    def __init__(self, port: int, *args: str) -> None:
        env = {**os.environ, "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}"}
        self.p = subprocess.Popen([sys.executable, "-m", "agents.cli", "agent", "run", *args],
                                  cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)

    def ready(self, timeout: float = 60.0) -> bool:
        assert self.p.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.p.stdout.readline()
            if not line:
                return False
            try:
                if json.loads(line).get("event") == "ready":
                    return True
            except json.JSONDecodeError:
                continue
        return False

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)


def run_live_demo(quiet: bool = False) -> LiveResult:
    say: Callable[..., Any] = (lambda *_: None) if quiet else print
    t0 = time.monotonic()
    res = LiveResult(ok=False)
    port = _free_port()
    procs: list[_Proc] = []
    session = None
    g: Graph | None = None
    try:
        keeper = _Proc(port, "idle", "--id", "1", "--graph", "demo", "--set", "join_timeout=0.5",
                       "--set", "seed_world=kinova_table")
        procs.append(keeper)
        if not keeper.ready():
            res.problems.append("the keeper agent did not start")
            return res
        say("[keeper]             seeded graph 'demo' with the kinova_table world")
        sim = _Proc(port, "simulation-handler", "--id", "2", "--graph", "demo")
        procs.append(sim)
        if not sim.ready():
            res.problems.append("the simulation handler did not start")
            return res
        say("[simulation-handler] joined: PyBullet mirrors the graph at 20 Hz")
        session = open_session(ZenohSettings(rendezvous=f"tcp/127.0.0.1:{port}"))
        g = Graph(3, "demo", transport=ZenohTransport(session, "demo"))
        g.join(timeout=10)
        g.start_anti_entropy(0.5)
        cam = g.id_of("camera")
        assert cam is not None
        world_cam = g.rt.transform("root", cam)
        for name, pos in CUBES:
            local = (g.rt.invert(world_cam) @ [*pos, 1.0])[:3]
            g.insert_node("cube", name, {"tag_id": int(name[-1]), "cube_size": 40.0})
            g.rt.insert_or_assign(cam, name, local, [0.05, -0.04, 0.3])
        say("[scene-estimator]    3 cubes under the camera: floating 8-25 mm, two overlapping"
            " by 8 mm")

        def settled() -> bool:
            assert g is not None
            for name, _ in CUBES:
                e = g.find_edge("root", name, "virtual_RT")
                if e is None or abs(float(e["rt_translation"][2]) - 20.0) > 1.0:
                    return False
            return True

        if not _wait(settled, 20):
            res.problems.append("the simulator did not settle the cubes in 20 s")
        say("\n cube     perceived z   simulated z   simulated x, y (mm)")
        for name, pos in CUBES:
            e = g.find_edge("root", name, "virtual_RT")
            t = [float(x) for x in e["rt_translation"]] if e else [float("nan")] * 3
            res.cubes[name] = {"perceived_z": pos[2], "sim_x": t[0], "sim_y": t[1],
                               "sim_z": t[2]}
            say(f" {name}  {pos[2]:>11.1f}   {t[2]:>11.2f}   {t[0]:8.1f}, {t[1]:8.1f}")
        gap = abs(res.cubes["cube_2"]["sim_x"] - res.cubes["cube_1"]["sim_x"])
        say(f" cube_1 and cube_2 centres now {gap:.1f} mm apart (40 mm cubes: no overlap)\n")
        if gap < 39.0:
            res.problems.append(f"cube_1 and cube_2 still overlap ({gap:.1f} mm apart)")
        t_kill = time.monotonic()
        sim.stop(signal.SIGKILL)
        say("[demo]               kill -9 the simulation handler")
        if _wait(lambda: g is not None and not g.has_node("agent_2"), 10):
            res.kill_noticed_s = round(time.monotonic() - t_kill, 3)
            say(f"[presence]           agent_2 removed from the graph after "
                f"{res.kill_noticed_s:.2f} s; its cubes stay")
        else:
            res.problems.append("the killed agent's node was not removed")
        sim2 = _Proc(port, "simulation-handler", "--id", "2", "--graph", "demo")
        procs.append(sim2)
        if sim2.ready() and _wait(lambda: g is not None and g.has_node("agent_2"), 10):
            g.rt.insert_or_assign(cam, "cube_0", (g.rt.invert(world_cam) @ [380, -60, 60, 1])[:3],
                                  [0, 0, 0.3])  # perceived again, 40 mm too high

            def resettled() -> bool:
                assert g is not None
                e = g.find_edge("root", "cube_0", "virtual_RT")
                return e is not None and abs(float(e["rt_translation"][2]) - 20) < 1 and (
                    e.attrs["rt_translation"].agent_id == 2)

            res.restarted_rejoined = _wait(resettled, 20)
            say("[simulation-handler] restarted with the same id: rejoined and settled cube_0 "
                f"again: {res.restarted_rejoined}")
        if not res.restarted_rejoined:
            res.problems.append("the restarted simulation handler did not take over")
        res.ok = not res.problems
        return res
    finally:
        if g is not None:
            g.close()
        if session is not None:
            session.close()
        for p in procs:
            p.stop()
        res.seconds = round(time.monotonic() - t0, 2)
        say(f"\nlive demo: {'OK' if res.ok else 'FAILED: ' + '; '.join(res.problems)} "
            f"({res.seconds:.1f} s)")
