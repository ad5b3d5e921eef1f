"""A launch file: which hosts a lab has, how each reaches the graph, which agents it runs.

A TOML file (examples in ``deploy/launch/``)::

    graph = "lab"                          # the graph every agent joins

    [tls]                                  # optional: TLS with mutual authentication on
    dir = "tls"                            #   every link; ca.crt and NAME.crt + NAME.key of
                                           #   each router (NAME: its host) and each agent
                                           #   (NAME: the agent's name), from `cortex certs`
    write_rights = true                    # routers let each agent write only as itself
    readers = ["viewer"]                   # certificates that may only read the graph
    writers = { operator = 90 }            # tools' certificates and the agent id they use

    [supervise]                            # optional; the defaults
    backoff_s = 0.5                        # the first wait after a fast crash, doubling
    backoff_max_s = 10.0
    give_up_after = 5                      # fast crashes in a row, then the child is left down
    fast_s = 10.0                          # a crash this soon after its start is "fast"
    stop_deadline_s = 5.0                  # SIGTERM, then SIGKILL after this

    [hosts.robot-pc]
    addresses = ["192.168.1.10"]           # what the other hosts dial it by
    router = { listen = ["tls/192.168.1.10:7447"], connect = [] }
                                           # (and audit = false: under write rights, do not
                                           #  log each message the router refuses)

    [hosts.workstation]
    addresses = ["192.168.1.20"]
    connect = ["tls/192.168.1.10:7447"]    # its agents dial these (a router, or peers)
    mode = "peer"                          # or "client"; a host with a router: clients of it

    [[agents]]
    host = "robot-pc"
    kind = "arm-controller"                # see `cortex agent list`
    id = 2                                 # unique in the lab; kept across restarts
    name = "arm-controller"                # default: the kind (unique in the lab)
    config = "../pipeline/arm-controller.toml"   # optional, from this file's directory
    restart = "on-failure"                 # "always", "never"
    rate_hz = 30.0                         # any top-level agent setting (agents.config)
    params = { driver = "sim" }            # the kind's own settings

A host with neither a router nor endpoints runs its agents on zero-config loopback (one
machine; ``rendezvous = "tcp/127.0.0.1:PORT"`` moves the port range they meet at). The
agents' Zenoh settings come from the launch file alone: an agent config file it names may
not hold a ``[zenoh]`` section, another graph or another agent id.

:func:`agents.launch.check.load_launch` reads and checks a file; every problem is one
:class:`Problem`, with the file's line where it can be found, and :class:`LaunchError`
carries them all.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.config import DEFAULTS, load_config
from dsr.errors import DSRError
from dsr.zenoh.session import TlsFiles

__all__ = [
    "Access",
    "AgentSpec",
    "HostSpec",
    "Launch",
    "LaunchError",
    "Problem",
    "RouterSpec",
    "Supervision",
]

TOP_KEYS = ("graph", "tls", "supervise", "hosts", "agents")
HOST_KEYS = ("addresses", "router", "connect", "listen", "mode", "rendezvous")
ROUTER_KEYS = ("listen", "connect", "audit")
TLS_KEYS = ("dir", "write_rights", "readers", "writers")
RESTART = ("on-failure", "always", "never")
AGENT_OWN_KEYS = ("host", "kind", "id", "name", "config", "restart")
# the agent settings a launch entry may give (graph, agent and zenoh are the launch file's)
AGENT_SETTINGS = tuple(k for k in DEFAULTS if k not in ("graph", "agent", "zenoh"))
ANY_ADDR = ("0.0.0.0", "[::]", "::")
LOCAL = ("127.0.0.1", "localhost", "[::1]")


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a launch file, at ``line`` (1-based) when it is known."""

    path: str
    message: str
    line: int | None = None

    def __str__(self) -> str:
        at = f"{self.path}:{self.line}" if self.line else self.path
        return f"{at}: {self.message}"


class LaunchError(DSRError):
    """A launch file is wrong; :attr:`problems` names each thing, the message all of them."""

    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


@dataclass(frozen=True)
class Supervision:
    backoff_s: float = 0.5
    backoff_max_s: float = 10.0
    give_up_after: int = 5
    fast_s: float = 10.0
    stop_deadline_s: float = 5.0


