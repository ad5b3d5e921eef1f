"""Robustness sweeps: an experiment's thresholds over a grid of its parameters.

``--sweep PARAM=a:b:n`` (``n`` values from ``a`` to ``b``) or ``--sweep PARAM=v1,v2,...``
names one axis of the grid, up to two axes; ``PARAM`` is any option of the experiment's
command line (``--pos-sigma`` is ``pos_sigma``). Each grid point runs the experiment with
those values, on the same seeds, and is summarised with the experiment's own thresholds: a
point *holds* when every threshold of every row passes. The output is ``sweep.json`` (the
axes, every point's rows and verdict, the envelope) and a heat map PNG of the experiment's
headline figure with the failing points marked; the envelope printed is, for each axis, the
values at which every point of the other axis holds, and the points that fail.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.experiments.report import Progress, versions

__all__ = ["Axis", "SweepError", "parse_axis", "run_sweep"]

MAX_AXES = 2
MAX_POINTS = 400


class SweepError(ValueError):
    """A sweep specification that cannot be run (it says what is wrong)."""


@dataclass(frozen=True)
class Axis:
    param: str
    values: tuple[Any, ...]


def _number(text: str, kind: type) -> Any:
    try:
        return kind(text)
    except ValueError:
        raise SweepError(f"{text!r} is not a {kind.__name__}") from None


def parse_axis(spec: str, options: dict[str, argparse.Action]) -> Axis:
    """``PARAM=a:b:n`` or ``PARAM=v1,v2,...`` for one of ``options`` (dest -> action)."""
    param, eq, rest = spec.partition("=")
    param = param.strip().lstrip("-").replace("-", "_")
    if not eq or not rest.strip():
        raise SweepError(f"--sweep {spec!r}: write PARAM=a:b:n or PARAM=v1,v2,...")
    action = options.get(param)
    if action is None:
        known = ", ".join(sorted(options))
        raise SweepError(f"--sweep {spec!r}: no parameter {param!r}; this experiment has {known}")
    kind = action.type if isinstance(action.type, type) else str
    if action.choices is not None:
        kind = str
    if ":" in rest:
        if kind not in (int, float):
            raise SweepError(f"--sweep {param}: a range a:b:n needs a number, not {kind.__name__}")
        parts = rest.split(":")
        if len(parts) != 3:
            raise SweepError(f"--sweep {spec!r}: a range is a:b:n")
        a, b = _number(parts[0], float), _number(parts[1], float)
        n = _number(parts[2], int)
        if n < 1 or (n == 1 and a != b):
            raise SweepError(f"--sweep {spec!r}: n must be >= 2 (or 1 with a == b)")
        raw = [a + (b - a) * k / (n - 1) for k in range(n)] if n > 1 else [a]
        values: list[Any] = [round(v, 6) for v in raw]
        if kind is int:
            if any(v != int(v) for v in values):
                raise SweepError(f"--sweep {spec!r}: {param} takes whole numbers")
            values = [int(v) for v in values]
    else:
        values = [
            _number(v.strip(), kind) if kind is not str else v.strip() for v in rest.split(",")
        ]
    if action.choices is not None:
        bad = [v for v in values if v not in action.choices]
        if bad:
            raise SweepError(f"--sweep {param}: {bad} not in {list(action.choices)}")
    if len(set(values)) != len(values):
        raise SweepError(f"--sweep {spec!r}: a value appears twice")
    return Axis(param, tuple(values))


def _envelope(axes: Sequence[Axis], holds: dict[tuple[Any, ...], bool]) -> dict[str, Any]:
    """For each axis, the values at which every point (over the other axis) holds."""
    out: dict[str, Any] = {}
    for i, ax in enumerate(axes):
        out[ax.param] = [v for v in ax.values if all(ok for p, ok in holds.items() if p[i] == v)]
    out["failing"] = [
        dict(zip([a.param for a in axes], p, strict=True)) for p, ok in holds.items() if not ok
    ]
    return out


def run_sweep(
    build: Callable[[argparse.Namespace], Any],
    args: argparse.Namespace,
    axes: Sequence[Axis],
    headline: tuple[str, str, str],
    out: Path,
    *,
    plots: bool = True,
) -> int:
    """Run the experiment ``build(args)`` makes at every point of the grid of ``axes``;
    ``headline``: (summary key, its label, "min" or "max": which row is the worst) coloured in
    the heat map. Returns 0 when every point holds."""
    if not axes or len(axes) > MAX_AXES:
        raise SweepError(f"a sweep has 1 or {MAX_AXES} axes, not {len(axes)}")
    if len({a.param for a in axes}) != len(axes):
        raise SweepError("a parameter is swept twice")
    grid = list(itertools.product(*(a.values for a in axes)))
    if len(grid) > MAX_POINTS:
        raise SweepError(f"{len(grid)} points: at most {MAX_POINTS}")
    points = []
    experiments = []
    for point in grid:  # build all first: a bad value fails before any trial runs
        ns = argparse.Namespace(
            **{**vars(args), **dict(zip([a.param for a in axes], point, strict=True))}
        )
        try:
            experiments.append(build(ns))
        except SystemExit as exc:
            raise SweepError(f"at {_label(axes, point)}: {exc}") from None
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    key, label, worst = headline
    pick = min if worst == "min" else max
    progress = Progress(sum(len(ex.cells) * len(ex.seeds) for ex in experiments))
    done = 0
    for k, (point, ex) in enumerate(zip(grid, experiments, strict=True)):
        trials: dict[str, list[Any]] = {}
        for cell, run in ex.cells.items():
            trials[cell] = []
            for seed in ex.seeds:
                trials[cell].append(run(seed))
                done += 1
                where = f"point {k + 1}/{len(grid)} {_label(axes, point)}"
                progress.step(done, f"{where} {cell} seed {seed}")
        rows = ex.summarize(trials)
        holds = all(all(s["pass"].values()) for s in rows.values())
        values = [s.get(key) for s in rows.values() if isinstance(s.get(key), (int, float))]
        points.append(
            {
                "params": dict(zip([a.param for a in axes], point, strict=True)),
                "rows": rows,
                "holds": holds,
                "failed": sorted(
                    {c for s in rows.values() for c, ok in s["pass"].items() if not ok}
                ),
                "headline": pick(values) if values else None,
            }
        )
    elapsed = time.perf_counter() - t0
    progress.end(f"{len(grid)} points in {elapsed:.1f} s")
    holds_by = {tuple(p["params"].values()): bool(p["holds"]) for p in points}
    envelope = _envelope(axes, holds_by)
    doc = {
        "experiment": experiments[0].name,
        "title": experiments[0].title,
        "axes": {a.param: list(a.values) for a in axes},
        "seeds": list(experiments[0].seeds),
        "headline": key,
        "points": points,
        "envelope": envelope,
        "versions": versions(),
    }
    (out / "sweep.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    _print(axes, points, envelope, label)
    if plots:
        print(f"plot: {heat_map(axes, points, label, experiments[0].title, out)}")
    print(f"results: {out}")
    return 0 if all(p["holds"] for p in points) else 1


def _label(axes: Sequence[Axis], point: Sequence[Any]) -> str:
    return " ".join(f"{a.param}={v}" for a, v in zip(axes, point, strict=True))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return "-" if v is None else str(v)


def _print(
    axes: Sequence[Axis], points: list[dict[str, Any]], env: dict[str, Any], label: str
) -> None:
    print(
        f"\nsweep of {', '.join(a.param for a in axes)}: {label} (worst row); x = a threshold fails"
    )
    by = {tuple(p["params"].values()): p for p in points}
    if len(axes) == 1:
        for v in axes[0].values:
            p = by[(v,)]
            mark = "ok" if p["holds"] else "x  " + ", ".join(p["failed"])
            print(f"  {axes[0].param}={_fmt(v):<8} {_fmt(p['headline']):>8}  {mark}")
    else:
        a, b = axes
        head = f"{a.param} \\ {b.param}"
        print(f"  {head:<22}" + "".join(f"{_fmt(v):>10}" for v in b.values))
        for va in a.values:
            cells = []
            for vb in b.values:
                p = by[(va, vb)]
                cells.append(f"{_fmt(p['headline']) + ('' if p['holds'] else ' x'):>10}")
            print(f"  {_fmt(va):<22}" + "".join(cells))
    for ax in axes:
        held = env[ax.param]
        print(f"every threshold holds for {ax.param} in {held if held else 'none of the values'}")
    for f in {tuple(sorted(set(p["failed"]))) for p in points if not p["holds"]}:
        print(f"  failing: {', '.join(f)}")


def heat_map(
    axes: Sequence[Axis], points: list[dict[str, Any]], label: str, title: str, out: Path
) -> Path:
    """The headline figure over the grid, failing points hatched and marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Rectangle

    by = {tuple(p["params"].values()): p for p in points}
    rows = axes[0].values
    cols = axes[1].values if len(axes) == 2 else ("",)
    z = np.full((len(rows), len(cols)), math.nan)
    for i, va in enumerate(rows):
        for j, vb in enumerate(cols):
            p = by[(va,) if len(axes) == 1 else (va, vb)]
            if p["headline"] is not None:
                z[i, j] = p["headline"]
    fig, ax = plt.subplots(figsize=(1.2 * len(cols) + 3.5, 0.55 * len(rows) + 2.2))
    finite = z[np.isfinite(z)]
    fractions = finite.size > 0 and float(finite.min()) >= 0.0 and float(finite.max()) <= 1.0
    lo, hi = (0.0, 1.0) if fractions else (None, None)
    im = ax.imshow(z, cmap="viridis", aspect="auto", origin="lower", vmin=lo, vmax=hi)
    fig.colorbar(im, ax=ax, label=label)
    for i, va in enumerate(rows):
        for j, vb in enumerate(cols):
            p = by[(va,) if len(axes) == 1 else (va, vb)]
            text = _fmt(p["headline"]) + ("" if p["holds"] else "\nx")
            ax.text(
                j,
                i,
                text,
                ha="center",
                va="center",
                fontsize=8,
                color="black" if p["holds"] else "red",
                fontweight="bold",
            )
            if not p["holds"]:
                ax.add_patch(
                    Rectangle(
                        (j - 0.5, i - 0.5),
                        1,
                        1,
                        fill=False,
                        hatch="//",
                        edgecolor="red",
                        linewidth=0,
                    )
                )
    ax.set_yticks(range(len(rows)), [_fmt(v) for v in rows])
    ax.set_ylabel(axes[0].param)
    if len(axes) == 2:
        ax.set_xticks(range(len(cols)), [_fmt(v) for v in cols])
        ax.set_xlabel(axes[1].param)
    else:
        ax.set_xticks([])
    ax.set_title(f"{title}\nx: a threshold fails", fontsize=9)
    path = out / f"sweep_{'_'.join(a.param for a in axes)}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
