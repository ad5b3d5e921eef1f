"""systemd units for one host of a launch file (``cortex launch FILE --host H --systemd DIR``).

One service per router and agent, and a target that groups them:
``cortex-GRAPH-HOST.target``, ``cortex-GRAPH-HOST-router.service``,
``cortex-GRAPH-AGENT.service``. Each service runs the same command line ``cortex launch``
would (the same Python, absolute paths), with ``Restart=on-failure`` (or the agent's own
policy), systemd's rate limit standing for the launch file's give-up rule
(``StartLimitBurst`` = ``give_up_after`` within ``give_up_after`` x ``fast_s``), and
``TimeoutStopSec`` = ``stop_deadline_s`` (SIGTERM, then SIGKILL). Agents start after the
host's router and stop before it. Install with::

    cp DIR/* /etc/systemd/system/ && systemctl daemon-reload
    systemctl enable --now cortex-GRAPH-HOST.target
"""

from __future__ import annotations

from pathlib import Path

from agents.launch.model import Launch
from agents.launch.plan import host_children

__all__ = ["quote", "unit_files", "write_units"]

_RESTART = {"on-failure": "on-failure", "always": "always", "never": "no"}


def quote(arg: str) -> str:
    """One argument of an ``ExecStart=`` line: double-quoted, with systemd's escapes."""
    body = arg.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%").replace("$", "$$")
    return f'"{body}"'


def unit_files(launch: Launch, host: str) -> dict[str, str]:
    """File name -> contents of the units of ``host``."""
    base = f"cortex-{launch.graph}-{host}"
    target = f"{base}.target"
    sup = launch.supervise
    children = host_children(launch, host)
    router_unit = f"{base}-router.service"
    out: dict[str, str] = {}
    names = []
    for child in children:
        is_router = child.wait_ready
        unit = router_unit if is_router else f"cortex-{launch.graph}-{child.name}.service"
        names.append(unit)
        after = "network-online.target" + ("" if is_router else f" {router_unit}")
        has_router = any(c.wait_ready for c in children)
        what = "Zenoh router" if is_router else "agent"
        lines = [
            "[Unit]",
            f"Description=CORTEX {what} {child.name} of graph {launch.graph} on {host}",
            f"After={after if has_router else 'network-online.target'}",
            "Wants=network-online.target",
            *([f"Wants={router_unit}"] if has_router and not is_router else []),
            f"PartOf={target}",
            f"StartLimitIntervalSec={max(1, round(sup.give_up_after * sup.fast_s))}",
            f"StartLimitBurst={sup.give_up_after}",
            "",
            "[Service]",
            "Type=simple",
            "ExecStart=" + " ".join(quote(a) for a in child.argv),
            f"WorkingDirectory={launch.path.resolve().parent}",
            "Environment=PYTHONUNBUFFERED=1",
            f"Restart={_RESTART[child.restart]}",
            f"RestartSec={sup.backoff_s:g}",
            "KillSignal=SIGTERM",
            f"TimeoutStopSec={sup.stop_deadline_s:g}",
            "",
            "[Install]",
            f"WantedBy={target}",
            "",
        ]
        out[unit] = "\n".join(lines)
    out[target] = "\n".join(
        [
            "[Unit]",
            f"Description=CORTEX graph {launch.graph}: every process of host {host}",
            f"Wants={' '.join(names)}",
            "",
            "[Install]",
            "WantedBy=multi-user.target",
            "",
        ]
    )
    return out


def write_units(launch: Launch, host: str, directory: str | Path) -> list[Path]:
    """Write the units of ``host`` into ``directory`` (made if missing); the files written."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in unit_files(launch, host).items():
        path = d / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written
