"""A lab of three hosts from one launch file (network namespaces; root): how long it takes.

    sudo python benchmarks/bench_launch.py            # plain and TLS, 5 launches, 5 kills each
    sudo python benchmarks/bench_launch.py --quick    # 1 launch, 1 kill, 200 writes

Hosts as in ``tests/integration/test_launch_hosts.py``: the robot computer runs the Zenoh
router and an agent; the workstation the graph's keeper and an agent (peers dialling the
router); the laptop a viewer (a client of the router). Figures, for plain TCP and for TLS with
mutual authentication on every link:

- launch: the three ``cortex launch`` started at once -> `cortex agents --wait` on the laptop
  sees every agent alive and every replica with the same digest (the time includes that
  command's own start, about 0.6 s of Python imports, so it is an upper bound);
- restart: an agent killed with SIGKILL -> its launcher's ``ready`` event for the restarted
  one (ready means joined: it holds the graph it fetched from a live replica);
- latency: a write on the workstation -> its change event on the laptop, through the router
  (CLOCK_MONOTONIC, which the namespaces of one machine share); plain, TLS, and TLS with the
  routers' refusal log off (``audit = false``).

Writes benchmarks/results/launch.json.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks._common import emit, report

HERE = Path(__file__).resolve()
ROOT = HERE.parents[1]
ROUTER_ADDR = "10.231.0.100"
ROBOT, WORKSTATION, LAPTOP = 0, 1, 2
NAMES = {ROBOT: "robot", WORKSTATION: "workstation", LAPTOP: "laptop"}


WRITER, READER = 2**31 + 11, 2**31 + 12  # (the latency probe's replicas)
TLS = f"""[tls]
dir = "tls"
readers = ["operator"]                   # `cortex agents --wait`: it only reads
writers = {{ writer = {WRITER}, reader = {READER} }}   # the latency probe's two replicas
"""


def lab_file(d: Path, tls: bool, audit: bool = True) -> Path:
    """The three-host launch file (and, with ``tls``, its certificates) in ``d``; ``audit``:
    the router logs each refusal of its access control (the default)."""
    from agents import certs

    proto = "tls" if tls else "tcp"
    router = f"{proto}/{ROUTER_ADDR}:7447"
    if tls:
        ca = d / "tls"
        certs.init_ca(ca)
        certs.issue(ca, "robot", ips=[ROUTER_ADDR])
        for name in ("arm", "keeper", "beat", "viewer", "operator", "writer", "reader"):
            certs.issue(ca, name)
    file = d / "lab.toml"
    file.write_text(
        f"""graph = "lab3"
{TLS if tls else ""}

[supervise]
fast_s = 1.0    # (kills 1.5 s apart: each a crash after a run, so restarted at once)

[hosts.robot]
addresses = ["{ROUTER_ADDR}"]
router = {{ listen = ["{router}"]{"" if audit else ", audit = false"} }}

[hosts.workstation]
addresses = ["10.231.0.1"]
connect = ["{router}"]

[hosts.laptop]
addresses = ["10.231.0.2"]
mode = "client"
connect = ["{router}"]

[[agents]]
host = "robot"
kind = "idle"
id = 2
name = "arm"

[[agents]]
host = "workstation"
kind = "idle"
id = 1
name = "keeper"
seed_world = "kinova_table"
join_timeout = 0.5

[[agents]]
host = "workstation"
kind = "heartbeat"
id = 3
name = "beat"
rate_hz = 10.0

