"""Where the CPU of a heal goes: one replica of four cut off, healed, on the in-memory hub.

    python benchmarks/bench_heal.py                  # 20,000 operations of history each
    python benchmarks/bench_heal.py --history 5000 --cut 4
    python benchmarks/bench_heal.py --quick          # small counts, to check the script runs
    python benchmarks/bench_heal.py --no-replay      # anti-entropy alone (no replay)

Four replicas with periodic anti-entropy on the hub's clock write the consistency benchmark's
`mixed` workload; then one is cut off (a live partition: its peers stay listed, as Zenoh's do
when the lease outlasts the cut) for 10 s of ticks while each writes 250 operations a second,
and the cut heals. The heal runs under cProfile until every digest agrees, and the figures
are its CPU (and the share of the replica cut off, receiving: the merges on a heal's critical
path) by what it was spent on (the scans of the groups either side changed, merging,
decoding, encoding, the replays of each replica's own writes), the messages and bytes of the
exchange, the size of the summaries, and the bytes replayed.
Network, Zenoh and the other processes of a real run are left out: this is the replicas' own
work, the part the protocol decides. Writes benchmarks/results/heal.json.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.consistency.workload import Api, Mix, Workload, seed_world
from benchmarks._common import bench_args, report
from dsr import Graph, Hub, wire
from dsr.testing import FakeMonotonic

EVERY_S = 0.5  # the anti-entropy tick of the consistency benchmark's replicas
RATE = 250  # operations a second each, as in its heal runs
CUT_S = 10.0

# (what a function's cumulative time is counted as) -> functions, by file and name
PHASES = {
    "scan": [("_reconcile.py", "scan")],
    "merge": [("_core.py", "merge")],
    "decode": [("wire.py", "decode")],
    "encode": [("wire.py", "encode_ops")],
    "replay (making them)": [("sync.py", "_replay_to")],
}


def _world(seed: int, replay: bool) -> tuple[Hub, FakeMonotonic, list[Graph], list[Workload]]:
    clock = FakeMonotonic()
    hub = Hub(seed=seed, clock=clock)
    t0 = time.time_ns()

    def wall() -> int:  # (the stamps' clock moves with the hub's, as a machine's do)
        return t0 + int(clock.t * 1e9)

    graphs = [
        Graph(
            i + 1,
            transport=hub.transport(scheduled=True),
            clock=wall,
            monotonic=clock,
            replay=None if replay else 0.0,
        )
        for i in range(4)
    ]
    for g in graphs:
        g.start_anti_entropy(EVERY_S)
    seed_world(graphs[0])
    hub.run_until_quiet()
    works = [Workload(Api(g), Mix.parse("mixed"), seed) for g in graphs]
    return hub, clock, graphs, works


def _write(hub: Hub, clock: FakeMonotonic, works: list[Workload], seconds: float) -> None:
    """``seconds`` of the workload at RATE each, the clock and the hub moving along."""
    step = 0.02
    for _ in range(round(seconds / step)):
        for _ in range(round(RATE * step)):
            for w in works:
                w.step()
        clock.advance(step)
        hub.pump()
    hub.run_until_quiet()


def heal(
    history: int, cut: int, seed: int, profiled: bool = True, replay: bool = True
) -> dict[str, Any]:
    """One heal; its CPU and (``profiled``) what it went on."""
    hub, clock, graphs, works = _world(seed, replay)
    _write(hub, clock, works, history / RATE)
    hub.partition([cut], [g.agent_id for g in graphs if g.agent_id != cut], live=True)
    _write(hub, clock, works, CUT_S)
    sent = {"bytes": 0, "messages": 0, "summary_hashes": 0}
    aside = [0.0]  # CPU of this counting (not the replicas')
    enqueue = hub.enqueue
    profile = cProfile.Profile()

    def on() -> None:
        if profiled:
            profile.enable()

    def count(src: int, dst: int, data: bytes) -> None:
        profile.disable()
        t = time.process_time()
        msg = wire.decode(data, graphs[0].registry)
        if msg.kind in (wire.MsgKind.SUMMARY, wire.MsgKind.SYNC, wire.MsgKind.DIGEST):
            sent["bytes"] += len(data)
            sent["messages"] += 1
            if msg.ask is not None:
                sent["summary_hashes"] += len(msg.ask.hashes)
        aside[0] += time.process_time() - t
        on()
        enqueue(src, dst, data)

    replayed = sum(g.stats()["sync_bytes_replay"] for g in graphs)
    hub.enqueue = count  # type: ignore[method-assign]
    merging = [0.0]  # the CPU of the replica cut off in what it receives (its merges)
    receive = graphs[cut - 1].receive_many

    def timed(payloads: Any, *, network: bool = False) -> None:
        t = time.process_time()
        receive(payloads, network=network)
        merging[0] += time.process_time() - t

    graphs[cut - 1].receive_many = timed  # type: ignore[method-assign]
    t0 = time.process_time()
    on()
    hub.heal()
    for w in works:  # (each is heard again by its next message)
        w.step()
    rounds = 0
    while rounds < 100:
        hub.pump()
        rounds += 1
        profile.disable()
        t = time.process_time()
        agreed = len({g.state_digest() for g in graphs}) == 1
        aside[0] += time.process_time() - t
        on()
        if agreed:
            break
        clock.advance(0.01)
    profile.disable()
    cpu = time.process_time() - t0 - aside[0]
    if not profiled:
        return {"agreed": agreed, "rounds": rounds, "cpu_s": cpu, "cut_cpu_s": merging[0]}
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    total = sum(tt for (_, _, tt, _, _) in stats.values())
    phases = {}
    for phase, names in PHASES.items():
        phases[phase] = sum(
            v[3]
            for (f, _, fn), v in stats.items()
            if any(f.endswith(a) and fn == b for a, b in names)
        )
    return {
        "agreed": agreed,
        "rounds": rounds,
        "nodes": len(graphs[0]),
        "edges": len(graphs[0].edges()),
        "profiled_s": total,
        "phases": phases,
        "replay_bytes": sum(g.stats()["sync_bytes_replay"] for g in graphs) - replayed,
        **sent,
    }


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--history", type=int, default=20_000, help="operations each before the cut")
    ap.add_argument("--cut", type=int, default=2, choices=[1, 2, 3, 4], help="the replica cut off")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-replay", action="store_true", help="anti-entropy alone")
    args = ap.parse_args()
    history = 500 if args.quick else args.history
    replay = not args.no_replay
    r = heal(history, args.cut, args.seed, replay=replay)
    plain = heal(history, args.cut, args.seed, profiled=False, replay=replay)
    for x in (r, plain):
        if not x["agreed"]:
            raise SystemExit(f"the replicas did not agree within {x['rounds']} rounds")
    prof = r["profiled_s"]
    rows: list[dict[str, Any]] = [
        {"figure": "graph: nodes / edges", "value": f"{r['nodes']} / {r['edges']}", "unit": ""},
        {"figure": "heal: hub rounds until agreed", "value": r["rounds"], "unit": ""},
        {"figure": "heal: CPU of the four replicas", "value": plain["cpu_s"], "unit": "s"},
        {
            "figure": "  of which the replica cut off, receiving",
            "value": plain["cut_cpu_s"],
            "unit": "s",
        },
        {"figure": "heal: the same under the profiler", "value": prof, "unit": "s"},
    ]
    for phase, s in r["phases"].items():
        rows.append(
            {
                "figure": f"  of which {phase} (share)",
                "value": s / prof if prof else 0.0,
                "unit": "",
            }
        )
    rows += [
        {"figure": "sync messages", "value": r["messages"], "unit": ""},
        {"figure": "sync bytes", "value": r["bytes"], "unit": "B"},
        {"figure": "hashes in summaries", "value": r["summary_hashes"], "unit": ""},
        {"figure": "replayed (own writes again)", "value": r["replay_bytes"], "unit": "B"},
    ]
    report("heal", rows, args.out)


if __name__ == "__main__":
    main()
