"""What logging each refusal costs a router: ``cortex router --access-from`` with its audit on
(the default) and off (``--no-audit``), in turns, on loopback with TLS.

    python benchmarks/bench_audit.py              # 1,000 writes/s for 10 s, 3 runs of each
    python benchmarks/bench_audit.py --quick      # 1 run of each, 3 s

A writer replica sets an attribute ``--rate`` times a second; a reader replica (another
session, same process, same clock) takes each change event. Figures per setting: the router
process's CPU (``/proc/PID/stat``) per 1,000 writes, write -> event latency p50 / p99, and the
refusal lines the router logged (none: nothing is refused). Then, audit on, the writer's
certificate puts ``--forged`` messages on the reader's key as fast as it can: the refusal
lines that produces (one, and a count every 10 s after it) and the router's CPU per 1,000.

Writes benchmarks/results/audit.json.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks._common import bench_args, cpu_s, report, stop_process

ROOT = Path(__file__).resolve().parents[1]
WRITER, READER = 2**31 + 21, 2**31 + 22


def _lab(d: Path, port: int) -> Path:
    from agents import certs

    certs.init_ca(d / "tls")
    certs.issue(d / "tls", "robot", ips=["127.0.0.1"])
    for name in ("writer", "reader"):
        certs.issue(d / "tls", name)
    file = d / "lab.toml"
    file.write_text(
        f"""graph = "audit"
