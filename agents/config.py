"""Layered agent configuration: defaults < TOML file < environment < ``--set`` flags.

Keys (dotted in ``--set``)::

    graph = "world"              the graph to join (a Zenoh key chunk)
    agent.id = 17                this agent's id (unique in the graph; keep it across restarts)
    agent.name = "heartbeat"     a human name (defaults to the agent kind)
    rate_hz = 10.0               how often step() runs (default: the agent kind's own)
    join_timeout = 2.0           how long to wait for a live replica at start
    alone = "create"             nobody there: "create" a new graph, "fail", or "wait" for a
                                 replica (asking every join_timeout s, until stopped)
    seed_world = ""              a world file (or packaged world name) to seed a new graph with
    anti_entropy_s = 1.0         digest exchange period
    presence_grace_s = 0.25      how long an agent's token may be gone before its node goes
    max_message_mb = 64          larger incoming messages are rejected
    max_attr_mb = 1.0            the largest attribute value (larger data: dsr.zenoh.streams)
    sample_rate_hz = 1000.0      Zenoh samples put per second before writes coalesce (a write
                                 beyond it waits at most 1/rate s; raise it for a control
                                 loop faster than that which needs every write at once)
    max_clock_drift_s = 60.0     remote stamps further ahead of this machine's clock are
                                 refused (keep the machines' clocks within it: NTP/PTP)
    pose_history_s = 5.0         the seconds of poses each RT edge keeps, for
                                 graph.rt.transform_at (0: no time bound, 8,192 poses)
    cpu_latency_us = 0           hold a PM QoS CPU latency request while running (default:
                                 none; 0 keeps idle CPUs polling, see agents.cpu_latency)
    gc_freeze_s = 10.0           freeze the heap this often, so that the collector's full
                                 passes skip the graph (0: Python's own collector; see
                                 agents.heap_freeze)
    zenoh.mode / .listen / .connect / .rendezvous / .rendezvous_ports /
        .handshake_timeout_ms / .scouting_delay_ms / .multicast / .config_file / .tls /
        .extra (Zenoh config keys: [zenoh.extra] "transport/link/tx/lease" = 30000)
    params.*                     the agent kind's own settings

Environment: ``CORTEX_GRAPH``, ``CORTEX_AGENT_ID``, ``CORTEX_AGENT_NAME``,
``CORTEX_CPU_LATENCY_US`` and the ``CORTEX_ZENOH_*`` variables of :mod:`dsr.zenoh.session`.
An unknown key - at the top, under ``agent``, under ``zenoh``, under ``params`` (checked by
the agent kind, :mod:`agents.params`) - or an unknown ``CORTEX_*`` variable is an error that
names it and the known ones.
"""

from __future__ import annotations

import copy
import json
import os
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dsr.errors import DSRError
from dsr.zenoh.session import ENV_VARIABLES, env_layer

__all__ = ["ConfigError", "load_config", "parse_set"]


class ConfigError(DSRError):
    """A configuration file, variable or flag is wrong; the message says which."""


DEFAULTS: dict[str, Any] = {
    "graph": "world",
    "agent": {"id": None, "name": None},
    "rate_hz": None,
    "join_timeout": 2.0,
    "alone": "create",
    "seed_world": "",
    "anti_entropy_s": 1.0,
    "presence_grace_s": 0.25,
    "max_message_mb": 64,
    "max_attr_mb": 1.0,
    "sample_rate_hz": 1000.0,
    "max_clock_drift_s": 60.0,
    "pose_history_s": 5.0,
    "cpu_latency_us": None,
    "gc_freeze_s": 10.0,
    "zenoh": {},
    "params": {},
}


def _merge(base: dict[str, Any], over: Mapping[str, Any], where: str) -> None:
    for k, v in over.items():
        if isinstance(v, Mapping):
            cur = base.setdefault(k, {})
            if not isinstance(cur, dict):
                raise ConfigError(f"{where}: {k!r} is a value, not a section")
            _merge(cur, v, where)
        else:
            base[k] = v


def parse_set(item: str) -> tuple[list[str], Any]:
    """``a.b=value`` -> (["a", "b"], value); the value is JSON if it parses, else a string."""
    if "=" not in item:
        raise ConfigError(f"--set expects key=value, got {item!r}")
    key, raw = item.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError(f"--set {item!r}: empty key")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return path, value


def _env_int(env: Mapping[str, str], var: str) -> int:
    try:
        return int(env[var])
    except ValueError:
        raise ConfigError(f"{var}={env[var]!r} is not an int") from None


