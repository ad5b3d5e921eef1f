"""``cortex experiment NAME``: run an experiment, write JSONL, a summary and PNG plots."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    ex = sub.add_parser("experiment", help="run one of the paper's experiments headless")
    exsub = ex.add_subparsers(dest="experiment", required=True)
    from agents.experiments.params import KINDS, NOISE_B, SCENES, GraspParams, PerceptionParams

    per = exsub.add_parser("perception", help="E1: settle perceived cubes into a feasible scene")
    per.add_argument("--scene", choices=[*SCENES, "all"], default="all")
    per.add_argument("--seeds", type=int, default=10, help="trials per scene type")
    per.add_argument("--first-seed", type=int, default=0)
    per.add_argument("--out", type=Path, default=Path("out/perception"))
    per.add_argument("--no-plots", action="store_true")
    per.add_argument(
        "--noise",
        choices=["image", "parametric"],
        default="image",
        help="rendered frames + tag estimator, or the pose-level noise model (b)",
    )
    for f in fields(PerceptionParams):
        if isinstance(f.default, float):
            per.add_argument(
                f"--{f.name.replace('_', '-')}",
                type=float,
                default=f.default,
                help=f"(default {f.default})",
            )
        elif f.name in NOISE_B:
            per.add_argument(
                f"--{f.name.replace('_', '-')}",
                type=float,
                default=None,
                help=f"noise model (b), with --noise parametric only (default {NOISE_B[f.name]})",
            )
    per.add_argument("--n-cubes", type=int, default=4, help="cubes per scene (1-6; pairs >= 2)")
    _sweepable(per)
    per.set_defaults(func=run_perception, parser=per)

    gr = exsub.add_parser("grasp", help="G: grasp detection by fingertip spheres")
    gr.add_argument("--kind", choices=[*KINDS, "all"], default="all")
    gr.add_argument("--trials", type=int, default=20, help="trials per trajectory kind")
    gr.add_argument("--first-seed", type=int, default=0)
    gr.add_argument("--out", type=Path, default=Path("out/grasp"))
    gr.add_argument("--no-plots", action="store_true")
    for f in fields(GraspParams):
        kind = type(f.default)
        if kind in (int, float):
            gr.add_argument(
                f"--{f.name.replace('_', '-')}",
                type=kind,
                default=f.default,
                help=f"(default {f.default})",
            )
    _sweepable(gr)
    gr.set_defaults(func=run_grasp, parser=gr)

    ca = exsub.add_parser("calibration", help="E2: recover a corrupted hand-eye transform")
    ca.add_argument("--trials", type=int, default=10, help="trials per cell (seeds from 0)")
    ca.add_argument("--first-seed", type=int, default=0)
    ca.add_argument("--views", choices=["top", "four", "both"], default="both")
    ca.add_argument("--cost", choices=["paper", "translation", "both"], default="paper")
    ca.add_argument(
        "--resolution",
        choices=["640x480", "1280x720"],
        default=None,
        help="the rendered frames' (image noise only; default 640x480)",
    )
    ca.add_argument("--maxfev", type=int, default=1000)
    ca.add_argument("--corruption", choices=["C0", "C1", "C2"], default="C1")
    ca.add_argument("--noise", choices=["image", "parametric"], default="image")
    ca.add_argument("--n-cubes", type=int, default=4)
    ca.add_argument(
        "--camera-height",
        type=float,
        default=650.0,
        help="the top view's camera height above the table, mm (the oblique views as far)",
    )
    ca.add_argument(
        "--search",
        choices=["pivot", "euler"],
        default="pivot",
        help="Powell's coordinates: about the cubes' centroid, or X's six parameters "
        "(the reference's)",
    )
    ca.add_argument("--heldout-layouts", type=int, default=1)
    ca.add_argument(
        "--control",
        choices=["none", "unsystematic", "coordinated"],
        default="none",
        help="scene-change controls of the paper's Fig. 4",
    )
    ca.add_argument("--out", type=Path, default=Path("out/calibration"))
    ca.add_argument("--no-plots", action="store_true")
    _sweepable(ca)
    ca.set_defaults(func=run_calibration, parser=ca)

    oc = exsub.add_parser("occlusion", help="E3: cups and balls, and the push over the edge")
    oc.add_argument("--trials", type=int, default=10)
    oc.add_argument("--first-seed", type=int, default=0)
    oc.add_argument("--speed", type=float, default=150.0, help="box speed, mm/s")
    oc.add_argument(
        "--sigma", type=float, default=None, help="parametric perception noise, mm (default 2)"
    )
    oc.add_argument("--box", choices=["box", "cup"], default="box")
    oc.add_argument("--swaps", type=int, default=1)
    oc.add_argument(
        "--push-past",
        type=float,
        default=None,
        help="how far box A is pushed past the table edge, mm (push ending only; default 120)",
    )
    oc.add_argument(
        "--noise",
        choices=["image", "parametric"],
        default="image",
        help="rendered frames + tag estimator, or the truth with --sigma noise",
    )
    oc.add_argument(
        "--ending",
        choices=["push", "lift"],
        default="push",
        help="push box A over the table edge, or lift it: the cube reappears",
    )
    oc.add_argument(
        "--control", action="store_true", help="also run the control: the cube secretly removed"
    )
    oc.add_argument("--out", type=Path, default=Path("out/occlusion"))
    oc.add_argument("--no-plots", action="store_true")
    _sweepable(oc)
    oc.set_defaults(func=run_occlusion, parser=oc)


NOT_SWEPT = {"help", "out", "no_plots", "sweep", "seeds", "trials", "first_seed"}


def _sweepable(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="PARAM=a:b:n",
        help="run over a grid instead: PARAM=a:b:n (n values from a to b) or PARAM=v1,v2,..., "
        "up to two; writes sweep.json and a heat map, prints the envelope where every "
        "threshold holds",
    )


def _run(
    args: argparse.Namespace,
    what: str,
    build: Callable[[argparse.Namespace], Any],
    headline: tuple[str, str, str],
) -> int:
    """Run the experiment ``build`` makes from ``args``, or sweep it (``--sweep``)."""
    from agents.experiments.runner import run_experiment

    if not args.sweep:
        return run_experiment(build(args), args.out, plots=not args.no_plots)
    from agents.experiments.sweep import SweepError, parse_axis, run_sweep

    actions = args.parser._actions  # noqa: SLF001 - argparse lists a parser's options nowhere else
    options = {a.dest: a for a in actions if a.dest not in NOT_SWEPT}
    try:
        axes = [parse_axis(spec, options) for spec in args.sweep]
        return run_sweep(build, args, axes, headline, args.out, plots=not args.no_plots)
    except SweepError as exc:
        raise _fail(what, exc) from None


def _fail(what: str, exc: Exception) -> SystemExit:
    return SystemExit(f"cortex experiment {what}: {exc}")


def _seeds(args: argparse.Namespace, count: int, what: str, flag: str) -> range:
    if count < 1:
        raise SystemExit(f"cortex experiment {what}: --{flag} must be >= 1")
    return range(args.first_seed, args.first_seed + count)


def _cell(
    fn: Callable[..., Any], before: tuple[Any, ...], after: tuple[Any, ...] = ()
) -> Callable[[int], Any]:
    """A trial of one cell as a function of the seed: ``fn(*before, seed, *after)``."""
    return lambda seed: fn(*before, seed, *after)


def _params(args: argparse.Namespace, cls: Any, what: str) -> tuple[dict[str, Any], Any]:
    """The params dataclass ``cls`` from the options the command line has for its fields
    (and those options, for the JSONL rows); a bad value exits naming the experiment."""
    kw = {f.name: getattr(args, f.name) for f in fields(cls) if hasattr(args, f.name)}
    try:
        return kw, cls(**kw)
    except ValueError as exc:
        raise _fail(what, exc) from None


def _all(trials: dict[str, list[Any]]) -> list[Any]:
    """Every trial of every cell."""
    return [t for ts in trials.values() for t in ts]


def run_perception(args: argparse.Namespace) -> int:
    return _run(args, "perception", build_perception, ("settled_fraction", "cubes settled", "min"))


def build_perception(args: argparse.Namespace) -> Any:
    from agents.experiments.perception import SCENES, PerceptionParams, run_trial, summarize
    from agents.experiments.runner import Experiment

    seeds = _seeds(args, args.seeds, "perception", "seeds")
    kw, params = _params(args, PerceptionParams, "perception")
    scenes = list(SCENES) if args.scene == "all" else [args.scene]
    if params.n_cubes < 2 and scenes != ["spread"]:
        raise _fail("perception", ValueError("with n_cubes 1 only --scene spread has its cubes"))

    def plots(trials: dict[str, list[Any]], out: Path) -> list[Path]:
        from agents.experiments.plots import perception_plots

        return perception_plots(trials, out)

    return Experiment(
        "perception",
        "E1 perception (settling)",
        {scene: _cell(run_trial, (scene,), (params,)) for scene in scenes},
        seeds,
        lambda trials: {c: summarize(ts) for c, ts in trials.items()},
        [
            "settled_fraction",
            "dz_after_median_mm",
            "tilt_after_median_deg",
            "lateral_after_p95_mm",
            "max_penetration_mm",
            "settle_max_s",
            "explosions",
        ],
        document=lambda rows: {"params": kw, "cells": rows},
        row={"params": kw},
        plots=plots,
    )


def run_grasp(args: argparse.Namespace) -> int:
    return _run(args, "grasp", build_grasp, ("onset_within_0.2s", "onsets within 0.2 s", "min"))


def build_grasp(args: argparse.Namespace) -> Any:
    from agents.experiments.grasp import KINDS, GraspParams, run_trial, summarize
    from agents.experiments.runner import Experiment

    seeds = _seeds(args, args.trials, "grasp", "trials")
    kw, params = _params(args, GraspParams, "grasp")
    kinds = list(KINDS) if args.kind == "all" else [args.kind]

    def plots(trials: dict[str, list[Any]], out: Path) -> list[Path]:
        from agents.experiments.plots import grasp_plots

        return [grasp_plots(_all(trials), out)]

    return Experiment(
        "grasp",
        "G grasp detection",
        {kind: _cell(run_trial, (kind,), (params,)) for kind in kinds},
        seeds,
        lambda trials: {"all": summarize(_all(trials), params)},
        [
            "onset_within_0.2s",
            "release_latency_max_s",
            "losses",
            "carried_error_median_mm",
            "placed_error_median_mm",
            "placed_error_max_mm",
            "false_grasps",
        ],
        document=lambda rows: {"params": kw, "summary": rows["all"]},
        row={"params": kw},
        plots=plots,
    )


def run_calibration(args: argparse.Namespace) -> int:
    return _run(
        args, "calibration", build_calibration, ("error_median_mm", "median error (mm)", "max")
    )


def build_calibration(args: argparse.Namespace) -> Any:
    from agents.experiments.calibration import CalibrationParams, run_trial, summarize
    from agents.experiments.runner import Experiment

    seeds = _seeds(args, args.trials, "calibration", "trials")
    views = ["top", "four"] if args.views == "both" else [args.views]
    costs = ["paper", "translation"] if args.cost == "both" else [args.cost]
    try:
        cells = {
            f"{v}/{c}": CalibrationParams(
                n_cubes=args.n_cubes,
                camera_height=args.camera_height,
                search=args.search,
                views=v,
                cost=c,
                resolution=args.resolution or "640x480",
                maxfev=args.maxfev,
                corruption=args.corruption,
                noise=args.noise,
                heldout_layouts=args.heldout_layouts,
                control=args.control,
            )
            for v in views
            for c in costs
        }
    except ValueError as exc:
        raise _fail("calibration", exc) from None

    def plots(trials: dict[str, list[Any]], out: Path) -> list[Path]:
        from agents.experiments.plots import calibration_plots

        return calibration_plots(trials, out)

    def notes(rows: dict[str, dict[str, Any]]) -> list[str]:
        if "top/paper" not in rows:
            return []
        return [
            "top view only: the paper's setting, reported and not gated - one view leaves "
            "a sideways camera shift traded against tilt, so the cost falls below its "
            "value at the true X while the camera is still off"
        ]

    return Experiment(
        "calibration",
        f"E2 self-calibration ({args.corruption}, {args.noise}, {args.resolution}, "
        f"maxfev {args.maxfev}, {args.search} search, {args.n_cubes} cubes, "
        f"camera {args.camera_height:g} mm, control {args.control})",
        {name: _cell(run_trial, (), (p,)) for name, p in cells.items()},
        seeds,
        lambda trials: {c: summarize(ts) for c, ts in trials.items()},
        [
            "error_median_mm",
            "error_median_deg",
            "under_10mm_1deg",
            "heldout_median_mm",
            "cost_end_median",
            "cost_true_median",
            "accepted",
            "refused_by_check",
            "seconds_max",
        ],
        files=lambda cell: f"{cell.replace('/', '_')}.jsonl",
        plots=plots,
        notes=notes,
    )


def run_occlusion(args: argparse.Namespace) -> int:
    return _run(args, "occlusion", build_occlusion, ("identity", "containment identity", "min"))


def build_occlusion(args: argparse.Namespace) -> Any:
    from agents.experiments.occlusion import OcclusionParams, run_trial, summarize
    from agents.experiments.runner import Experiment

    seeds = _seeds(args, args.trials, "occlusion", "trials")
    try:
        base = OcclusionParams(
            speed=args.speed,
            sigma=args.sigma,
            box=args.box,
            swaps=args.swaps,
            push_past=args.push_past,
            ending=args.ending,
            noise=args.noise,
        )
        # (the control lifts box A at the end: the expectation is checked as it comes off)
        control = replace(base, remove_cube=True, ending="lift", push_past=None)
    except ValueError as exc:
        raise _fail("occlusion", exc) from None
    cells = {"trial": _cell(run_trial, (), (base,))}
    if args.control:
        cells["control"] = _cell(run_trial, (), (control,))
    row = f"{args.box} {args.speed:g}mm/s"

    def plots(trials: dict[str, list[Any]], out: Path) -> list[Path]:
        from agents.experiments.plots import occlusion_plots

        return [occlusion_plots(_all(trials), out)]

    return Experiment(
        "occlusion",
        "E3 occlusion",
        cells,
        seeds,
        lambda trials: {row: summarize(_all(trials))},
        [
            "identity",
            "falls_detected",
            "fall_latency_ticks_max",
            "false_falls",
            "hidden_error_median_mm",
            "reappear_error_median_mm",
            "surprise_rate_control",
        ],
        document=lambda rows: {"summary": rows[row]},
        files=lambda cell: "trials.jsonl",
        plots=plots,
    )
