"""The ``cortex`` command line."""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import math
import os
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from dsr import DSRError, Graph
from dsr.invariants import violations
from dsr.world import load_world, packaged_worlds

__all__ = ["main"]


def _world_path(arg: str) -> Path:
    worlds = packaged_worlds()
    if arg in worlds:
        return worlds[arg]
    return Path(arg)


def _check_demo_args(args: argparse.Namespace) -> None:
    if not 0.0 <= args.drop < 1.0:
        raise SystemExit("cortex demo: --drop must be in [0, 1)")
    if args.steps < 10:
        raise SystemExit("cortex demo: --steps must be >= 10")
    if args.hold is not None and not args.hold >= 0:
        raise SystemExit("cortex demo: --hold must be >= 0 seconds")
    if args.viewer:
        if args.part not in ("live", "all"):
            raise SystemExit("cortex demo: --viewer shows the live part (--part live or all)")
        if importlib.util.find_spec("nicegui") is None:
            raise SystemExit(
                "cortex demo: --viewer needs the viewer extra: pip install -e '.[viewer]'"
            )


def cmd_demo(args: argparse.Namespace) -> int:
    from agents.demo import run_demo

    _check_demo_args(args)
    out: dict[str, Any] = {}
    ok = True
    if args.part in ("memory", "all"):
        if not args.json:
            print("== replicas on a faulty network (in memory) ==")
        result = run_demo(seed=args.seed, steps=args.steps, drop=args.drop, quiet=args.json)
        out["memory"] = asdict(result)
        ok = result.converged and not result.violations
    if args.part in ("live", "mission", "all") and importlib.util.find_spec("pybullet") is None:
        print(
            f"cortex demo: the {'live' if args.part == 'all' else args.part} part needs "
            "the sim extra: pip install -e '.[sim]'",
            file=sys.stderr,
        )
        return 1
    if args.part in ("live", "all"):
        from agents.live_demo import run_live_demo

        if not args.json:
            print("\n== agents over Zenoh with the simulator in the loop (live) ==")
        port = args.viewer_port if args.viewer else None
        hold = args.hold if args.hold is not None else (math.inf if args.viewer else 0.0)
        live = run_live_demo(quiet=args.json, viewer_port=port, hold_s=hold)
        out["live"] = asdict(live)
        ok = ok and live.ok
    if args.part in ("mission", "all"):
        from agents.mission_demo import run_mission_demo

        if not args.json:
            print("\n== a mission carried out: plan, prediction, arm, perception (mission) ==")
        mission = run_mission_demo(quiet=args.json)
        out["mission"] = asdict(mission)
        ok = ok and mission.ok
    if args.json:
        print(json.dumps(out, indent=2))
    return 0 if ok else 1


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
        print(
            json.dumps(summary, indent=2)
            if args.json
            else f"{summary['nodes']} nodes, {summary['edges']} edges "
            f"({summary['rt_edges']} RT), {len(bad)} violations"
        )
        return 1 if bad else 0
    if args.json:
        from dsr.world import dump_world

        print(json.dumps(dump_world(g), indent=2))
    else:
        print(render_tree(g, attrs=args.attrs))
    return 0


def _net_config(args: argparse.Namespace) -> dict[str, Any]:
    from agents.config import load_config

    sets = list(args.set or [])
    if getattr(args, "graph", None):
        sets.append(f"graph={json.dumps(args.graph)}")
    return load_config(args.config, sets)


def cmd_agent(args: argparse.Namespace) -> int:
    from agents.builtin import AGENTS

    if args.action == "list":
        for name, cls in sorted(AGENTS.items()):
            print(f"{name}\t{((cls.__doc__ or '').strip().splitlines() or [''])[0]}")
        return 0
    if args.name not in AGENTS:
        raise SystemExit(
            f"cortex agent run: unknown agent {args.name!r}; known: {', '.join(sorted(AGENTS))}"
        )
    cfg = _net_config(args)
    if args.id is not None:
        cfg["agent"]["id"] = args.id
    agent = AGENTS[args.name](cfg)
    return agent.run(ready_line=True)


