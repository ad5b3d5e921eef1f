"""``cortex experiment NAME``: run an experiment, write JSONL, a summary and PNG plots."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    ex = sub.add_parser("experiment", help="run one of the paper's experiments headless")
    exsub = ex.add_subparsers(dest="experiment", required=True)
    from sim.experiments.params import KINDS, SCENES, GraspParams, PerceptionParams

    per = exsub.add_parser("perception", help="E1: settle perceived cubes into a feasible scene")
    per.add_argument("--scene", choices=[*SCENES, "all"], default="all")
    per.add_argument("--seeds", type=int, default=10, help="trials per scene type")
    per.add_argument("--first-seed", type=int, default=0)
    per.add_argument("--out", type=Path, default=Path("out/perception"))
    per.add_argument("--no-plots", action="store_true")
    per.add_argument("--noise", choices=["image", "parametric"], default="image",
                     help="rendered frames + tag estimator, or the pose-level noise model (b)")
    for f in fields(PerceptionParams):
        if isinstance(f.default, float):
            per.add_argument(f"--{f.name.replace('_', '-')}", type=float, default=f.default,
                             help=f"(default {f.default})")
    per.set_defaults(func=run_perception)

    gr = exsub.add_parser("grasp", help="G: grasp detection by fingertip spheres")
    gr.add_argument("--kind", choices=[*KINDS, "all"], default="all")
    gr.add_argument("--trials", type=int, default=20, help="trials per trajectory kind")
    gr.add_argument("--first-seed", type=int, default=0)
    gr.add_argument("--out", type=Path, default=Path("out/grasp"))
    gr.add_argument("--no-plots", action="store_true")
    for f in fields(GraspParams):
        kind = type(f.default)
        if kind in (int, float):
            gr.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default,
                            help=f"(default {f.default})")
    gr.set_defaults(func=run_grasp)

    ca = exsub.add_parser("calibration", help="E2: recover a corrupted hand-eye transform")
    ca.add_argument("--trials", type=int, default=10, help="trials per cell (seeds from 0)")
    ca.add_argument("--first-seed", type=int, default=0)
    ca.add_argument("--views", choices=["top", "four", "both"], default="both")
    ca.add_argument("--cost", choices=["paper", "translation", "both"], default="paper")
    ca.add_argument("--resolution", choices=["640x480", "1280x720"], default="640x480")
    ca.add_argument("--maxfev", type=int, default=1000)
    ca.add_argument("--corruption", choices=["C0", "C1", "C2"], default="C1")
    ca.add_argument("--noise", choices=["image", "parametric"], default="image")
    ca.add_argument("--n-cubes", type=int, default=4)
    ca.add_argument("--heldout-layouts", type=int, default=1)
    ca.add_argument("--control", choices=["none", "unsystematic", "coordinated"],
                    default="none", help="scene-change controls of the paper's Fig. 4")
    ca.add_argument("--out", type=Path, default=Path("out/calibration"))
    ca.add_argument("--no-plots", action="store_true")
    ca.set_defaults(func=run_calibration)

    oc = exsub.add_parser("occlusion", help="E3: cups and balls, and the push over the edge")
    oc.add_argument("--trials", type=int, default=10)
    oc.add_argument("--first-seed", type=int, default=0)
    oc.add_argument("--speed", type=float, default=150.0, help="box speed, mm/s")
    oc.add_argument("--sigma", type=float, default=2.0, help="perception noise, mm")
    oc.add_argument("--box", choices=["box", "cup"], default="box")
    oc.add_argument("--swaps", type=int, default=1)
    oc.add_argument("--push-past", type=float, default=120.0)
    oc.add_argument("--noise", choices=["image", "parametric"], default="image",
                    help="rendered frames + tag estimator, or the truth with --sigma noise")
    oc.add_argument("--ending", choices=["push", "lift"], default="push",
                    help="push box A over the table edge, or lift it: the cube reappears")
    oc.add_argument("--control", action="store_true",
                    help="also run the control: the cube secretly removed")
    oc.add_argument("--out", type=Path, default=Path("out/occlusion"))
    oc.add_argument("--no-plots", action="store_true")
    oc.set_defaults(func=run_occlusion)


def run_perception(args: argparse.Namespace) -> int:
    from sim.experiments.perception import SCENES, PerceptionParams, run_trial, summarize
    from sim.experiments.report import print_table, versions, write_jsonl, write_summary

    if args.seeds < 1:
        raise SystemExit("cortex experiment perception: --seeds must be >= 1")
    kw = {f.name: getattr(args, f.name) for f in fields(PerceptionParams)
          if hasattr(args, f.name)}
    try:
        params = PerceptionParams(**kw)
    except ValueError as exc:
        raise SystemExit(f"cortex experiment perception: {exc}") from None
    scenes = list(SCENES) if args.scene == "all" else [args.scene]
    args.out.mkdir(parents=True, exist_ok=True)
    env = versions()
    cells: dict[str, dict[str, Any]] = {}
    trials_by_scene = {}
    t0 = time.perf_counter()
    total = len(scenes) * args.seeds
    done = 0
    for scene in scenes:
        trials = []
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            trials.append(run_trial(scene, seed, params))
            done += 1
            print(f"\r[{done}/{total}] {scene} seed {seed}", end="", file=sys.stderr,
                  flush=True)
        trials_by_scene[scene] = trials
        write_jsonl(args.out / f"{scene}.jsonl",
                    [{**t.to_json(), "params": kw, "versions": env} for t in trials])
        cells[scene] = summarize(trials)
    print(f"\r{total} trials in {time.perf_counter() - t0:.1f} s" + " " * 20, file=sys.stderr)
    write_summary(args.out / "summary.json", {"params": kw, "versions": env, "cells": cells})
    print_table("E1 perception (settling)", cells,
                ["settled_fraction", "dz_after_median_mm", "tilt_after_median_deg",
                 "lateral_after_p95_mm", "max_penetration_mm", "settle_max_s", "explosions"])
    if not args.no_plots:
        from sim.experiments.plots import perception_plots

        for path in perception_plots(trials_by_scene, args.out):
            print(f"plot: {path}")
    print(f"results: {args.out}")
    print(json.dumps({s: all(c["pass"].values()) for s, c in cells.items()}))
    return 0 if all(all(c["pass"].values()) for c in cells.values()) else 1


def run_grasp(args: argparse.Namespace) -> int:
    from sim.experiments.grasp import KINDS, GraspParams, run_trial, summarize
    from sim.experiments.report import print_table, versions, write_jsonl, write_summary

    if args.trials < 1:
        raise SystemExit("cortex experiment grasp: --trials must be >= 1")
    kw = {f.name: getattr(args, f.name) for f in fields(GraspParams) if hasattr(args, f.name)}
    try:
        params = GraspParams(**kw)
    except ValueError as exc:
        raise SystemExit(f"cortex experiment grasp: {exc}") from None
    kinds = list(KINDS) if args.kind == "all" else [args.kind]
    args.out.mkdir(parents=True, exist_ok=True)
    env = versions()
    trials: list[Any] = []
    total = len(kinds) * args.trials
    t0 = time.perf_counter()
    for kind in kinds:
        batch = []
        for seed in range(args.first_seed, args.first_seed + args.trials):
            batch.append(run_trial(kind, seed, params))
            print(f"\r[{len(trials) + len(batch)}/{total}] {kind} seed {seed}", end="",
                  file=sys.stderr, flush=True)
        write_jsonl(args.out / f"{kind}.jsonl",
                    [{**t.to_json(), "params": kw, "versions": env} for t in batch])
        trials += batch
    print(f"\r{total} trials in {time.perf_counter() - t0:.1f} s" + " " * 20, file=sys.stderr)
    summary = summarize(trials, params)
    write_summary(args.out / "summary.json", {"params": kw, "versions": env, "summary": summary})
    keys = [k for k in ("onset_within_0.2s", "release_latency_max_s", "losses",
                        "carried_error_median_mm", "placed_error_median_mm",
                        "placed_error_max_mm", "false_grasps") if summary.get(k) is not None]
    print_table("G grasp detection", {"all": summary}, keys)
    if not args.no_plots:
        from sim.experiments.plots import grasp_plots

        print(f"plot: {grasp_plots(trials, args.out)}")
    print(f"results: {args.out}")
    return 0 if all(summary["pass"].values()) else 1


def run_calibration(args: argparse.Namespace) -> int:
    from sim.experiments.calibration import CalibrationParams, run_trial, summarize
    from sim.experiments.report import print_table, versions, write_jsonl, write_summary

    if args.trials < 1:
        raise SystemExit("cortex experiment calibration: --trials must be >= 1")
    views = ["top", "four"] if args.views == "both" else [args.views]
    costs = ["paper", "translation"] if args.cost == "both" else [args.cost]
    try:
        cells = {f"{v}/{c}": CalibrationParams(
            n_cubes=args.n_cubes, views=v, cost=c, resolution=args.resolution,
            maxfev=args.maxfev, corruption=args.corruption, noise=args.noise,
            heldout_layouts=args.heldout_layouts, control=args.control)
            for v in views for c in costs}
    except ValueError as exc:
        raise SystemExit(f"cortex experiment calibration: {exc}") from None
    args.out.mkdir(parents=True, exist_ok=True)
    env = versions()
    results: dict[str, list[Any]] = {}
    summaries = {}
    total = len(cells) * args.trials
    t0 = time.perf_counter()
    for name, params in cells.items():
        batch = []
        for seed in range(args.first_seed, args.first_seed + args.trials):
            batch.append(run_trial(seed, params))
            print(f"\r[{sum(map(len, results.values())) + len(batch)}/{total}] {name} seed "
                  f"{seed}", end="", file=sys.stderr, flush=True)
        results[name] = batch
        write_jsonl(args.out / f"{name.replace('/', '_')}.jsonl",
                    [{**t.to_json(), "versions": env} for t in batch])
        summaries[name] = summarize(batch)
    print(f"\r{total} trials in {time.perf_counter() - t0:.1f} s" + " " * 20, file=sys.stderr)
    write_summary(args.out / "summary.json", {"versions": env, "cells": summaries})
    print_table(f"E2 self-calibration ({args.corruption}, {args.noise}, {args.resolution}, "
                f"maxfev {args.maxfev}, control {args.control})", summaries,
                ["error_median_mm", "error_median_deg", "under_10mm_1deg",
                 "heldout_median_mm", "cost_end_median", "cost_true_median", "seconds_max"])
    if "top/paper" in summaries:
        print("top view only: the paper's setting, reported and not gated - one view leaves a "
              "sideways camera shift traded against tilt, so the cost falls below its value "
              "at the true X while the camera is still off")
    if not args.no_plots:
        from sim.experiments.plots import calibration_plots

        for path in calibration_plots(results, args.out):
            print(f"plot: {path}")
    print(f"results: {args.out}")
    return 0 if all(all(s["pass"].values()) for s in summaries.values()) else 1


def run_occlusion(args: argparse.Namespace) -> int:
    from sim.experiments.occlusion import OcclusionParams, run_trial, summarize
    from sim.experiments.report import print_table, versions, write_jsonl, write_summary

    if args.trials < 1:
        raise SystemExit("cortex experiment occlusion: --trials must be >= 1")
    try:
        base = OcclusionParams(speed=args.speed, sigma=args.sigma, box=args.box,
                               swaps=args.swaps, push_past=args.push_past, ending=args.ending,
                               noise=args.noise)
        control = OcclusionParams(**{**base.__dict__, "remove_cube": True})
    except ValueError as exc:
        raise SystemExit(f"cortex experiment occlusion: {exc}") from None
    args.out.mkdir(parents=True, exist_ok=True)
    env = versions()
    seeds = range(args.first_seed, args.first_seed + args.trials)
    trials = []
    for i, seed in enumerate(seeds):
        trials.append(run_trial(seed, base))
        print(f"\r[{i + 1}/{args.trials}] seed {seed}", end="", file=sys.stderr, flush=True)
    if args.control:
        trials += [run_trial(seed, control) for seed in seeds]
    print(file=sys.stderr)
    write_jsonl(args.out / "trials.jsonl", [{**t.to_json(), "versions": env} for t in trials])
    summary = summarize(trials)
    write_summary(args.out / "summary.json", {"versions": env, "summary": summary})
    keys = [k for k in ("identity", "falls_detected", "fall_latency_ticks_max", "false_falls",
                        "hidden_error_median_mm", "reappear_error_median_mm",
                        "surprise_rate_control")
            if summary.get(k) is not None]
    print_table("E3 occlusion", {f"{args.box} {args.speed:g}mm/s": summary}, keys)
    if not args.no_plots:
        from sim.experiments.plots import occlusion_plots

        print(f"plot: {occlusion_plots(trials, args.out)}")
    print(f"results: {args.out}")
    return 0 if all(summary["pass"].values()) else 1
