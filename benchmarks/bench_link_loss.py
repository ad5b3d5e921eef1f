"""What a Zenoh link delivers while it loses packets: TCP against UDP, on namespace hosts.

    sudo .venv/bin/python benchmarks/bench_link_loss.py              # 1, 5, 30, 100 % each
    sudo .venv/bin/python benchmarks/bench_link_loss.py --loss 1 --links udp
    sudo .venv/bin/python benchmarks/bench_link_loss.py --quick      # 5 % only, shorter

Two processes on hosts of their own (network namespaces joined by a bridge, as `cortex bench
consistency` makes them; root), one Zenoh session each, as the benchmark's replicas open
them: one puts a 64-byte sample 250 times a second, the other counts what arrives. After
WARMUP_S the publisher's port on the switch drops that share of its packets both ways (an
nftables ``numgen random`` rule; 100 %: a partition) for LOSS_S, then none for AFTER_S. The
drop is the network's, never in the publisher's own stack: a drop on a host's output returns
EPERM to its sender, which no lossy network does, and Zenoh closes a UDP link on it. Per link and
loss: the share of the samples put during the loss that arrived, the longest time nothing
arrived, and how long after the loss ended the first sample put after it arrived. This is
Zenoh's link alone, without a replica: what anti-entropy has to make up for. Writes
benchmarks/results/link_loss.json.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.consistency.hosts import LINKS, NetnsHosts, netns_available
from benchmarks._common import Child, bench_args, emit, report
from dsr.zenoh.session import ZenohSettings, open_session

HERE = Path(__file__).resolve()
RATE_HZ = 250
WARMUP_S, LOSS_S, AFTER_S = 2.0, 4.0, 4.0
KEY = "cxlinkloss/samples"
LEASE_MS = 30_000  # (as the consistency benchmark's heal runs: a link outlives the faults)


def _session(listen: str | None, connect: str | None) -> Any:
    return open_session(
        ZenohSettings(
            listen=(listen,) if listen else (),
            connect=(connect,) if connect else (),
            rendezvous=None,
            extra={"transport/link/tx/lease": LEASE_MS},
        )
    )


def role_pub(endpoint: str, seconds: str) -> None:
    """Listen at ``endpoint``; once told (a line on stdin), put RATE_HZ samples a second for
    ``seconds``; then say when each was put."""
    s = _session(endpoint, None)
    pub = s.declare_publisher(KEY)
    emit({"ready": True})
    sys.stdin.readline()
    sent: list[int] = []
    t_end = time.monotonic() + float(seconds)
    period = 1.0 / RATE_HZ
    due = time.monotonic()
    while time.monotonic() < t_end:
        seq = len(sent)
        sent.append(time.monotonic_ns())
        pub.put(seq.to_bytes(8, "big") + bytes(56))
        due += period
        time.sleep(max(0.0, due - time.monotonic()))
    emit({"sent": sent})
    s.close()


def role_sub(endpoint: str, seconds: str) -> None:
    """Connect to ``endpoint``; for ``seconds`` after the first sample, note when each
    arrives; then say so."""
    s = _session(None, endpoint)
    arrived: list[tuple[int, int]] = []
    first = threading.Event()

    def on(sample: Any) -> None:
        arrived.append((int.from_bytes(sample.payload.to_bytes()[:8], "big"), time.monotonic_ns()))
        first.set()

    sub = s.declare_subscriber(KEY, on)
    emit({"ready": True})
    first.wait(30)
    time.sleep(float(seconds))
    sub.undeclare()
    emit({"arrived": arrived})
    s.close()


def cell(link: str, loss: float, loss_s: float, after_s: float) -> dict[str, Any]:
    """One run: ``loss`` % of the packets of the publisher's switch port dropped for
    ``loss_s``."""
    total = WARMUP_S + loss_s + after_s
    hosts = NetnsHosts(2, link=link)
    kids: list[Child] = []

    def on(i: int, *args: str) -> Child:  # (this script's role, on host i)
        kids.append(Child(str(HERE), *args, prefix=hosts.wrap(i, []), told=True))
        kids[-1].read(30)
        return kids[-1]

    try:
        pub = on(1, "pub", hosts.endpoint(1), str(total))
        sub = on(2, "sub", hosts.endpoint(1), str(total + 1.0))
        time.sleep(1.0)  # (the subscription reaches the publisher's session)
        pub.tell("go")
        t0 = time.monotonic_ns()
        time.sleep(WARMUP_S)
        start = time.monotonic_ns()
        hosts.loss(1, loss)
        time.sleep(loss_s)
        hosts.loss(1, 0)
        end = time.monotonic_ns()
        sent = pub.read(60)["sent"]
        arrived = dict(sub.read(60)["arrived"])
    finally:
        for k in kids:
            k.stop()
        hosts.close()
    return judge(sent, arrived, t0, start, end)


def judge(
    sent: list[int], arrived: dict[int, int], t0: int, start: int, end: int
) -> dict[str, Any]:
    """The figures of one run from when each sample was put (``sent[seq]``) and arrived."""
    stop = sent[-1]  # (the last put: arrivals after it are not looked at)

    def delivered(a: int, b: int) -> float:  # the share of the samples put in [a, b) that came
        put = [q for q, t in enumerate(sent) if a <= t < b]
        return sum(1 for q in put if q in arrived) / max(1, len(put))

    times = sorted(t for t in arrived.values() if start <= t <= stop)
    edges = [start, *times, stop]
    after = [arrived[q] for q, t in enumerate(sent) if t >= end and q in arrived]
    return {
        "delivered_before": delivered(t0, start),
        "delivered_during": delivered(start, end),
        "longest_outage_ms": max(b - a for a, b in pairwise(edges)) / 1e6,
        "resumed_after_ms": (min(after) - end) / 1e6 if after else None,
    }


def main() -> None:
    ap = bench_args(__doc__)
    ap.add_argument("--role", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--links", default=",".join(LINKS), help="tcp, udp or both (default)")
    ap.add_argument("--loss", default="1,5,30,100", help="loss percentages (default 1,5,30,100)")
    args = ap.parse_args()
    if args.role:
        {"pub": role_pub, "sub": role_sub}[args.role[0]](*args.role[1:])
        return
    why = netns_available()
    if why is not None:
        raise SystemExit(f"bench_link_loss needs namespace hosts: {why}")
    links = [x.strip() for x in args.links.split(",") if x.strip()]
    for x in links:
        if x not in LINKS:
            raise SystemExit(f"a link is one of {', '.join(LINKS)}, got {x!r}")
    try:
        losses = [5.0] if args.quick else [float(x) for x in args.loss.split(",")]
    except ValueError:
        raise SystemExit(f"--loss takes percentages like 1,5,30, got {args.loss!r}") from None
    if any(not 0 < x <= 100 for x in losses):
        raise SystemExit("a loss is in (0, 100] %")
    loss_s, after_s = (2.0, 2.0) if args.quick else (LOSS_S, AFTER_S)
    rows: list[dict[str, Any]] = []
    for link in links:
        for loss in losses:
            print(f"{link}, {loss:g} % loss for {loss_s:g} s ...", flush=True)
            r = cell(link, loss, loss_s, after_s)
            name, resumed = f"{link}, {loss:g} % loss", r["resumed_after_ms"]
            for label, key, unit in (
                ("delivered before it", "delivered_before", ""),
                ("delivered during it", "delivered_during", ""),
                ("longest outage", "longest_outage_ms", "ms"),
            ):
                rows.append({"figure": f"{name}: {label}", "value": r[key], "unit": unit})
            rows.append(
                {
                    "figure": f"{name}: first sample put after it, arrived after",
                    "value": "never" if resumed is None else resumed,
                    "unit": "" if resumed is None else "ms",
                }
            )
    report("link_loss", rows, args.out)


if __name__ == "__main__":
    main()