# every CORTEX_* variable the project reads (the agents', pydsr's, the asset cache's, the
# fuzz tests'); another one is a typo, named as an error
KNOWN_ENV = ENV_VARIABLES | {
    "CORTEX_GRAPH",
    "CORTEX_AGENT_ID",
    "CORTEX_AGENT_NAME",
    "CORTEX_CPU_LATENCY_US",
    "CORTEX_JOIN_TIMEOUT",
    "CORTEX_CACHE",
    "CORTEX_FUZZ_EXAMPLES",
}
AGENT_KEYS = ("id", "name")
ALONE = ("create", "fail", "wait")


def _env_layer(env: Mapping[str, str]) -> dict[str, Any]:
    unknown = sorted(k for k in env if k.startswith("CORTEX_") and k not in KNOWN_ENV)
    if unknown:
        raise ConfigError(
            f"unknown environment variable {unknown[0]}; known: {', '.join(sorted(KNOWN_ENV))}"
        )
    out: dict[str, Any] = {}
    if "CORTEX_GRAPH" in env:
        out["graph"] = env["CORTEX_GRAPH"]
    agent: dict[str, Any] = {}
    if "CORTEX_AGENT_ID" in env:
        agent["id"] = _env_int(env, "CORTEX_AGENT_ID")
    if "CORTEX_CPU_LATENCY_US" in env:
        out["cpu_latency_us"] = _env_int(env, "CORTEX_CPU_LATENCY_US")
    if "CORTEX_AGENT_NAME" in env:
        agent["name"] = env["CORTEX_AGENT_NAME"]
    if agent:
        out["agent"] = agent
    zenoh = env_layer(env)
    if zenoh:
        out["zenoh"] = zenoh
    return out


def load_config(
    file: str | Path | None = None,
    sets: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The merged configuration; raises ConfigError naming the bad layer and key."""
    cfg = copy.deepcopy(DEFAULTS)
    if file:
        _merge(cfg, _file_layer(Path(file)), str(file))
    _merge(cfg, _env_layer(os.environ if env is None else env), "environment")
    for item in sets:
        _apply_set(cfg, item)
    _validate(cfg)
    return cfg


def _file_layer(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path}: {exc}") from None


def _apply_set(cfg: dict[str, Any], item: str) -> None:
    path, value = parse_set(item)
    node = cfg
    for p in path[:-1]:
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {item!r}: {p!r} is a value, not a section")
        node = nxt
    node[path[-1]] = value


def _validate(cfg: dict[str, Any]) -> None:
    unknown = set(cfg) - set(DEFAULTS)
    if unknown:
        raise ConfigError(
            f"unknown configuration keys {sorted(unknown)}; known: {sorted(DEFAULTS)}"
        )
    if not isinstance(cfg["agent"], dict):
        raise ConfigError(f"agent must be a section (agent.id, agent.name), got {cfg['agent']!r}")
    unknown_agent = sorted(set(cfg["agent"]) - set(AGENT_KEYS))
    if unknown_agent:
        raise ConfigError(
            f"unknown key agent.{unknown_agent[0]}; known: "
            f"{', '.join(f'agent.{k}' for k in AGENT_KEYS)}"
        )
    if cfg["alone"] not in ALONE:
        raise ConfigError(f"alone must be one of {', '.join(ALONE)}, got {cfg['alone']!r}")
    for k in (
        "rate_hz",
        "join_timeout",
        "anti_entropy_s",
        "presence_grace_s",
        "max_message_mb",
        "max_attr_mb",
        "max_clock_drift_s",
        "sample_rate_hz",
    ):
        v = cfg[k]
        if v is None and k == "rate_hz":
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or v <= 0:
            raise ConfigError(f"{k} must be a positive number, got {v!r}")
    ph = cfg["pose_history_s"]
    if isinstance(ph, bool) or not isinstance(ph, int | float) or not 0 <= ph < float("inf"):
        raise ConfigError(f"pose_history_s must be a number of seconds >= 0, got {ph!r}")
    fz = cfg["gc_freeze_s"]
    if isinstance(fz, bool) or not isinstance(fz, int | float) or fz < 0:
        raise ConfigError(f"gc_freeze_s must be a number >= 0 (seconds; 0: off), got {fz!r}")
    lat = cfg["cpu_latency_us"]
    if lat is not None and (isinstance(lat, bool) or not isinstance(lat, int) or lat < 0):
        raise ConfigError(f"cpu_latency_us must be an int >= 0 (microseconds), got {lat!r}")
    aid = cfg["agent"].get("id")
    if aid is not None and (
        isinstance(aid, bool) or not isinstance(aid, int) or not 0 <= aid < 2**32
    ):
        raise ConfigError(f"agent.id must be an int in [0, 2**32), got {aid!r}")
