"""One runner for the experiments: trials with progress, JSONL, a summary, a table, plots and
the exit status.

An experiment is a set of named cells (a scene type, a trajectory kind, a view and cost),
each a function of a seed that runs one trial. The runner runs every cell on every seed with a
progress line on stderr, writes each cell's trials as JSONL (one row per trial, with the
parameters and the library versions), summarises, writes ``summary.json``, prints the table
and the plots' paths, and returns 0 only if every threshold passed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from agents.experiments.report import (
    Progress,
    print_table,
    versions,
    write_jsonl,
    write_summary,
)

__all__ = ["Experiment", "Trial", "run_experiment"]


class Trial(Protocol):
    def to_json(self) -> dict[str, Any]: ...


Trials = dict[str, list[Any]]


@dataclass
class Experiment:
    """What :func:`run_experiment` needs to know of one experiment.

    ``cells``: name -> trial(seed). ``files``: cell name -> the JSONL file its trials go to
    (cells may share one; default ``<cell>.jsonl``). ``summarize``: the trials of every cell
    -> the table's rows (row name -> summary with a ``pass`` mapping). ``document``: the
    rows -> what ``summary.json`` holds besides the versions. ``row``: fields every JSONL
    row gets besides the trial's own and the versions. ``keys``: the table's columns (those
    no row has are left out). ``plots``: trials and output folder -> the plot files.
    ``notes``: the rows -> lines printed after the table.
    """

    name: str
    title: str
    cells: Mapping[str, Callable[[int], Any]]
    seeds: Sequence[int]
    summarize: Callable[[Trials], dict[str, dict[str, Any]]]
    keys: Sequence[str]
    document: Callable[[dict[str, dict[str, Any]]], dict[str, Any]] = lambda rows: {"cells": rows}
    files: Callable[[str], str] = lambda cell: f"{cell}.jsonl"
    row: Mapping[str, Any] = field(default_factory=dict)
    plots: Callable[[Trials, Path], Sequence[Path]] | None = None
    notes: Callable[[dict[str, dict[str, Any]]], Sequence[str]] = lambda rows: ()


def run_experiment(ex: Experiment, out: Path, *, plots: bool = True) -> int:
    """Run ``ex`` into ``out``; 0 if every row of the summary passed, 1 otherwise."""
    out.mkdir(parents=True, exist_ok=True)
    env = versions()
    trials: Trials = {}
    total = len(ex.cells) * len(ex.seeds)
    progress = Progress(total)
    done = 0
    t0 = time.perf_counter()
    for cell, run in ex.cells.items():
        batch = []
        for seed in ex.seeds:
            batch.append(run(seed))
            done += 1
            progress.step(done, f"{cell} seed {seed}")
        trials[cell] = batch
    progress.end(f"{total} trials in {time.perf_counter() - t0:.1f} s")
    by_file: dict[str, list[dict[str, Any]]] = {}
    for cell, batch in trials.items():
        by_file.setdefault(ex.files(cell), []).extend(
            {**t.to_json(), **ex.row, "versions": env} for t in batch
        )
    for name, rows in by_file.items():
        write_jsonl(out / name, rows)
    summary = ex.summarize(trials)
    write_summary(out / "summary.json", {**ex.document(summary), "versions": env})
    keys = [k for k in ex.keys if any(s.get(k) is not None for s in summary.values())]
    print_table(ex.title, summary, keys)
    for line in ex.notes(summary):
        print(line)
    if plots and ex.plots is not None:
        for path in ex.plots(trials, out):
            print(f"plot: {path}")
    print(f"results: {out}")
    return 0 if all(all(s["pass"].values()) for s in summary.values()) else 1