@dataclass(frozen=True)
class RouterSpec:
    listen: tuple[str, ...]
    connect: tuple[str, ...] = ()
    audit: bool = True
    """Under write rights: log each message the router's access control refuses."""


@dataclass(frozen=True)
class HostSpec:
    name: str
    addresses: tuple[str, ...] = ()
    router: RouterSpec | None = None
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str = "peer"
    rendezvous: str | None = None
    """Zero-config on this host's loopback from this port on (no router, no endpoints)."""


@dataclass(frozen=True)
class AgentSpec:
    host: str
    kind: str
    id: int
    name: str
    config: Path | None = None
    restart: str = "on-failure"
    settings: Mapping[str, Any] = field(default_factory=dict)
    """Top-level agent settings and ``params``, as the launch entry gives them."""


@dataclass(frozen=True)
class Access:
    """Who may do what, by certificate name (``[tls]`` of a launch file): each agent writes
    only as itself (``write_rights``); ``readers`` only read; ``writers`` are certificates of
    the lab's tools (`cortex mission set`, ...) that write as the agent id given."""

    write_rights: bool = True
    readers: tuple[str, ...] = ()
    writers: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Launch:
    path: Path
    graph: str
    hosts: Mapping[str, HostSpec]
    agents: tuple[AgentSpec, ...]
    tls_dir: Path | None = None
    supervise: Supervision = Supervision()
    access: Access = Access()

    @property
    def write_rights(self) -> bool:
        """Whether the lab's routers enforce per-certificate write rights (TLS, and not
        turned off)."""
        return self.tls_dir is not None and self.access.write_rights

    def on(self, host: str) -> list[AgentSpec]:
        """The agents host ``host`` runs."""
        return [a for a in self.agents if a.host == host]

    def tls_for(self, name: str) -> TlsFiles | None:
        """The TLS files of router or agent ``name`` (None without ``[tls]``)."""
        if self.tls_dir is None:
            return None
        d = self.tls_dir
        return TlsFiles(str(d / "ca.crt"), str(d / f"{name}.crt"), str(d / f"{name}.key"))

    def zenoh_for(self, agent: AgentSpec) -> dict[str, Any]:
        """The ``zenoh`` section an agent of this launch runs with."""
        host = self.hosts[agent.host]
        out: dict[str, Any] = {}
        if host.router is not None:
            out = {"mode": "client", "connect": [_local(ep, host) for ep in host.router.listen]}
        elif host.connect or host.listen:
            out = {"mode": host.mode, "connect": list(host.connect), "listen": list(host.listen)}
        if out:
            out["rendezvous"] = ""
        elif host.rendezvous:
            out["rendezvous"] = host.rendezvous
        tls = self.tls_for(agent.name)
        if tls is not None:
            out["tls"] = {"ca": tls.ca, "cert": tls.cert, "key": tls.key}
        return out

    def agent_sets(self, agent: AgentSpec) -> list[str]:
        """The ``--set`` items that give an agent its launch settings (over its config file)."""
        sets = [f"graph={json.dumps(self.graph)}", f"agent.name={json.dumps(agent.name)}"]
        if "alone" not in agent.settings and "seed_world" not in agent.settings:
            sets.append('alone="wait"')  # in a lab the graph's keeper seeds it, others wait
        sets += [f"{k}={json.dumps(v)}" for k, v in _flat(agent.settings)]
        sets += [f"zenoh.{k}={json.dumps(v)}" for k, v in _flat(self.zenoh_for(agent))]
        return sets

    def agent_config(self, agent: AgentSpec) -> dict[str, Any]:
        """The merged configuration the agent runs with (checked as ``cortex agent run``)."""
        cfg = load_config(agent.config, self.agent_sets(agent), env={})
        cfg["agent"]["id"] = agent.id
        return cfg


def _flat(m: Mapping[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    for k, v in m.items():
        if isinstance(v, Mapping) and v:
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _local(endpoint: str, host: HostSpec) -> str:
    """How a host's own agents dial its router's listening endpoint."""
    proto, _, rest = endpoint.partition("/")
    addr, _, port = rest.rpartition(":")
    if addr in ANY_ADDR:
        addr = host.addresses[0] if host.addresses else "127.0.0.1"
    return f"{proto}/{addr}:{port}"