def cmd_viewer(args: argparse.Namespace) -> int:
    import importlib.util

    if importlib.util.find_spec("nicegui") is None:
        print("cortex viewer: needs the viewer extra: pip install -e '.[viewer]'", file=sys.stderr)
        return 1
    if args.file is not None:
        from agents.viewer.recorded import serve_recording
        from dsr.recording import RecordingError

        try:
            return serve_recording(Path(args.file), args.port, args.listen)
        except (RecordingError, DSRError) as exc:
            raise SystemExit(f"cortex viewer: {exc}") from None
    from agents.viewer.agent import ViewerAgent

    cfg = _net_config(args)
    if args.id is not None:
        cfg["agent"]["id"] = args.id
    if not any(s.split("=", 1)[0].strip() == "alone" for s in args.set or []):
        cfg["alone"] = "wait"  # a viewer shows a live graph: it does not start an empty one
    params = cfg.setdefault("params", {})
    params["port"] = args.port
    params["listen"] = args.listen
    if args.read_only:
        params["read_only"] = True
    if not cfg["agent"].get("name"):
        cfg["agent"]["name"] = "viewer"
    return ViewerAgent(cfg).run(ready_line=True)


def cmd_agents(args: argparse.Namespace) -> int:
    import time

    from agents.inspect import agents_table, agreed, inspector, print_agents, settle
    from dsr.zenoh.session import ZenohSettings

    if args.expect is not None and args.wait is None:
        raise SystemExit("cortex agents: --expect goes with --wait")
    digests = args.digests or args.wait is not None
    wait = args.wait or 0.0
    deadline = time.monotonic() + wait

    def done(rows: list[dict[str, Any]]) -> bool:
        alive = sum(r["alive"] for r in rows)
        return (not digests or agreed(rows)) and alive >= (args.expect or 1)

    cfg = _net_config(args)
    # a link that forms does within the handshake timeout
    link_s = ZenohSettings.from_mapping(cfg.get("zenoh", {})).handshake_timeout_ms / 1000
    with inspector(cfg, max(args.timeout, wait), read_only=True) as g:
        settle(g, min(args.timeout, link_s))
        rows = agents_table(g, digests)
        while wait and not done(rows) and time.monotonic() < deadline:
            time.sleep(0.1)
            rows = agents_table(g, digests)
        print_agents(rows, args.json, digests)
    return 0 if done(rows) or not (digests or args.expect) else 1


def cmd_graph(args: argparse.Namespace) -> int:
    from agents import inspect as ins

    if args.file is not None:
        return _graph_from_file(args)
    if args.at is not None:
        raise SystemExit("cortex graph: --at goes with --file")
    cfg = _net_config(args)
    if args.action == "load":
        if not args.args:
            raise SystemExit("cortex graph load FILE")
        with ins.inspector(cfg, args.timeout, join=False) as g:
            try:
                g.join(timeout=args.timeout)
            except DSRError:
                pass  # nobody there yet: this replica seeds the graph
            ins.load(g, args.args[0], args.register_types)
            ins.linger(g)
        return 0
    with ins.inspector(cfg, args.timeout, read_only=args.action != "set") as g:
        if args.action == "show":
            ins.print_graph(g, args.json, args.attrs)
        elif args.action == "dump":
            ins.print_graph(g, True, True)
        elif args.action == "watch":
            return ins.watch(g, args.json, args.count, args.seconds)
        elif args.action == "set":
            if len(args.args) != 3:
                raise SystemExit("cortex graph set NODE ATTR VALUE")
            ins.set_attr(g, *args.args)
            ins.linger(g)
    return 0


