"""Where the benchmark's replicas run: each on a host of its own, or all on loopback.

:class:`NetnsHosts` (root on Linux, iproute2 and nftables): one network namespace per replica,
each joined by a veth pair to a bridge in a switch namespace of the run's own, so that every
fault is a real network fault: a partition is an nftables rule set on the switch (it drops what
crosses between the sides, and starts and heals at one instant for every host), packet loss an
nftables rule on the host's port of the switch (``numgen random`` drops: this kernel has no
netem; never in the host itself, whose sender would be told), a bandwidth limit a tbf qdisc
on both ends of the host's link. Everything the run creates is named after its process id
(``cxb<pid>...``) and removed by :meth:`NetnsHosts.close`; what a run killed with SIGKILL
left behind is swept by the next run (its pid is dead).

:class:`LoopbackHosts`: every replica on 127.0.0.1 with a port of its own; the faults that
need namespaces are refused with :class:`Unsupported` (the schedule reports them skipped).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence

from dsr.zenoh.ports import free_port

__all__ = [
    "LINKS",
    "Hosts",
    "LoopbackHosts",
    "NetnsHosts",
    "Unsupported",
    "leftovers",
    "netns_available",
    "own_prefix",
    "sweep",
]

LINKS = ("tcp", "udp")
SUBNET = "10.231.0"
PORT = 7447
_PREFIX = "cxb"


class Unsupported(Exception):
    """A fault this topology cannot make (namespaces are needed)."""


def _run(argv: Sequence[str], stdin: str | None = None) -> str:
    p = subprocess.run(
        list(argv), input=stdin, capture_output=True, text=True, timeout=20, check=False
    )
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({p.returncode}): {p.stderr.strip()}")
    return p.stdout


def netns_available() -> str | None:
    """None if namespace hosts can be made here, else why not."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "nft", "tc"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (iproute2, nftables)"
    return None


class Hosts:
    """The hosts of one run. Replica ``i`` (1-based) runs on host ``i``; with ``router``, a
    Zenoh router runs on host 0 and the replicas are its clients (every message goes through
    it), else the replicas are peers that each listen on :meth:`endpoint`, a full mesh.
    :meth:`wrap` prefixes a host's command lines. ``link``: the Zenoh link protocol of the
    endpoints, ``tcp`` or ``udp``."""

    namespaced = False

    def __init__(self, n: int, router: bool = False, link: str = "tcp") -> None:
        if link not in LINKS:
            raise ValueError(f"a link is one of {', '.join(LINKS)}, got {link!r}")
        self.n = n
        self.router = router
        self.link = link

    @property
    def hosts(self) -> list[int]:
        return list(range(0 if self.router else 1, self.n + 1))

    def endpoint(self, i: int) -> str:
        raise NotImplementedError

    def mode(self, i: int) -> str:
        return "client" if self.router else "peer"

    def listen(self, i: int) -> list[str]:
        return [] if self.router else [self.endpoint(i)]

    def connect(self, i: int) -> list[str]:
        """A peer connects to the peers numbered below it, and they accept: one side of a
        pair dials (both dialling at once after a partition healed left Zenoh peers that
        never saw each other's declarations again, with a 1 s lease)."""
        if self.router:
            return [self.endpoint(0)]
        return [self.endpoint(j) for j in range(1, i)]

    def wrap(self, i: int, argv: list[str]) -> list[str]:
        return argv

    def partition(self, groups: Sequence[set[int]]) -> None:
        """Cut every link between replicas of different groups (the replicas no group names
        form one more group: ``[{1}]`` cuts replica 1 off from the rest)."""
        raise Unsupported("a partition needs network namespaces")

    def heal(self) -> None:
        raise Unsupported("a partition needs network namespaces")

    def loss(self, i: int, percent: float) -> None:
        raise Unsupported("packet loss needs network namespaces")

    def bandwidth(self, i: int, rate: str | None) -> None:
        raise Unsupported("a bandwidth limit needs network namespaces")

    def wire_bytes(self) -> dict[int, int]:
        """Bytes each host sent on its link (what crossed the wire, headers included)."""
        return {}

    def close(self) -> None:
        pass


class LoopbackHosts(Hosts):
    def __init__(self, n: int, router: bool = False, link: str = "tcp") -> None:
        super().__init__(n, router, link)
        self.ports = {i: free_port() for i in self.hosts}

    def endpoint(self, i: int) -> str:
        return f"{self.link}/127.0.0.1:{self.ports[i]}"


