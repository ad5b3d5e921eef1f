"""What a consistency run shows: a live view while it runs, then a table, JSON and plots."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["LiveView", "plot", "summary_rows", "table", "write_json"]


class LiveView:
    """Progress, ops/s, lag per replica and the current faults, redrawn as the run goes
    (rich on a terminal; one line every few seconds otherwise)."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._live: Any = None
        self._last_line = 0.0
        self._prev: tuple[float, int] | None = None
        self._rate = 0.0
        if enabled and sys.stdout.isatty():
            from rich.live import Live

            self._live = Live(refresh_per_second=4, transient=True)
            self._live.start()

    def __call__(self, ctl: Any, progress: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        written = sum(int(s.get("written", 0)) for s in ctl.last.values())
        if self._prev is None or now - self._prev[0] >= 1.0:
            if self._prev is not None:
                self._rate = (written - self._prev[1]) / (now - self._prev[0])
            self._prev = (now, written)
        active = [r.fault for r in ctl.records if r.start_ns and not r.end_ns and r.kind != "skew"]
        lags = {a: s.get("lag_ms", 0.0) for a, s in sorted(ctl.last.items())}
        if self._live is not None:
            self._live.update(self._render(progress, written, lags, active, ctl))
        elif now - self._last_line >= 5.0:
            self._last_line = now
            lag = " ".join(f"r{a}:{v:.0f}ms" for a, v in lags.items())
            print(
                f"[{progress:4.0%}] {written:,} writes, {self._rate:,.0f} ops/s, lag {lag}"
                f"{', fault: ' + '; '.join(active) if active else ''}",
                flush=True,
            )

    def _render(
        self, progress: float, written: int, lags: dict[int, float], active: list[str], ctl: Any
    ) -> Any:
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.table import Table

        t = Table(box=None, pad_edge=False)
        for col in ("replica", "state", "written", "lag ms", "RSS MB", "peers"):
            t.add_column(col, justify="right")
        for a, s in sorted(ctl.last.items()):
            p = ctl.procs.get(a)
            state = "stopped" if p and p.stopped else ("up" if p and p.alive else "down")
            t.add_row(
                str(a),
                state,
                f"{s.get('written', 0):,}",
                f"{lags.get(a, 0):,.0f}",
                f"{s.get('rss_mb', 0):.0f}",
                ",".join(map(str, s.get("peers", []))),
            )
        head = (
            f"{progress:4.0%}  {written:,} writes  {self._rate:,.0f} ops/s  "
            f"fault: {'; '.join(active) if active else '-'}"
        )
        return Group(head, ProgressBar(total=1.0, completed=progress, width=60), t)

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None


def summary_rows(result: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(figure, value, goal) of a run's JSON."""
    f = result["figures"]
    v = result["verdict"]
    lat, quiet = f["latency_ms"], f["quiet_latency_ms"]
    heals = f["heal_convergence_ms"]
    c = v["counts"]

    def ms(d: dict[str, Any], k: str) -> str:
        return f"{d[k]:,.2f}" if k in d else "-"

    rows = [
        ("verdict", "consistent" if result["consistent"] else "NOT CONSISTENT", "consistent"),
        ("acknowledged writes", f"{f['acknowledged_writes']:,}", ""),
        ("ops/s (all replicas)", f"{f['ops_per_s']:,.0f}", ""),
        ("stable / superseded", f"{c.get('stable', 0):,} / {c.get('superseded', 0):,}", ""),
        ("lost", f"{c.get('lost', 0):,}", "0"),
        ("indeterminate (killed before sending)", f"{c.get('indeterminate', 0):,}", ""),
        ("divergent replicas", f"{len(v['divergent'])}", "0"),
        ("divergent registers", f"{v['divergent_registers']:,}", "0"),
        ("dangling edges / RT violations", f"{f['dangling_or_tree_violations']}", "0"),
        (
            "settle after the end (ms)",
            "-" if f["settle_ms"] is None else f"{f['settle_ms']:,.0f}",
            "",
        ),
        ("write -> visible everywhere p50 / p99 (ms)", f"{ms(lat, 'p50')} / {ms(lat, 'p99')}", ""),
        (
            "  same, outside fault windows",
            f"{ms(quiet, 'p50')} / {ms(quiet, 'p99')}",
            "<= 1 / <= 10",
        ),
        ("heals: convergence max (ms)", f"{max(heals):,.0f}" if heals else "-", ""),
    ]
    sc = f.get("scenario")
    if sc:
        rows.append(
            (
                f"scenario {sc['name']}: until all finished (s)",
                "-" if sc["wall_s"] is None else f"{sc['wall_s']:.2f}",
                "",
            )
        )
        rows.append(
            (
                "  until all agreed (s)",
                "-" if sc["agreed_s"] is None else f"{sc['agreed_s']:.2f}",
                "",
            )
        )
        rows.append(("  replicas agreeing", f"{sc['agreement']:.0%}", "100%"))
    for r in f.get("restarts", []):
        new = r["new_writes_visible_ms"]
        rows.append(
            (
                f"kill -9 replica {r['replica']}: restart -> joined (ms)",
                "-" if r["restart_to_ready_ms"] is None else f"{r['restart_to_ready_ms']:,.0f}",
                "<= 1,000",
            )
        )
        rows.append(
            (
                "  its new writes visible everywhere p99 (ms)",
                f"{new['p99']:,.2f}" if "p99" in new else "-",
                "",
            )
        )
    for r in f.get("resync", []):
        rows.append(
            (
                f"resync after {r['fault']}: B per changed register",
                f"{r['bytes_per_changed_register']:,.0f} ({r['registers_changed']:,} changed)",
                f"<= {2 * r['delta_bytes_per_write']:,.0f}",
            )
        )
    if "broadcasts_lost" in f:
        lost = f"{f['broadcasts_lost']:,}"
        rows.append(("broadcasts lost on the way (found, repaired)", lost, ""))
    skipped = [x["fault"] for x in result["faults"] if x["skipped"]]
    if skipped:
        rows.append(("faults skipped (no namespaces)", "; ".join(skipped), ""))
    return rows


def table(result: dict[str, Any]) -> None:
    """Print the final table (rich when available)."""
    rows = summary_rows(result)
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        for name, value, goal in rows:
            print(f"{name:45} {value:>24} {goal}")
        return
    t = Table(title=f"consistency: {result['config']['replicas']} replicas on {result['hosts']}")
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("goal", justify="right")
    for r in rows:
        t.add_row(*r)
    Console().print(t)


def write_json(result: dict[str, Any], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, default=str) + "\n")


def plot(result: dict[str, Any], out: Path) -> list[Path]:
    """PNG plots next to ``out``: lag and convergence on a timeline with the faults shaded,
    the latency CDF, RSS per replica, bytes on the wire per second. [] without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        return []
    t0 = result["t0_ns"]
    by: dict[int, list[dict[str, Any]]] = {}
    for row in result["timeline"]:
        by.setdefault(row["agent"], []).append(row)
    paths = []

    def shade(ax: Any) -> None:
        for f in result["faults"]:
            if f["start_ns"] and f["kind"] != "skew":
                end = f["end_ns"] or f["start_ns"]
                ax.axvspan((f["start_ns"] - t0) / 1e9, (end - t0) / 1e9, alpha=0.15, color="red")
        for h in result["verdict"]["heals"]:
            x = (h["t_ns"] - t0) / 1e9
            ax.plot([x, x + h["converged_ms"] / 1e3], [0, 0], color="green", lw=4)

    def save(fig: Any, name: str) -> None:
        p = out.with_name(f"{out.stem}_{name}.png")
        fig.tight_layout()
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for a, rows in sorted(by.items()):
        ax.plot([(r["t"] - t0) / 1e9 for r in rows], [r["lag_ms"] for r in rows], label=f"r{a}")
    shade(ax)
    ax.set(
        xlabel="s",
        ylabel="lag (ms)",
        title="lag per replica; faults shaded, convergence after each heal in green",
    )
    ax.legend(loc="upper right", fontsize=8)
    save(fig, "lag")

    xs = np.sort(np.asarray(result["verdict"]["extra"].get("latencies_ms", []), dtype=float))
    if xs.size:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(np.maximum(xs, 1e-3), np.arange(1, xs.size + 1) / xs.size)
        ax.set_xscale("log")
        ax.set(
            xlabel="write -> visible at every replica (ms)",
            ylabel="fraction",
            title="write-to-visible latency, CDF",
        )
        save(fig, "latency_cdf")

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for a, rows in sorted(by.items()):
        ax.plot([(r["t"] - t0) / 1e9 for r in rows], [r["rss_mb"] for r in rows], label=f"r{a}")
    shade(ax)
    ax.set(xlabel="s", ylabel="RSS (MB)", title="resident memory per replica")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "rss")

    fig, ax = plt.subplots(figsize=(9, 3.5))
    for a, rows in sorted(by.items()):
        ts = np.asarray([(r["t"] - t0) / 1e9 for r in rows])
        bs = np.asarray([r["bytes_out"] for r in rows], dtype=float)
        if ts.size > 1:
            ax.plot(
                ts[1:],
                np.maximum(np.diff(bs) / np.maximum(np.diff(ts), 1e-3), 0) / 1e3,
                label=f"r{a}",
            )
    shade(ax)
    ax.set(xlabel="s", ylabel="kB/s sent", title="bytes each replica put on the wire per second")
    ax.legend(loc="upper left", fontsize=8)
    save(fig, "wire")
    return paths