def _graph_from_file(args: argparse.Namespace) -> int:
    """``cortex graph show|dump --file F.mcap [--at T]``: the graph as it was recorded at T
    (seconds from the recording's start; default: its end)."""
    from agents import inspect as ins
    from dsr.recording import Recording, RecordingError

    if args.action not in ("show", "dump"):
        raise SystemExit(f"cortex graph {args.action}: --file goes with show and dump")
    try:
        with Recording(args.file) as rec:
            span = (rec.end_ns - rec.start_ns) / 1e9
            if args.at is not None and not 0 <= args.at <= span:
                raise SystemExit(
                    f"cortex graph: --at {args.at} is outside the recording (0 to {span:.3f} s)"
                )
            at = rec.end_ns if args.at is None else rec.start_ns + int(args.at * 1e9)
            g = rec.graph_at(at)
            if rec.damaged:
                print(f"cortex graph: {args.file}: {rec.damaged}", file=sys.stderr)
    except RecordingError as exc:
        raise SystemExit(f"cortex graph: {exc}") from None
    if args.action == "show":
        ins.print_graph(g, args.json, args.attrs)
    else:
        ins.print_graph(g, True, True)
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from agents.record import record
    from dsr.recording import RecordingError

    cfg = _net_config(args)
    try:
        out = record(
            cfg, Path(args.file), timeout=args.timeout, seconds=args.seconds,
            keyframe_s=args.keyframe_s, streams=args.streams,
        )  # fmt: skip
    except (RecordingError, ValueError) as exc:
        raise SystemExit(f"cortex record: {exc}") from None
    if args.json:
        print(json.dumps(out))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from agents.replay import replay

    cfg = _net_config(args)
    try:
        out = replay(
            cfg, Path(args.file), timeout=args.timeout, into=args.graph, speed=args.speed,
            t_from=args.t_from, t_to=args.t_to, hold=args.hold,
        )  # fmt: skip
    except (DSRError, ValueError) as exc:  # (a RecordingError is one)
        raise SystemExit(f"cortex replay: {exc}") from None
    if args.json:
        print(json.dumps(out))
    return 0


def cmd_mission(args: argparse.Namespace) -> int:
    import time

    from agents import inspect as ins
    from agents.mission_manager import INTENTION

    if args.action == "every":
        return _mission_every(args)
    writes = args.action in ("set", "clear")
    with ins.inspector(_net_config(args), args.timeout, read_only=not writes) as g:
        if args.action == "history":
            from agents.mission_manager import read_history

            hist = read_history(g)
            if args.json:
                print(json.dumps(hist))
            for h in [] if args.json else hist:
                why = f": {h.get('reason')}" if h.get("reason") else ""
                took = f"{h.get('seconds', 0):7.1f} s"
                print(f"{h.get('outcome', '?'):>9}  {took}  {h.get('text')}{why}")
            return 0
        if args.action in ("set", "clear"):
            text = " ".join(args.text) if args.action == "set" else ""
            if args.action == "set" and not text.strip():
                raise SystemExit("cortex mission set TEXT (e.g. 'pick cube_0')")
            g.set_attr("mind", "mission_request", text)
            asked = g.get_node("mind").attrs["mission_request"].hlc

            def answered() -> bool:  # the mission manager wrote its status after our request
                a = g.get_node("mind").attrs.get("mission_status")
                return a is not None and a.hlc > asked

            deadline = time.monotonic() + args.timeout
            while not answered() and time.monotonic() < deadline:
                time.sleep(0.02)
            status = (
                g.get_attr("mind", "mission_status")
                if answered()
                else "(no mission manager answered)"
            )
            print(status)
            return 1 if str(status).startswith(("refused", "(no")) else 0
        from agents.mission.plan import describe, plan_actions

        node = g.find_node(INTENTION)
        actions = plan_actions(g, INTENTION)
        rec = {
            "status": g.get_attr("mind", "mission_status", None),
            "intention": None if node is None else node.get("intention_text"),
            "plan_state": None if node is None else node.get("plan_state"),
            "plan": [
                {"kind": a.kind, "object": a.obj, "status": a.status, "predicted": a.predicted}
                for a in actions
            ],
        }
        if args.json:
            print(json.dumps(rec))
        else:
            print(f"{rec['status']}")
            if actions:
                print(f"plan ({rec['plan_state']}):\n{describe(actions)}")
    return 0


def _period_s(text: str) -> float:
    """``30s``, ``2m``, ``1h`` or plain seconds."""
    scale = {"s": 1.0, "m": 60.0, "h": 3600.0}
    unit = text[-1:].lower()
    try:
        value = float(text[:-1]) * scale[unit] if unit in scale else float(text)
    except ValueError:
        raise SystemExit(f"cortex mission every: {text!r} is not a period (30s, 2m, 1h)") from None
    return value


