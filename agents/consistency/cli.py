"""``cortex bench consistency``: the command line of the consistency benchmark."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any

from agents.consistency.bugs import BUGS
from agents.consistency.faults import PRESETS
from agents.consistency.scenarios import SCENARIOS
from agents.consistency.workload import MIX_PRESETS

__all__ = ["add_parser", "main"]

QUICK = {"replicas": 3, "duration": 8.0, "rate": 150.0, "faults": "quick", "settle_timeout": 20.0}


def add_parser(sub: Any) -> None:
    bench = sub.add_parser("bench", help="benchmarks users run to trust the system")
    which = bench.add_subparsers(dest="bench", required=True)
    p = which.add_parser(
        "consistency",
        help="N replica processes, a workload, network faults, and a checker's verdict",
        description="Run N replicas as processes (each on a network namespace host of its "
        "own when root, else on loopback), a seeded workload, a fault schedule; then check "
        "every acknowledged write against every replica. Exit 0: consistent.",
    )
    p.add_argument("--replicas", type=int, help="2..8 (default 4)")
    p.add_argument("--mix", help=f"a preset ({', '.join(MIX_PRESETS)}) or op=weight,...")
    p.add_argument("--rate", type=float, help="ops/s per replica (default 250)")
    p.add_argument("--duration", type=float, help="seconds of workload (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--api",
        choices=["native", "pydsr"],
        default="native",
        help="write through dsr.Graph or pydsr's copy-edit-writeback",
    )
    p.add_argument(
        "--faults",
        help=f"a preset ({', '.join(PRESETS)}), a TOML file or "
        "'at T KIND REPLICAS [VALUE] [for D]; ...' (default none)",
    )
    p.add_argument("--scenario", choices=sorted(SCENARIOS),
                   help="one of the reference system's scenarios, flat out on every replica "
                   "(--duration is then a cap)")  # fmt: skip
    p.add_argument("--topology", choices=["mesh", "router"], default="mesh",
                   help="mesh: the replicas are peers connected to each other; router: "
                   "clients of a Zenoh router on a host of its own")  # fmt: skip
    p.add_argument("--hosts", choices=["auto", "netns", "loopback"], default="auto")
    p.add_argument(
        "--quick",
        action="store_true",
        help="a short run of every fault the hosts allow (under a minute)",
    )
    p.add_argument(
        "--plant",
        action="append",
        default=[],
        metavar="REPLICA=BUG",
        help=f"a bug in one replica, to see the checker catch it ({', '.join(BUGS)})",
    )
    p.add_argument(
        "--out",
        type=Path,
        help="the JSON (plots beside it); default benchmarks/results/consistency.json",
    )
    p.add_argument("--zenoh", action="append", default=[], metavar="KEY=JSON",
                   help="a Zenoh config key for every replica, e.g. "
                   "transport/link/tx/lease=1000 (repeatable)")  # fmt: skip
    p.add_argument("--sysctl", action="append", default=[], metavar="KEY=VALUE",
                   help="a kernel setting of every namespace host, e.g. "
                   "net.ipv4.tcp_rto_max_ms=1000 (repeatable)")  # fmt: skip
    p.add_argument("--link", choices=("tcp", "udp"), default=None,
                   help="the Zenoh link protocol between the replicas (default tcp; udp is "
                   "best effort: what the network drops is lost, and anti-entropy repairs "
                   "it; tcp retransmits, and stalls for its backoff after a cut: "
                   "benchmarks/bench_link_loss.py)")  # fmt: skip
    p.add_argument("--sample-rate", type=float, default=None, metavar="HZ",
                   help="Zenoh samples a replica puts per second before its writes "
                   "coalesce (default: the agents' own, 1000)")  # fmt: skip
    p.add_argument("--gc-freeze", type=float, default=None, metavar="S",
                   help="each replica freezes its heap this often, as agents do (default 10; "
                   "0: Python's own collector)")  # fmt: skip
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-history", action="store_true",
                   help="leave the writes out of the JSON (long runs)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--records", type=Path, default=None, metavar="DIR",
                   help="keep the replicas' raw records and logs in DIR (default: a "
                   "temporary directory, removed after the run)")  # fmt: skip
    p.set_defaults(func=main)


def _config(args: argparse.Namespace) -> Any:
    from agents.consistency.run import BenchConfig

    kw: dict[str, Any] = dict(QUICK) if args.quick else {}
    if args.scenario is not None:
        kw.setdefault("duration", 300.0)
        kw["scenario"] = args.scenario
    for name in ("replicas", "mix", "rate", "duration", "faults"):
        v = getattr(args, name)
        if v is not None:
            kw[name] = v
    if args.sample_rate is not None:
        kw["sample_rate_hz"] = args.sample_rate
    if args.link is not None:
        kw["link"] = args.link
    if args.gc_freeze is not None:
        kw["gc_freeze_s"] = args.gc_freeze
    plant = {int(r): bug for r, bug in _pairs(args.plant, "--plant", "REPLICA=BUG")}
    if any(bug not in BUGS for bug in plant.values()):
        raise SystemExit(f"cortex bench consistency: --plant REPLICA=BUG ({', '.join(BUGS)})")
    zenoh = {key: _json(value, key) for key, value in _pairs(args.zenoh, "--zenoh", "KEY=JSON")}
    from dsr.zenoh.session import ZenohSettings, ZenohSetupError, check_settings

    try:
        check_settings(ZenohSettings(extra=zenoh))
    except ZenohSetupError as exc:
        raise SystemExit(f"cortex bench consistency: --zenoh: {exc}") from None
    sysctl = dict(_pairs(args.sysctl, "--sysctl", "KEY=VALUE"))
    return BenchConfig(seed=args.seed, api=args.api, hosts=args.hosts, plant=plant,
                       sysctl=sysctl,
                       topology=args.topology, zenoh=zenoh, history=not args.no_history,
                       run_dir=args.records,
                       **kw)  # fmt: skip


def _pairs(items: list[str], flag: str, form: str) -> list[tuple[str, str]]:
    """``KEY=VALUE`` options as pairs (SystemExit naming the option for a malformed one;
    ``--plant``'s key is a replica number)."""
    out = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key or not value or (flag == "--plant" and not key.isdigit()):
            raise SystemExit(f"cortex bench consistency: {flag} {item!r}: not {form}")
        out.append((key, value))
    return out


def _json(value: str, key: str) -> Any:
    try:
        return json.loads(value)
    except ValueError:
        raise SystemExit(
            f"cortex bench consistency: --zenoh {key}: {value!r} is not JSON"
        ) from None


def main(args: argparse.Namespace) -> int:
    from agents.consistency.report import LiveView, plot, table, write_json
    from agents.consistency.run import run

    cfg = _config(args)
    try:
        cfg.validate()
    except ValueError as exc:
        raise SystemExit(f"cortex bench consistency: {exc}") from None
    out = args.out or Path("benchmarks/results/consistency.json")
    view = LiveView(enabled=not args.json)
    try:
        result = run(cfg, view).to_json()
    except ValueError as exc:  # a bad schedule or mix
        raise SystemExit(f"cortex bench consistency: {exc}") from None
    except KeyboardInterrupt:
        # the cleanup is done; a user's second Ctrl-C must not cut its report short (the
        # process exits next)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        from agents.consistency.hosts import leftovers, own_prefix

        left = [ns for ns in leftovers() if ns.startswith(own_prefix())]
        print(
            "cortex bench consistency: interrupted; "
            + (
                f"namespaces {', '.join(left)} could not be removed (the next run removes them)"
                if left
                else "every process and namespace removed"
            ),
            file=sys.stderr,
        )
        return 130
    finally:
        view.close()
    write_json(result, out)
    plots = [] if args.no_plots else plot(result, out)
    if args.json:
        print(
            json.dumps(
                {
                    "consistent": result["consistent"],
                    "figures": result["figures"],
                    "counts": result["verdict"]["counts"],
                }
            )
        )
    else:
        table(result)
        print(f"written {out}" + "".join(f"\n        {p}" for p in plots))
    sys.stdout.flush()
    return 0 if result["consistent"] else 1
