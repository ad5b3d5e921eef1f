"""Launch files: a lab's hosts, their Zenoh roles and agents; supervision; systemd units."""

from agents.launch.check import load_launch
from agents.launch.model import AgentSpec, HostSpec, Launch, LaunchError, Problem, RouterSpec

__all__ = ["AgentSpec", "HostSpec", "Launch", "LaunchError", "Problem", "RouterSpec", "load_launch"]
