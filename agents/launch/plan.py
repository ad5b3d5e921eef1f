"""What one host of a launch file runs: its router and its agents, as command lines."""

from __future__ import annotations

import sys

from agents.launch.model import AgentSpec, Launch
from agents.launch.supervise import Child

__all__ = ["agent_argv", "host_children", "router_argv"]


def _cortex() -> list[str]:
    return [sys.executable, "-m", "agents.cli"]


def router_argv(launch: Launch, host: str) -> list[str]:
    """``cortex router`` for ``host`` (which must run one)."""
    router = launch.hosts[host].router
    if router is None:
        raise ValueError(f"host {host!r} runs no router")
    argv = [*_cortex(), "router"]
    for ep in router.listen:
        argv += ["--listen", ep]
    for ep in router.connect:
        argv += ["--connect", ep]
    tls = launch.tls_for(host)
    if tls is not None:
        argv += ["--tls-ca", tls.ca, "--tls-cert", tls.cert, "--tls-key", tls.key]
    if launch.write_rights:
        argv += ["--access-from", str(launch.path.resolve())]
        if not router.audit:
            argv.append("--no-audit")
    return argv


def agent_argv(launch: Launch, agent: AgentSpec) -> list[str]:
    """``cortex agent run`` for ``agent``, with the launch file's settings over its config."""
    argv = [*_cortex(), "agent", "run", agent.kind, "--id", str(agent.id)]
    if agent.config is not None:
        argv += ["--config", str(agent.config)]
    for item in launch.agent_sets(agent):
        argv += ["--set", item]
    return argv


def host_children(launch: Launch, host: str) -> list[Child]:
    """The processes of ``host`` in their start order (the router first, ready before the
    agents start)."""
    out = []
    if launch.hosts[host].router is not None:
        out.append(Child(f"{host}-router", tuple(router_argv(launch, host)), wait_ready=True))
    for a in launch.on(host):
        out.append(Child(a.name, tuple(agent_argv(launch, a)), restart=a.restart))
    return out