def _mission_every(args: argparse.Namespace) -> int:
    """``every PERIOD MISSION`` adds a periodic mission; ``every off`` removes them all."""
    from agents import inspect as ins
    from agents.mission_manager import parse_schedule

    words = list(args.text)
    with ins.inspector(_net_config(args), args.timeout, read_only=not words) as g:
        entries = [
            {"every_s": e, "text": t}
            for e, t in parse_schedule(g.get_attr("mind", "mission_schedule", "") or "")
        ]
        if words == ["off"]:
            entries = []
        elif len(words) >= 2:
            entries.append({"every_s": _period_s(words[0]), "text": " ".join(words[1:])})
            try:
                parse_schedule(json.dumps(entries))
            except ValueError as exc:
                raise SystemExit(f"cortex mission every: {exc}") from None
        elif words:
            raise SystemExit(
                "cortex mission every PERIOD MISSION (e.g. 30s 'look at cube_0'), or off"
            )
        if words:
            g.set_attr("mind", "mission_schedule", json.dumps(entries))
            ins.linger(g)
        for e in entries:
            print(f"every {e['every_s']:g} s: {e['text']}")
    return 0


def cmd_certs(args: argparse.Namespace) -> int:
    from agents import certs

    if args.certs_cmd == "init":
        paths = certs.init_ca(args.dir, name=args.name, days=args.days, force=args.force)
    else:
        paths = certs.issue(
            args.dir, args.name, dns=args.dns, ips=args.ip, days=args.days, force=args.force
        )
    for p in paths:
        print(f"written {p}")
    return 0


def _zenoh_level(args: argparse.Namespace) -> str:
    return ["error", "warn", "info"][min(args.verbose, 2)]


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    from dsr.zenoh.session import TlsFiles, ZenohSettings, log_zenoh, open_session

    tls_given = [args.tls_ca, args.tls_cert, args.tls_key]
    if any(tls_given) and not all(tls_given):
        raise SystemExit("cortex router: TLS needs --tls-ca, --tls-cert and --tls-key together")
    extra: dict[str, Any] = {}
    if args.access_from:
        from agents.launch.access import access_control
        from agents.launch.check import load_launch

        launch = load_launch(args.access_from, files=False)
        if not launch.write_rights:
            raise SystemExit(f"cortex router: {args.access_from} has no write rights ([tls])")
        extra["access_control"] = access_control(launch)
    if args.access_from and not args.no_audit:
        from dsr.zenoh.audit import audit_zenoh_log

        audit_zenoh_log(_zenoh_level(args))  # (each refusal: a warning on stderr)
    elif args.verbose or "RUST_LOG" in os.environ:
        log_zenoh(_zenoh_level(args))
    settings = ZenohSettings(
        mode="router",
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        rendezvous=None,
        multicast=args.multicast,
        config_file=args.zenoh_config,
        tls=TlsFiles(args.tls_ca, args.tls_cert, args.tls_key) if all(tls_given) else None,
        extra=extra,
    )
    session = open_session(settings)
    ready = {"event": "ready", "router": str(session.info.zid()), "listen": list(args.listen)}
    print(json.dumps(ready), flush=True)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()
    session.close()
    return 0


