"""The ``cortex`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import asdict
from pathlib import Path

from dsr import DSRError, Graph
from dsr.invariants import violations
from dsr.world import load_world, packaged_worlds

__all__ = ["main"]


def _world_path(arg: str) -> Path:
    worlds = packaged_worlds()
    if arg in worlds:
        return worlds[arg]
    return Path(arg)


def cmd_demo(args: argparse.Namespace) -> int:
    from agents.demo import run_demo

    if not 0.0 <= args.drop < 1.0:
        raise SystemExit("cortex demo: --drop must be in [0, 1)")
    if args.steps < 10:
        raise SystemExit("cortex demo: --steps must be >= 10")
    result = run_demo(seed=args.seed, steps=args.steps, drop=args.drop, quiet=args.json)
    if args.json:
        print(json.dumps(asdict(result), indent=2))
    return 0 if result.converged and not result.violations else 1


def cmd_world(args: argparse.Namespace) -> int:
    from agents.treeview import graph_summary, render_tree

    if args.action == "list":
        for name, path in sorted(packaged_worlds().items()):
            print(f"{name}\t{path}")
        return 0
    if not args.file:
        raise SystemExit(f"cortex world {args.action}: give a world file or a packaged name")
    g = Graph(0)
    load_world(g, _world_path(args.file), register_types=args.register_types)
    if args.action == "check":
        bad = violations(g)
        summary = {**graph_summary(g), "violations": bad}
        print(json.dumps(summary, indent=2) if args.json else
              f"{summary['nodes']} nodes, {summary['edges']} edges "
              f"({summary['rt_edges']} RT), {len(bad)} violations")
        return 1 if bad else 0
    if args.json:
        from dsr.world import dump_world

        print(json.dumps(dump_world(g), indent=2))
    else:
        print(render_tree(g, attrs=args.attrs))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cortex", description="CORTEX with an embedded simulator")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = ap.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the headless demo")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--steps", type=int, default=600, help="arm pose updates to stream")
    demo.add_argument("--drop", type=float, default=0.2, help="message drop probability")
    demo.add_argument("--json", action="store_true", help="print the result as JSON only")
    demo.set_defaults(func=cmd_demo)

    world = sub.add_parser("world", help="inspect CORTEX JSON world files")
    world.add_argument("action", choices=["show", "check", "list"])
    world.add_argument("file", nargs="?", help="a path, or the name of a packaged world")
    world.add_argument("--attrs", action="store_true", help="show attributes too")
    world.add_argument("--json", action="store_true")
    world.add_argument("--register-types", action="store_true",
                       help="accept node/edge types that are not registered")
    world.set_defaults(func=cmd_world)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args))
    except DSRError as exc:
        print(f"cortex: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `cortex ... | head`
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
