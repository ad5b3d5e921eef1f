"""Write rights per certificate: the Zenoh access control a lab's routers enforce.

Built from a launch file with ``[tls]``: every link then carries a certificate whose common
name is a router's host or an agent's name (``cortex certs issue CA NAME``), and a router
that applies these rules lets each link do only what its certificate may:

- every agent and reader may subscribe, query and watch liveliness anywhere in the graph;
- agent N (the certificate of the agent the launch file gives id N) may put only on its own
  keys - ``P/G/all/N`` (its deltas, digests and HELLOs) and ``P/G/to/*/N`` (what it sends one
  peer) - declare only its own liveliness token ``P/G/alive/N`` and snapshot queryable
  ``P/G/snapshot/N``, and reply only there; streams (``P/G/stream/**``, camera frames) are
  open to every agent;
- a reader (``[tls] readers``) nothing but reads;
- another router of the lab (a backbone link) relays everything;
- anything else is denied (``default_permission = "deny"``), and what a router forwards to
  its links (egress) is not filtered again.

A replica checks the rest itself: a message's sender must be the agent its key names
(:mod:`dsr.zenoh.framing`), and a live delta may carry only its sender's own writes
(:meth:`dsr.graph.Graph`), so an agent's id is bound to its certificate for everything it
writes live. What the rules cannot bound: entries relayed by anti-entropy (a summary's ops)
or a snapshot carry other agents' writes by nature, so an agent with a valid certificate can
still answer a peer that asked it with forged entries of others (see deploy/README.md).
"""

from __future__ import annotations

from typing import Any

from agents.launch.model import Launch
from dsr.zenoh.keys import GraphKeys

__all__ = ["READ", "access_control"]

READ = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")
"""What every certificate of the lab may send (ingress at a router): subscribe and ask."""
_ALL = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


def _own(keys: GraphKeys, agent: int) -> list[dict[str, Any]]:
    """The rules of agent ``agent``'s own keys."""
    rid = f"agent-{agent}"
    return [
        {
            "id": f"{rid}-put",
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.all(agent), keys.from_agent(agent), keys.streams],
        },
        {
            "id": f"{rid}-token",
            "messages": ["liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.alive(agent)],
        },
        {
            "id": f"{rid}-snapshot",
            "messages": ["declare_queryable", "reply"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.snapshot(agent)],
        },
    ]


def access_control(launch: Launch) -> dict[str, Any]:
    """The ``access_control`` section of a Zenoh config for every router of ``launch``."""
    keys = GraphKeys(launch.graph)
    graph = f"{keys.base}/**"
    rules: list[dict[str, Any]] = [
        {"id": "read", "messages": list(READ), "flows": ["ingress"], "permission": "allow",
         "key_exprs": [graph]},
        {"id": "deliver", "messages": list(_ALL), "flows": ["egress"], "permission": "allow",
         "key_exprs": [graph]},
        {"id": "relay", "messages": list(_ALL), "flows": ["ingress"], "permission": "allow",
         "key_exprs": [graph]},
    ]  # fmt: skip
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    writers = {a.name: a.id for a in launch.agents} | dict(launch.access.writers)
    for name, agent in sorted(writers.items(), key=lambda kv: kv[1]):
        rules += _own(keys, agent)
        subjects.append({"id": f"cert-{name}", "cert_common_names": [name]})
        own = [f"agent-{agent}-put", f"agent-{agent}-token", f"agent-{agent}-snapshot"]
        policies.append({"rules": ["read", "deliver", *own], "subjects": [f"cert-{name}"]})
    for name in launch.access.readers:
        subjects.append({"id": f"cert-{name}", "cert_common_names": [name]})
        policies.append({"rules": ["read", "deliver"], "subjects": [f"cert-{name}"]})
    routers = sorted(h for h, spec in launch.hosts.items() if spec.router is not None)
    if routers:
        subjects.append({"id": "routers", "cert_common_names": routers})
        policies.append({"rules": ["read", "deliver", "relay"], "subjects": ["routers"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