def _add_net(
    p: argparse.ArgumentParser, graph_help: str = "graph name (default: the config's, else 'world')"
) -> None:
    p.add_argument("--graph", help=graph_help)
    p.add_argument("--config", help="a TOML config file")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a setting")
    p.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for a peer")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cortex", description="CORTEX with an embedded simulator")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = ap.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the headless demo")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--steps", type=int, default=600, help="arm pose updates to stream")
    demo.add_argument("--drop", type=float, default=0.2, help="message drop probability")
    demo.add_argument("--json", action="store_true", help="print the result as JSON only")
    demo.add_argument(
        "--part",
        choices=["memory", "live", "mission", "all"],
        default="all",
        help="memory: replication on a faulty in-process network; live: agent "
        "processes over Zenoh with the simulator; mission: a mission planned, predicted and "
        "carried out by the agents (default: all three)",
    )
    demo.add_argument(
        "--viewer",
        action="store_true",
        help="run the live part with the web viewer (its URL is printed) and keep the agents "
        "up after it until Ctrl-C",
    )
    demo.add_argument("--viewer-port", type=int, default=8080, help="the viewer's port")
    demo.add_argument(
        "--hold",
        type=float,
        help="seconds to keep the live part's agents up after it (default: 0; with --viewer, "
        "until Ctrl-C)",
    )
    demo.set_defaults(func=cmd_demo)

    world = sub.add_parser("world", help="inspect CORTEX JSON world files")
    world.add_argument("action", choices=["show", "check", "list"])
    world.add_argument("file", nargs="?", help="a path, or the name of a packaged world")
    world.add_argument("--attrs", action="store_true", help="show attributes too")
    world.add_argument("--json", action="store_true")
    world.add_argument(
        "--register-types",
        action="store_true",
        help="accept node/edge types that are not registered",
    )
    world.set_defaults(func=cmd_world)

    agent = sub.add_parser("agent", help="run an agent process")
    agent.add_argument("action", choices=["run", "list"])
    agent.add_argument("name", nargs="?", help="the agent kind (see 'cortex agent list')")
    agent.add_argument("--id", type=int, help="agent id (same as --set agent.id=N)")
    _add_net(agent)
    agent.set_defaults(func=cmd_agent)

    viewer = sub.add_parser("viewer", help="serve the live graph viewer (a web page)")
    viewer.add_argument("--port", type=int, default=8080, help="the page's port (default 8080)")
    viewer.add_argument(
        "--listen",
        default="127.0.0.1",
        help="the address to serve on (default 127.0.0.1; 0.0.0.0 for a lab network)",
    )
    viewer.add_argument("--read-only", action="store_true", help="refuse every edit")
    viewer.add_argument("--id", type=int, help="agent id (default: a random one)")
    viewer.add_argument(
        "--file", help="show a recording (cortex record) with a time slider, not the network"
    )
    _add_net(viewer)
    viewer.set_defaults(func=cmd_viewer)

    record = sub.add_parser("record", help="record a live graph into an MCAP file")
    record.add_argument("file", help="the recording to write (FILE.mcap)")
    record.add_argument("--seconds", type=float, help="stop after S seconds (default: Ctrl-C)")
    record.add_argument(
        "--keyframe-s", type=float, default=5.0, help="a full snapshot every N s (default 5)"
    )
    record.add_argument(
        "--streams", action="store_true", help="also the camera streams, as Foxglove images"
    )
    record.add_argument("--json", action="store_true", help="print the figures as JSON")
    _add_net(record)
    record.set_defaults(func=cmd_record)

    play = sub.add_parser(
        "replay", help="play a recording into a live graph (a new one: <recorded>_replay)"
    )
    play.add_argument("file", help="the recording to play (FILE.mcap, from cortex record)")
    play.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="times the recorded pace"
    )
    play.add_argument(
        "--from",
        dest="t_from",
        type=float,
        metavar="S",
        help="start at S seconds into the recording",
    )
    play.add_argument("--to", dest="t_to", type=float, metavar="S", help="end at S seconds into it")
    play.add_argument(
        "--hold", action="store_true", help="keep serving the graph once played, until Ctrl-C"
    )
    play.add_argument("--json", action="store_true", help="print the figures as JSON")
    _add_net(play, "the graph to play into, one nobody runs (default: <recorded>_replay)")
    play.set_defaults(func=cmd_replay)

    agents = sub.add_parser("agents", help="list the live agents of a graph")
    agents.add_argument("--json", action="store_true")
    agents.add_argument(
        "--digests",
        action="store_true",
        help="also ask each live agent for its replica's digest; exit 1 unless all agree",
    )
    agents.add_argument(
        "--wait",
        type=float,
        metavar="S",
        help="wait up to S seconds until the live replicas agree (and --expect are alive)",
    )
    agents.add_argument("--expect", type=int, metavar="N", help="with --wait: N agents alive")
    _add_net(agents)
    agents.set_defaults(func=cmd_agents)

    graph = sub.add_parser("graph", help="inspect or change a live graph")
    graph.add_argument("action", choices=["show", "watch", "dump", "load", "set"])
    graph.add_argument("args", nargs="*", help="load: FILE; set: NODE ATTR VALUE")
    graph.add_argument("--json", action="store_true")
    graph.add_argument("--attrs", action="store_true", help="show: attributes too")
    graph.add_argument("--count", type=int, help="watch: stop after N events")
    graph.add_argument("--seconds", type=float, help="watch: stop after S seconds")
    graph.add_argument("--register-types", action="store_true")
    graph.add_argument("--file", help="show/dump: a recording (cortex record), not the network")
    graph.add_argument(
        "--at", type=float, metavar="T", help="with --file: seconds from its start (default: end)"
    )
    _add_net(graph)
    graph.set_defaults(func=cmd_graph)

    mission = sub.add_parser("mission", help="ask the mission manager for a mission")
    mission.add_argument("action", choices=["set", "clear", "show", "history", "every"])
    mission.add_argument(
        "text",
        nargs="*",
        help="set: the mission (pick OBJECT | place OBJECT on TARGET [at X Y] | look at OBJECT"
        " | go home); every: PERIOD MISSION (30s 'look at cube_0') or off",
    )
    mission.add_argument("--json", action="store_true")
    _add_net(mission)
    mission.set_defaults(func=cmd_mission)

    router = sub.add_parser("router", help="run a Zenoh router (from the Python wheel)")
    router.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="e.g. tcp/0.0.0.0:7447 (repeatable)",
    )
    router.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to join (a backbone link; repeatable)",
    )
    router.add_argument("--tls-ca", metavar="FILE", help="TLS: the lab CA's certificate")
    router.add_argument("--tls-cert", metavar="FILE", help="TLS: this router's certificate")
    router.add_argument("--tls-key", metavar="FILE", help="TLS: this router's key")
    router.add_argument(
        "--access-from",
        metavar="LAUNCH_FILE",
        help="enforce the write rights of a launch file's lab (Zenoh access control)",
    )
    router.add_argument(
        "--no-audit",
        action="store_true",
        help="with --access-from: do not log each message the access control refuses",
    )
    router.add_argument("--multicast", action="store_true", help="enable multicast scouting")
    router.add_argument("--zenoh-config", help="a Zenoh JSON5 config file")
    router.set_defaults(func=cmd_router, zenoh_log="router")

    crt = sub.add_parser("certs", help="a lab CA and its certificates, for Zenoh's TLS")
    csub = crt.add_subparsers(dest="certs_cmd", required=True)
    c_init = csub.add_parser("init", help="make the lab CA in DIR (ca.crt, ca.key)")
    c_init.add_argument("dir")
    c_init.add_argument("--name", default="CORTEX lab CA", help="the CA's common name")
    c_init.add_argument("--days", type=int, default=3650)
    c_init.add_argument("--force", action="store_true", help="replace an existing CA")
    c_init.set_defaults(func=cmd_certs)
    c_issue = csub.add_parser("issue", help="sign NAME.crt and NAME.key with the CA in DIR")
    c_issue.add_argument("dir")
    c_issue.add_argument("name", help="the host or agent, e.g. robot (also its first DNS name)")
    c_issue.add_argument("--dns", action="append", default=[], metavar="HOST",
                         help="another name its peers dial it by (repeatable)")  # fmt: skip
    c_issue.add_argument("--ip", action="append", default=[], metavar="ADDR",
                         help="an address its peers dial it at (repeatable)")  # fmt: skip
    c_issue.add_argument("--days", type=int, default=825)
    c_issue.add_argument("--force", action="store_true", help="replace its certificate")
    c_issue.set_defaults(func=cmd_certs)

    from agents.consistency.cli import add_parser as add_bench
    from agents.launch.cli import add_parser as add_launch

    add_bench(sub)
    add_launch(sub)

    try:
        from agents.experiments.cli import add_parser as add_experiments
    except ImportError:  # the sim extra is not installed
        pass
    else:
        add_experiments(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if (args.verbose or "RUST_LOG" in os.environ) and getattr(args, "zenoh_log", None) is None:
        from dsr.zenoh.session import log_zenoh

        log_zenoh(_zenoh_level(args))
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