[[agents]]
host = "laptop"
kind = "idle"
id = 5
name = "viewer"
"""
    )
    return file


def zenoh_section(d: Path, tls: bool, name: str, mode: str) -> dict[str, Any]:
    proto = "tls" if tls else "tcp"
    z: dict[str, Any] = {
        "mode": mode,
        "connect": [f"{proto}/{ROUTER_ADDR}:7447"],
        "rendezvous": "",
    }
    if tls:
        t = d / "tls"
        z["tls"] = {
            "ca": str(t / "ca.crt"),
            "cert": str(t / f"{name}.crt"),
            "key": str(t / f"{name}.key"),
        }
    return z


class Launcher:
    """``cortex launch`` of one host; its JSON events with the time each was read."""

    def __init__(self, argv: list[str]) -> None:
        self.p = subprocess.Popen(
            argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT
        )
        self.events: list[tuple[float, dict[str, Any]]] = []
        self.cv = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            with self.cv:
                self.events.append((time.monotonic(), json.loads(line)))
                self.cv.notify_all()

    def wait(self, timeout: float, **match: Any) -> float:
        """The time the first event with these fields was read."""
        deadline = time.monotonic() + timeout
        with self.cv:
            while True:
                for t, ev in self.events:
                    if all(ev.get(k) == v for k, v in match.items()):
                        return t
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"no event {match} within {timeout} s")
                self.cv.wait(left)

    def pid(self, name: str) -> int:
        with self.cv:
            starts = [
                (ev["start"], ev["pid"])
                for _, ev in self.events
                if ev["event"] == "started" and ev["name"] == name
            ]
            return int(max(starts)[1])

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        self.p.wait(timeout=30)


def agents_wait(hosts: Any, d: Path, tls: bool, seconds: float) -> bool:
    z = zenoh_section(d, tls, "operator", "client")
    argv = [sys.executable, "-m", "agents.cli", "agents", "--graph", "lab3", "--json"]
    argv += ["--wait", str(seconds), "--expect", "4", "--timeout", str(seconds)]
    for k, v in z.items():
        if k == "tls":
            argv += [f"--set=zenoh.tls.{kk}={json.dumps(vv)}" for kk, vv in v.items()]
        else:
            argv += [f"--set=zenoh.{k}={json.dumps(v)}"]
    p = subprocess.run(
        hosts.wrap(LAPTOP, argv), capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    return p.returncode == 0


def one_launch(hosts: Any, d: Path, file: Path, tls: bool, kills: int) -> dict[str, Any]:
    """Start the three hosts at once; the time to converged, then ``kills`` restarts."""
    t0 = time.monotonic()
    ls = {
        i: Launcher(
            hosts.wrap(i, [sys.executable, "-m", "agents.cli", "launch", str(file), "--host", n])
        )
        for i, n in NAMES.items()
    }
    try:
        while not agents_wait(hosts, d, tls, 20.0):
            if time.monotonic() - t0 > 60:
                raise RuntimeError("the lab did not converge within 60 s")
        converged = time.monotonic() - t0
        restarts = []
        ws = ls[WORKSTATION]
        for k in range(kills):
            pid = ws.pid("beat")
            time.sleep(1.5)  # (a run longer than a fast crash would be: restarted at once)
            t_kill = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            t_ready = ws.wait(30, event="ready", name="beat", start=k + 2)
            restarts.append(t_ready - t_kill)
        if kills and not agents_wait(hosts, d, tls, 20.0):
            raise RuntimeError("the restarted agent did not catch up")
        return {"converged_s": converged, "restart_s": restarts}
    finally:
        for lp in ls.values():
            lp.stop()


def latency(hosts: Any, d: Path, file: Path, tls: bool, n: int) -> list[float]:
    """A write on the workstation -> its event on the laptop, through the router (ms)."""
    robot = Launcher(
        hosts.wrap(
            ROBOT, [sys.executable, "-m", "agents.cli", "launch", str(file), "--host", "robot"]
        )
    )
    ws = Launcher(
        hosts.wrap(
            WORKSTATION,
            [sys.executable, "-m", "agents.cli", "launch", str(file), "--host", "workstation"],
        )
    )
    try:
        robot.wait(30, event="all-ready")
        ws.wait(30, event="all-ready")
        reader = subprocess.Popen(
            hosts.wrap(
                LAPTOP,
                [
                    sys.executable,
                    str(HERE),
                    "--role",
                    "reader",
                    json.dumps(zenoh_section(d, tls, "reader", "client")),
                    str(n),
                ],
            ),
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        assert reader.stdout is not None
        json.loads(reader.stdout.readline())  # ready
        writer = subprocess.run(
            hosts.wrap(
                WORKSTATION,
                [
                    sys.executable,
                    str(HERE),
                    "--role",
                    "writer",
                    json.dumps(zenoh_section(d, tls, "writer", "peer")),
                    str(n),
                ],
            ),
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=300,
        )
        if writer.returncode != 0:
            raise RuntimeError(f"writer failed: {writer.stderr[-2000:]}")
        out = json.loads(reader.stdout.readline())
        reader.wait(timeout=30)
        return list(out["latencies_ms"])
    finally:
        ws.stop()
        robot.stop()


# --- child roles ------------------------------------------------------------------------------


def _replica(zenoh: dict[str, Any], agent: int) -> Any:
    from dsr import Graph
    from dsr.zenoh.session import ZenohSettings, open_session
    from dsr.zenoh.transport import ZenohTransport

    s = open_session(ZenohSettings.from_mapping(zenoh))
    g = Graph(agent, "lab3", transport=ZenohTransport(s, "lab3", presence=False))
    g.join(timeout=20)
    return s, g


def role_writer(zenoh: dict[str, Any], n: int) -> None:
    s, g = _replica(zenoh, WRITER)
    node = "latency_probe"
    for _ in range(200):  # (until the reader's replica holds the node)
        if g.has_node(node):
            break
        time.sleep(0.05)
    period = 1 / 200
    nxt = time.monotonic()
    for _ in range(n):
        g.set_attr(node, "stream_last_timestamp", time.monotonic_ns())
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))
    time.sleep(0.5)
    g.close()
    s.close()


def role_reader(zenoh: dict[str, Any], n: int) -> None:
    from dsr import EventKind

    s, g = _replica(zenoh, READER)
    g.insert_node("rgbd", "latency_probe")
    lat: list[float] = []
    done = threading.Event()

    def on(ev: Any) -> None:
        # only the probe's writes (the lab's heartbeat writes too), each with its own value
        if "stream_last_timestamp" not in ev.attrs:
            return
        v = ev.values[ev.attrs.index("stream_last_timestamp")].value
        lat.append((time.monotonic_ns() - int(v)) / 1e6)
        if len(lat) >= n:
            done.set()

    g.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
    emit({"event": "ready"})
    done.wait(n / 200 + 60)
    emit({"event": "result", "latencies_ms": lat})
    g.close()
    s.close()


def _row(
    figure: str, value: float, unit: str, goal: str = "", ok: bool | None = None
) -> dict[str, Any]:
    return {"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok}


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--launches", type=int, default=5)
    ap.add_argument("--kills", type=int, default=5)
    ap.add_argument("--writes", type=int, default=4000, help="writes per latency run (200/s)")
    ap.add_argument("--repeats", type=int, default=4, help="latency runs of each kind")
    ap.add_argument("--out", type=Path, help="the JSON file (default results/launch.json)")
    ap.add_argument("--role", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        role, z, n = args.role
        {"writer": role_writer, "reader": role_reader}[role](json.loads(z), int(n))
        return
    from agents.consistency.hosts import NetnsHosts, netns_available

    why = netns_available()
    if why:
        raise SystemExit(f"bench_launch: {why}")
    launches, kills, writes, repeats = (
        (1, 1, 200, 1) if args.quick else (args.launches, args.kills, args.writes, args.repeats)
    )
    rows: list[dict[str, Any]] = []
    kinds = {"plain": (False, True), "TLS": (True, True), "TLS, no audit": (True, False)}
    lat: dict[str, list[float]] = {k: [] for k in kinds}
    p50s: dict[str, list[float]] = {k: [] for k in kinds}
    with tempfile.TemporaryDirectory(prefix="cortex-bench-launch-") as tmp:
        kdirs = {k: Path(tmp) / k.replace(", ", "-").replace(" ", "-") for k in kinds}
        kfiles = {}
        for kind, d in kdirs.items():
            d.mkdir()
            kfiles[kind] = lab_file(d, *kinds[kind])
        hosts = NetnsHosts(2, router=True)
        try:
            for tls in (False, True):
                label = "TLS" if tls else "plain"
                conv, rest = [], []
                for k in range(launches):
                    r = one_launch(hosts, kdirs[label], kfiles[label], tls, kills)
                    conv.append(r["converged_s"])
                    rest += r["restart_s"]
                    took = ", ".join(f"{x:.2f}" for x in r["restart_s"])
                    print(
                        f"{label} launch {k + 1}/{launches}: converged in "
                        f"{r['converged_s']:.2f} s; restarts {took} s",
                        flush=True,
                    )
                rows += [
                    _row(f"launch on 3 hosts -> all alive, converged, p50 ({label})",
                         pct(conv, 50), "s"),
                    _row(f"launch on 3 hosts -> all alive, converged, max ({label})",
                         max(conv), "s", "<= 5", max(conv) <= 5),
                    _row(f"agent killed -> restarted and caught up, p50 ({label})",
                         pct(rest, 50), "s"),
                    _row(f"agent killed -> restarted and caught up, max ({label})",
                         max(rest), "s", "<= 2", max(rest) <= 2),
                ]  # fmt: skip
            # latency: plain, TLS and TLS without the routers' refusal log in turns (the
            # order reversed every other round), so that what else this machine does weighs
            # on all alike
            for rep in range(repeats):
                for label in list(kinds) if rep % 2 == 0 else list(kinds)[::-1]:
                    tls = kinds[label][0]
                    got = latency(hosts, kdirs[label], kfiles[label], tls, writes)
                    lat[label] += got
                    p50s[label].append(pct(got, 50))
                    print(
                        f"{label} latency {rep + 1}/{repeats}: p50 {pct(got, 50):.3f} ms, "
                        f"p99 {pct(got, 99):.3f} ms ({len(got)} of {writes})",
                        flush=True,
                    )
        finally:
            hosts.close()
    for label in kinds:
        got, n = lat[label], writes * repeats
        rows += [
            _row(f"write -> remote event via the router, p50 ({label})", pct(got, 50), "ms"),
            _row(f"write -> remote event via the router, p99 ({label})", pct(got, 99), "ms"),
            _row(f"writes received of {n} ({label})", len(got), "", f"{n}", len(got) == n),
        ]
    for label in ("TLS", "TLS, no audit"):
        ratio = pct(lat[label], 50) / pct(lat["plain"], 50)
        rows.append(
            _row(f"{label} latency / plain latency, p50", ratio, "x", "<= 1.2", ratio <= 1.2)
        )
    spread = ", ".join(f"{k} " + " ".join(f"{x:.2f}" for x in p50s[k]) for k in p50s)
    print(f"p50 of each latency run (ms): {spread}")
    report("launch", rows, args.out)


if __name__ == "__main__":
    main()