class NetnsHosts(Hosts):
    namespaced = True

    def __init__(
        self,
        n: int,
        router: bool = False,
        sysctl: Mapping[str, str] | None = None,
        link: str = "tcp",
    ) -> None:
        super().__init__(n, router, link)
        self.sysctl = dict(sysctl or {})
        sweep()
        self.tag = own_prefix()
        self.switch = f"{self.tag}sw"
        self.made: list[str] = []
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def ns(self, i: int) -> str:
        return f"{self.tag}h{i}"

    def _build(self) -> None:
        sw = self.switch
        _run(["ip", "netns", "add", sw])
        self.made.append(sw)
        _run(["ip", "-n", sw, "link", "add", "br0", "type", "bridge"])
        _run(["ip", "-n", sw, "link", "set", "br0", "up"])
        # partitions are the switch's: one rule set, so that a partition starts and heals at
        # one instant for every host, as a cable pulled or a switch port downed does
        _run(
            ["ip", "netns", "exec", sw, "nft", "-f", "-"],
            "add table bridge cxpart\n"
            "add chain bridge cxpart forward { type filter hook forward priority 0; "
            "policy accept; }\n"
            # so is packet loss: a host's port drops a share of what crosses it, either way
            "add table bridge cxloss\n",
        )
        for i in self.hosts:
            h = self.ns(i)
            _run(["ip", "netns", "add", h])
            self.made.append(h)
            _run(
                [
                    "ip",
                    "-n",
                    sw,
                    "link",
                    "add",
                    f"p{i}",
                    "type",
                    "veth",
                    "peer",
                    "name",
                    "eth0",
                    "netns",
                    h,
                ]
            )
            _run(["ip", "-n", sw, "link", "set", f"p{i}", "master", "br0", "up"])
            _run(["ip", "-n", h, "addr", "add", f"{_addr(i)}/24", "dev", "eth0"])
            _run(["ip", "-n", h, "link", "set", "eth0", "up"])
            _run(["ip", "-n", h, "link", "set", "lo", "up"])
            self._switch_nft(
                f"add chain bridge cxloss p{i} {{ type filter hook forward priority 1; "
                "policy accept; }\n"
            )
            for key, value in self.sysctl.items():  # (the host's own kernel settings)
                _run(["ip", "netns", "exec", h, "sysctl", "-q", "-w", f"{key}={value}"])

    def endpoint(self, i: int) -> str:
        return f"{self.link}/{_addr(i)}:{PORT}"

    def wrap(self, i: int, argv: list[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns(i), *argv]

    def partition(self, groups: Sequence[set[int]]) -> None:
        group_of = {r: k for k, g in enumerate(groups) for r in g}
        script = "flush table bridge cxpart\n"
        for i in self.hosts:
            far = [
                _addr(j)
                for j in self.hosts
                if j != i and group_of.get(j, -1) != group_of.get(i, -1)
            ]
            if far:
                # the switch drops what crosses, as a network that lost it would: a sender's
                # own stack is not told (a drop on output returns EPERM to it, which no real
                # partition does, and Zenoh closes a UDP link on it)
                script += (
                    f"add rule bridge cxpart forward ip saddr {_addr(i)} "
                    f"ip daddr {{ {', '.join(far)} }} drop\n"
                )
        self._switch_nft(script)

    def heal(self) -> None:
        self._switch_nft("flush table bridge cxpart\n")

    def _switch_nft(self, script: str) -> None:
        _run(["ip", "netns", "exec", self.switch, "nft", "-f", "-"], script)

    def loss(self, i: int, percent: float) -> None:
        """Host ``i``'s port on the switch drops ``percent`` % of what it carries, each way
        (0: none). On the switch, not in the host: a drop in the host's own output chain
        returns EPERM to the sender, which no lossy network does, and Zenoh closes a UDP link
        on it (the link then carries nothing until the loss ends)."""
        script = f"flush chain bridge cxloss p{i}\n"
        if percent > 0:
            # (in hundredths of a percent; all of them: no draw, nft takes no "< 10000" there)
            n = max(1, min(10_000, round(percent * 100)))
            drop = "drop" if n == 10_000 else f"numgen random mod 10000 < {n} drop"
            for way in ("iifname", "oifname"):
                script += f'add rule bridge cxloss p{i} {way} "p{i}" {drop}\n'
        self._switch_nft(script)

    def bandwidth(self, i: int, rate: str | None) -> None:
        for ns, dev in ((self.ns(i), "eth0"), (self.switch, f"p{i}")):
            if rate is None:
                subprocess.run(
                    ["ip", "netns", "exec", ns, "tc", "qdisc", "del", "dev", dev, "root"],
                    capture_output=True,
                    timeout=10,
                    check=False,
                )
            else:
                _run(
                    [
                        "ip",
                        "netns",
                        "exec",
                        ns,
                        "tc",
                        "qdisc",
                        "replace",
                        "dev",
                        dev,
                        "root",
                        "tbf",
                        "rate",
                        rate,
                        "burst",
                        "32kbit",
                        "latency",
                        "400ms",
                    ]
                )

    def wire_bytes(self) -> dict[int, int]:
        """From the switch side: what port ``p{i}`` received is what host ``i`` sent."""
        try:
            links = json.loads(_run(["ip", "-n", self.switch, "-s", "-j", "link", "show"]))
        except (RuntimeError, ValueError, subprocess.TimeoutExpired):
            return {}
        out: dict[int, int] = {}
        for link in links:
            m = re.fullmatch(r"p(\d+)", str(link.get("ifname", "")).split("@")[0])
            if m:
                out[int(m.group(1))] = int(link.get("stats64", {}).get("rx", {}).get("bytes", 0))
        return out

    def close(self) -> None:
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20, check=False)
        self.made.clear()


def _addr(i: int) -> str:
    """Host ``i``'s address (the router's, host 0, is .100)."""
    return f"{SUBNET}.{i or 100}"


def own_prefix() -> str:
    """The prefix of this process's namespaces (``cxb<pid>``)."""
    return f"{_PREFIX}{os.getpid()}"


def leftovers() -> list[str]:
    """Namespaces of benchmark runs (this process's included)."""
    if shutil.which("ip") is None:
        return []
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=False)
    return [ln.split()[0] for ln in out.stdout.splitlines() if ln.startswith(_PREFIX)]


def sweep() -> list[str]:
    """Delete the namespaces of runs whose process is gone; the names deleted."""
    gone = []
    for ns in leftovers():
        m = re.match(rf"{_PREFIX}(\d+)", ns)
        if m and not os.path.exists(f"/proc/{m.group(1)}"):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20, check=False)
            gone.append(ns)
    return gone
