"""``cortex launch``: check a launch file, run one host of it, or write its systemd units."""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any

from agents.launch.check import load_launch
from agents.launch.model import LaunchError

__all__ = ["add_parser"]


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "launch",
        help="run one host of a launch file (its router and agents, supervised)",
        description="Run the router and agents a launch file gives host NAME, restart them "
        "when they crash and stop them all on SIGINT/SIGTERM; or check the file; or write "
        "systemd units for a host. Logs go to stderr; one JSON event per line to stdout.",
    )
    p.add_argument("file", help="a launch file (deploy/launch/*.toml)")
    p.add_argument("--host", metavar="NAME", help="the host of the file this machine is")
    p.add_argument(
        "--check",
        action="store_true",
        help="only check the file (with --host: that host's files only) and say what is wrong",
    )
    p.add_argument("--systemd", metavar="DIR", help="write systemd units for --host into DIR")
    p.set_defaults(func=cmd_launch)


def cmd_launch(args: argparse.Namespace) -> int:
    if args.check and args.systemd:
        raise SystemExit("cortex launch: --check and --systemd do not go together")
    if not args.check and not args.host:
        raise SystemExit("cortex launch: give --host NAME (the host this machine is), or --check")
    try:
        launch = load_launch(args.file, host=args.host)
    except LaunchError as exc:
        for p in exc.problems:
            print(p, file=sys.stderr)
        n = len(exc.problems)
        print(f"cortex launch: {n} problem{'s' * (n != 1)} in {args.file}", file=sys.stderr)
        return 1
    if args.check:
        hosts = [args.host] if args.host else list(launch.hosts)
        for h in hosts:
            spec = launch.hosts[h]
            role = "router" if spec.router else (spec.mode if spec.connect else "loopback")
            agents = ", ".join(f"{a.name} ({a.kind}, id {a.id})" for a in launch.on(h))
            print(f"{h}: {role}; {agents or 'no agents'}")
        tls = "TLS with mutual authentication" if launch.tls_dir else "no TLS"
        print(f"{args.file}: ok ({len(launch.agents)} agents, graph {launch.graph!r}, {tls})")
        return 0
    from agents.launch.plan import host_children

    if args.systemd:
        from agents.launch.systemd import write_units

        for path in write_units(launch, args.host, args.systemd):
            print(f"written {path}")
        return 0
    from agents.launch.supervise import Supervisor

    children = host_children(launch, args.host)
    if not children:
        print(f"cortex launch: host {args.host!r} runs nothing", file=sys.stderr)
        return 1
    sup = Supervisor(children, launch.supervise, events=sys.stdout)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: sup.stop())
    return sup.run()