[tls]
dir = "tls"
writers = {{ writer = {WRITER}, reader = {READER} }}
[hosts.robot]
router = {{ listen = ["tls/127.0.0.1:{port}"] }}
[[agents]]
host = "robot"
kind = "idle"
id = 2
name = "arm"
"""
    )
    return file


class Router:
    def __init__(self, file: Path, audit: bool) -> None:
        from agents.launch import load_launch
        from agents.launch.plan import router_argv

        argv = router_argv(load_launch(file, files=False), "robot") + (
            [] if audit else ["--no-audit"]
        )
        self.proc = subprocess.Popen(
            argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        assert self.proc.stdout is not None
        if '"ready"' not in self.proc.stdout.readline():
            self.stop()
            raise RuntimeError(f"cortex router did not start: {self.lines}")

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)

    def cpu_s(self) -> float:
        return cpu_s(self.proc.pid)

    def refusals(self) -> int:
        return sum("access refused" in x for x in self.lines)

    def stop(self) -> None:
        stop_process(self.proc, 10.0)
        self._t.join(timeout=5)


def _session(d: Path, name: str, port: int) -> Any:
    from dsr.zenoh.session import TlsFiles, ZenohSettings, open_session

    t = d / "tls"
    return open_session(
        ZenohSettings(
            mode="client",
            connect=(f"tls/127.0.0.1:{port}",),
            rendezvous=None,
            tls=TlsFiles(str(t / "ca.crt"), str(t / f"{name}.crt"), str(t / f"{name}.key")),
        )
    )


def one_run(
    d: Path, file: Path, audit: bool, rate: int, seconds: float, forged: int
) -> dict[str, Any]:
    from dsr import EventKind, Graph
    from dsr.zenoh.transport import ZenohTransport

    port = _free_port()
    file.write_text(file.read_text().replace(_port_of(file), str(port)))
    router = Router(file, audit)
    opened: list[Any] = []  # (closed last first, the router after them, whatever happens)
    try:
        s_w, s_r, s_f = (_session(d, name, port) for name in ("writer", "reader", "writer"))
        opened += [s_w, s_r, s_f]  # (s_f forges: not the writer replica's, which sees its puts)
        w = Graph(WRITER, "audit", transport=ZenohTransport(s_w, "audit"))
        opened.append(w)
        w.insert_node("rgbd", "probe")
        r = Graph(READER, "audit", transport=ZenohTransport(s_r, "audit", presence=False))
        opened.append(r)
        r.join(timeout=20)
        n = int(rate * seconds)
        lat: list[float] = []
        done = threading.Event()

        def on(ev: Any) -> None:
            if "stream_last_timestamp" in ev.attrs:
                sent = int(ev.values[ev.attrs.index("stream_last_timestamp")].value)
                lat.append((time.monotonic_ns() - sent) / 1e6)
                if len(lat) >= n:
                    done.set()

        r.subscribe(on, {EventKind.UPDATE_NODE_ATTR})
        time.sleep(0.5)  # (the reader's subscription reaches the router)
        cpu0 = router.cpu_s()
        nxt = time.monotonic()
        for _ in range(n):
            w.set_attr("probe", "stream_last_timestamp", time.monotonic_ns())
            nxt += 1 / rate
            time.sleep(max(0.0, nxt - time.monotonic()))
        done.wait(10)
        cpu = router.cpu_s() - cpu0
        out: dict[str, Any] = {
            "cpu_per_1000_ms": cpu * 1e6 / n,
            "p50": float(np.percentile(lat, 50)) if lat else float("nan"),
            "p99": float(np.percentile(lat, 99)) if lat else float("nan"),
            "received": len(lat),
            "sent": n,
            "refusals": router.refusals(),
        }
        if audit and forged:
            cpu0 = router.cpu_s()
            for _ in range(forged):
                s_f.put(f"cortex/audit/all/{READER}", b"\x00forged")
            time.sleep(1.0)
            out["forged_cpu_per_1000_ms"] = (router.cpu_s() - cpu0) * 1e6 / forged
            out["forged_lines"] = router.refusals() - out["refusals"]
        return out
    finally:
        for x in reversed(opened):
            x.close()
        router.stop()


def _free_port() -> int:
    from dsr.zenoh.testing import free_port

    return free_port()


def _port_of(file: Path) -> str:
    text = file.read_text()
    return text.split("tls/127.0.0.1:")[1].split('"')[0]


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--rate", type=int, default=1000, help="writes per second")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each setting")
    ap.add_argument("--forged", type=int, default=20000, help="forged puts (audit on)")
    args = ap.parse_args()
    seconds, repeats = (3.0, 1) if args.quick else (args.seconds, args.repeats)
    runs: dict[bool, list[dict[str, Any]]] = {True: [], False: []}
    with tempfile.TemporaryDirectory(prefix="cortex-bench-audit-") as tmp:
        d = Path(tmp)
        file = _lab(d, _free_port())
        for rep in range(repeats):
            for audit in (True, False) if rep % 2 == 0 else (False, True):
                got = one_run(d, file, audit, args.rate, seconds, args.forged)
                runs[audit].append(got)
                print(f"audit {'on ' if audit else 'off'} run {rep + 1}/{repeats}: " + ", ".join(
                    f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                    for k, v in got.items()), flush=True)  # fmt: skip
    rows: list[dict[str, Any]] = []
    for audit in (True, False):
        label = "audit on" if audit else "audit off"
        rs = runs[audit]
        med = {k: float(np.median([x[k] for x in rs])) for k in ("cpu_per_1000_ms", "p50", "p99")}
        rows += [
            _row(f"router CPU per 1,000 writes ({label})", med["cpu_per_1000_ms"], "ms"),
            _row(f"write -> event via the router, p50 ({label})", med["p50"], "ms"),
            _row(f"write -> event via the router, p99 ({label})", med["p99"], "ms"),
            _row(f"refusal lines while nothing is refused ({label})",
                 sum(x["refusals"] for x in rs), "", "0", sum(x["refusals"] for x in rs) == 0),
        ]  # fmt: skip
    forged = runs[True]
    rows += [
        _row(f"router CPU per 1,000 forged puts ({args.forged} at once)",
             float(np.median([x["forged_cpu_per_1000_ms"] for x in forged])), "ms"),
        _row(f"refusal lines for {args.forged} forged puts (1: repeats are counted)",
             max(x["forged_lines"] for x in forged), "", "1",
             all(x["forged_lines"] == 1 for x in forged)),
    ]  # fmt: skip
    report("audit", rows, args.out)


def _row(
    figure: str, value: float, unit: str, goal: str = "", ok: bool | None = None
) -> dict[str, Any]:
    return {"figure": figure, "value": value, "unit": unit, "goal": goal, "ok": ok}


if __name__ == "__main__":
    main()
