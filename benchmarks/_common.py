"""Shared helpers of the benchmark scripts: result tables and JSON output."""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def bench_args(doc: str | None) -> argparse.ArgumentParser:
    """The options every benchmark script takes: ``--quick`` (a smoke run) and ``--out``."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--out", type=Path, help="JSON output path")
    return ap


def rss_mb() -> float:
    """Current resident set size in MB (Linux /proc)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 1e6


def environment() -> dict[str, Any]:
    versions: dict[str, str | None] = {}
    for pkg in ("msgpack", "numpy", "eclipse-zenoh"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "packages": versions,
        "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def report(name: str, rows: list[dict[str, Any]], out: Path | None = None) -> Path:
    """Print a table of ``rows`` (figure, value, unit, goal, ok) and write them as JSON."""
    width = max(len(r["figure"]) for r in rows)
    print(f"\n{name}")
    print(f"{'figure'.ljust(width)}  {'value':>14}  {'goal':>14}  ok")
    for r in rows:
        v = r["value"]
        vs = f"{v:,.2f}" if isinstance(v, float) else (f"{v:,}" if isinstance(v, int) else str(v))
        ok = {True: "yes", False: "NO", None: "-"}[r.get("ok")]
        print(f"{r['figure'].ljust(width)}  {vs:>14} {r['unit']:<5} {r.get('goal', ''):>9}  {ok}")
    path = out or RESULTS / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        json.dumps({"benchmark": name, "environment": environment(), "figures": rows}, indent=2)
        + "\n"
    )
    print(f"written {path}")
    return path


class Child:
    """A benchmark script run as a child process in one of its roles, speaking JSON lines."""

    def __init__(
        self, script: str, *args: str, prefix: Sequence[str] = (), told: bool = False
    ) -> None:
        """``prefix``: what runs it (``ip netns exec HOST``); ``told``: it reads lines that
        :meth:`tell` writes (else its stdin is empty)."""
        self.p = subprocess.Popen(
            [*prefix, sys.executable, script, "--role", *args],
            stdout=subprocess.PIPE,
            text=True,
            stdin=subprocess.PIPE if told else subprocess.DEVNULL,
        )

    def tell(self, line: str) -> None:
        """One line to the child's stdin (a child made with ``told``)."""
        stdin = self.p.stdin
        assert stdin is not None, "a child made without told=True reads nothing"
        stdin.write(line + "\n")
        stdin.flush()

    def read(self, timeout: float = 60) -> dict[str, Any]:
        """The child's next JSON line (RuntimeError if it says nothing within ``timeout``)."""
        stdout = self.p.stdout
        assert stdout is not None
        out: list[str] = []
        t = threading.Thread(target=lambda: out.append(stdout.readline()), daemon=True)
        t.start()
        t.join(timeout)
        if not out or not out[0]:
            raise RuntimeError(f"child {self.p.args!r} said nothing in {timeout} s")
        return dict(json.loads(out[0]))

    def stop(self) -> None:
        stop_process(self.p, 5.0)


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stop_process(p: subprocess.Popen[Any], timeout: float) -> None:
    """SIGTERM to ``p`` if it still runs, SIGKILL after ``timeout`` s; waits for its end."""
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=timeout)


def emit(obj: dict[str, Any]) -> None:
    """One JSON line to the parent process (a child role's output)."""
    print(json.dumps(obj), flush=True)
