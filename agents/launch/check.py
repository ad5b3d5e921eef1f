"""Reading a launch file and naming exactly what is wrong with it (``cortex launch --check``).

Every problem found is reported, not only the first: unknown keys (at every level), agents on
hosts the file does not declare, unknown agent kinds, duplicate agent ids or names, endpoints
that no host listens on (or with another protocol than the listener's), links that are not TLS
in a TLS lab, missing certificates and agent config files, and whatever the agent's own
configuration refuses (a bad setting, an unknown ``params`` key of its kind). Lines are the
file's where they can be found: the TOML library's for a syntax error, the key's or its
table's otherwise.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import fields
from functools import partial
from pathlib import Path
from typing import Any

from agents.config import ConfigError
from agents.launch.model import (
    AGENT_OWN_KEYS,
    AGENT_SETTINGS,
    ANY_ADDR,
    HOST_KEYS,
    LOCAL,
    RESTART,
    ROUTER_KEYS,
    TLS_KEYS,
    TOP_KEYS,
    Access,
    AgentSpec,
    HostSpec,
    Launch,
    LaunchError,
    Problem,
    RouterSpec,
    Supervision,
)
from dsr.errors import DSRError
from dsr.zenoh.session import ZenohSettings, ZenohSetupError, check_settings

__all__ = ["load_launch"]

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,62}$")
_GRAPH = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def load_launch(path: str | Path, *, host: str | None = None, files: bool = True) -> Launch:
    """Read and check a launch file; LaunchError lists every problem found.

    ``host``: the host this machine is (an unknown one is a problem). ``files``: check that
    the files the launch names exist - certificates and agent configs, of ``host`` only when
    it is given (each machine holds its own certificates).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LaunchError([Problem(str(p), "no such launch file")]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        raise LaunchError([Problem(str(p), f"not TOML: {exc}", int(m[1]) if m else None)]) from None
    ck = _Checker(p, text)
    launch = ck.launch(data)
    if launch is not None:
        if host is not None and host not in launch.hosts:
            ck.bad(f"--host {host!r} is not a host of this file; hosts: {', '.join(launch.hosts)}")
        ck.links(launch)
        if files:
            ck.files(launch, host)
        for a in launch.agents:
            ck.settings(launch, a)
    if ck.problems or launch is None:
        raise LaunchError(ck.problems or [Problem(str(p), "nothing to launch")])
    return launch


class _Lines:
    """Best-effort line numbers of tables and keys (tomllib gives none for values)."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        self.headers: list[tuple[int, str]] = []
        for i, ln in enumerate(self.lines, 1):
            s = ln.split("#", 1)[0].strip()
            if s.startswith("["):
                self.headers.append((i, s.strip("[] ").replace('"', "").replace(" ", "")))

    def table(self, name: str, nth: int = 0) -> int | None:
        hits = [i for i, h in self.headers if h == name]
        return hits[nth] if nth < len(hits) else None

    def key(self, table: str | None, key: str, nth: int = 0) -> int | None:
        """The line of ``key = ...`` (or ``key.x = ...``) in the ``nth`` table ``table``
        (None: the top of the file), else that table's header line."""
        start = 0 if table is None else self.table(table, nth)
        if start is None:
            return None
        pat = re.compile(rf'^\s*"?{re.escape(key)}"?\s*[.=]')
        for ln_no in range(start + 1, len(self.lines) + 1):
            ln = self.lines[ln_no - 1]
            if ln.lstrip().startswith("["):
                break
            if pat.match(ln):
                return ln_no
        return start or None


class _Checker:
    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.base = path.parent.resolve()
        self.at = _Lines(text)
        self.problems: list[Problem] = []
        self.entry: dict[str, int] = {}  # agent name -> its index among [[agents]]

    def bad(self, message: str, line: int | None = None) -> None:
        self.problems.append(Problem(str(self.path), message, line))

    def unknown(
        self,
        m: Mapping[str, Any],
        known: Iterable[str],
        what: str,
        line: Callable[[str], int | None],
    ) -> None:
        known = tuple(known)
        for k in m:
            if k not in known:
                self.bad(f"{what}: unknown key {k!r}; known: {', '.join(known)}", line(k))

    def endpoints(self, v: Any, what: str, line: int | None) -> tuple[str, ...]:
        if v is None:
            return ()
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            self.bad(f"{what} must be a list of endpoints like tcp/HOST:PORT, got {v!r}", line)
            return ()
        for ep in v:
            try:
                _split(ep)
            except ValueError as exc:
                self.bad(f"{what}: {exc}", line)
                return ()
        return tuple(v)

    # --- the file's parts ------------------------------------------------------------------

    def launch(self, data: Mapping[str, Any]) -> Launch | None:
        self.unknown(data, TOP_KEYS, "the top", lambda k: self.at.key(None, k))
        graph = data.get("graph", "world")
        if not isinstance(graph, str) or not _GRAPH.match(graph):
            self.bad(
                f"graph must be a name of letters, digits, '_', '.' or '-', got {graph!r}",
                self.at.key(None, "graph"),
            )
        hosts = self.hosts(data.get("hosts"))
        agents = self.agents(data.get("agents"), hosts)
        tls_dir = self.tls(data.get("tls"))
        access = self.access(data.get("tls"), agents)
        sup = self.supervise(data.get("supervise"))
        if not hosts or not agents:
            return None
        return Launch(self.path, str(graph), hosts, tuple(agents), tls_dir, sup, access)

    def hosts(self, raw: Any) -> dict[str, HostSpec]:
        if raw is None:
            self.bad("no [hosts.NAME] table: a launch file names at least one host")
            return {}
        if not isinstance(raw, Mapping):
            self.bad(f"hosts must be tables [hosts.NAME], got {raw!r}", self.at.key(None, "hosts"))
            return {}
        out: dict[str, HostSpec] = {}
        for name, h in raw.items():
            table = f"hosts.{name}"
            line = self.at.table(table) or self.at.key("hosts", name)
            if not _NAME.match(name):
                self.bad(f"host name {name!r}: letters, digits, '_', '.' or '-'", line)
            if not isinstance(h, Mapping):
                self.bad(f"host {name!r} must be a table", line)
                continue
            self.unknown(h, HOST_KEYS, f"host {name!r}", partial(self.at.key, table))
            router = self.router(name, h.get("router"))
            mode = h.get("mode", "peer")
            if mode not in ("peer", "client"):
                self.bad(
                    f"host {name!r}: mode must be 'peer' or 'client', got {mode!r}",
                    self.at.key(table, "mode"),
                )
            addrs = h.get("addresses", [])
            if not isinstance(addrs, list) or not all(isinstance(a, str) for a in addrs):
                self.bad(
                    f"host {name!r}: addresses must be a list of names or IPs",
                    self.at.key(table, "addresses"),
                )
                addrs = []
            conn = self.endpoints(
                h.get("connect"), f"host {name!r} connect", self.at.key(table, "connect")
            )
            listen = self.endpoints(
                h.get("listen"), f"host {name!r} listen", self.at.key(table, "listen")
            )
            if router is not None and (conn or listen):
                self.bad(
                    f"host {name!r} runs a router: its agents are the router's clients, so "
                    "it takes no connect or listen of its own (the router's are in router.*)",
                    self.at.key(table, "connect" if conn else "listen"),
                )
            if mode == "client" and not conn and router is None:
                self.bad(f"host {name!r}: a client host connects somewhere (connect = [...])", line)
            rdv = h.get("rendezvous")
            if rdv is not None:
                try:
                    ZenohSettings(rendezvous=rdv)
                except ZenohSetupError as exc:
                    self.bad(f"host {name!r}: {exc}", self.at.key(table, "rendezvous"))
                if router is not None or conn or listen:
                    self.bad(
                        f"host {name!r}: rendezvous is for a host without a router or endpoints",
                        self.at.key(table, "rendezvous"),
                    )
            out[name] = HostSpec(name, tuple(addrs), router, conn, listen, str(mode), rdv)
        return out

    def router(self, name: str, r: Any) -> RouterSpec | None:
        if r is None:
            return None
        table = f"hosts.{name}"
        rline = self.at.key(table, "router") or self.at.table(f"{table}.router")
        if not isinstance(r, Mapping):
            self.bad(f"host {name!r}: router must be a table (listen, connect)", rline)
            return None
        self.unknown(r, ROUTER_KEYS, f"host {name!r} router", partial(_same, rline))
        listen = self.endpoints(r.get("listen"), f"host {name!r} router.listen", rline)
        if not listen:
            self.bad(f"host {name!r}: a router listens on at least one endpoint", rline)
        conn = self.endpoints(r.get("connect"), f"host {name!r} router.connect", rline)
        audit = r.get("audit", True)
        if not isinstance(audit, bool):
            self.bad(f"host {name!r}: router.audit must be true or false", rline)
            audit = True
        return RouterSpec(listen, conn, audit)

    def agents(self, raw: Any, hosts: Mapping[str, HostSpec]) -> list[AgentSpec]:
        from agents.builtin import AGENTS

        if raw is None:
            self.bad("no [[agents]] entry: a launch file runs at least one agent")
            return []
        if not isinstance(raw, list):
            self.bad("agents must be [[agents]] entries", self.at.key(None, "agents"))
            return []
        out: list[AgentSpec] = []
        ids: dict[int, str] = {}
        names: dict[str, int] = {}
        for i, a in enumerate(raw):
            line = self.at.table("agents", i)
            if not isinstance(a, Mapping):
                self.bad(f"agents[{i}] must be a table", line)
                continue
            kind = a.get("kind")
            name = a.get("name", kind)
            what = f"agent {name!r}" if isinstance(name, str) else f"agents[{i}]"

            def key_line(k: str, i: int = i) -> int | None:
                return self.at.key("agents", k, i)

            self.unknown(a, (*AGENT_OWN_KEYS, *AGENT_SETTINGS), what, key_line)
            before = len(self.problems)  # (an entry with a problem below is left out)
            if kind not in AGENTS:
                self.bad(
                    f"{what}: unknown agent kind {kind!r}; known: {', '.join(sorted(AGENTS))}",
                    key_line("kind"),
                )
            host = a.get("host")
            if host not in hosts:
                self.bad(
                    f"{what}: host {host!r} is not declared; hosts: {', '.join(hosts) or 'none'}",
                    key_line("host"),
                )
            aid = a.get("id")
            if isinstance(aid, bool) or not isinstance(aid, int) or not 0 <= aid < 2**32:
                self.bad(f"{what}: id must be an int in [0, 2**32), got {aid!r}", key_line("id"))
            elif aid in ids:
                self.bad(f"{what}: duplicate agent id {aid} (also {ids[aid]!r})", key_line("id"))
            else:
                ids[aid] = str(name)
            if not isinstance(name, str) or not _NAME.match(name):
                self.bad(f"{what}: name: letters, digits, '_', '.' or '-', got {name!r}", line)
            elif name in names:
                self.bad(f"{what}: duplicate agent name (agents[{names[name]}] too)", line)
            else:
                names[name] = i
            restart = a.get("restart", "on-failure")
            if restart not in RESTART:
                self.bad(
                    f"{what}: restart must be one of {', '.join(RESTART)}, got {restart!r}",
                    key_line("restart"),
                )
            config = a.get("config")
            if config is not None and not isinstance(config, str):
                self.bad(f"{what}: config must be a file path, got {config!r}", key_line("config"))
            if len(self.problems) == before:
                self.entry[str(name)] = i
                out.append(
                    AgentSpec(
                        host=str(host),
                        kind=str(kind),
                        id=int(str(aid)),
                        name=str(name),
                        config=None if config is None else self.base / config,
                        restart=str(restart),
                        settings={k: v for k, v in a.items() if k in AGENT_SETTINGS},
                    )
                )
        return out

    def tls(self, raw: Any) -> Path | None:
        if raw is None:
            return None
        line = self.at.table("tls") or self.at.key(None, "tls")
        if not isinstance(raw, Mapping) or not isinstance(raw.get("dir"), str):
            self.bad('tls must be a table with dir = "DIR" (what `cortex certs` wrote)', line)
            return None
        self.unknown(raw, TLS_KEYS, "tls", lambda k: self.at.key("tls", k))
        return self.base / str(raw["dir"])

    def access(self, raw: Any, agents: list[AgentSpec]) -> Access:
        if not isinstance(raw, Mapping):
            return Access()
        rights = raw.get("write_rights", True)
        if not isinstance(rights, bool):
            self.bad("tls.write_rights must be true or false", self.at.key("tls", "write_rights"))
            rights = True
        names = {a.name for a in agents}
        ids = {a.id: a.name for a in agents}
        readers = raw.get("readers", [])
        rline = self.at.key("tls", "readers")
        if not isinstance(readers, list) or not all(isinstance(r, str) for r in readers):
            self.bad("tls.readers must be a list of certificate names", rline)
            readers = []
        writers = raw.get("writers", {})
        wline = self.at.key("tls", "writers")
        if not isinstance(writers, Mapping):
            self.bad("tls.writers must be a table NAME = AGENT_ID", wline)
            writers = {}
        seen: set[str] = set()
        for n in [*readers, *writers]:
            if not _NAME.match(n):
                self.bad(f"tls: certificate name {n!r}: letters, digits, '_', '.' or '-'", rline)
            elif n in names or n in seen:
                self.bad(f"tls: {n!r} is named twice (an agent, a reader or a writer)", rline)
            seen.add(n)
        for n, wid in writers.items():
            if isinstance(wid, bool) or not isinstance(wid, int) or not 0 <= wid < 2**32:
                self.bad(f"tls.writers: {n}'s agent id must be an int, got {wid!r}", wline)
            elif wid in ids:
                self.bad(f"tls.writers: {n}'s agent id {wid} is agent {ids[wid]!r}'s", wline)
        good = {
            str(k): v for k, v in writers.items() if isinstance(v, int) and not isinstance(v, bool)
        }
        return Access(rights, tuple(readers), good)

    def supervise(self, raw: Any) -> Supervision:
        if raw is None:
            return Supervision()
        line = self.at.table("supervise")
        if not isinstance(raw, Mapping):
            self.bad("supervise must be a table", line)
            return Supervision()
        known = [f.name for f in fields(Supervision)]
        self.unknown(raw, known, "supervise", lambda k: self.at.key("supervise", k))
        kw: dict[str, Any] = {}
        for k in known:
            if k not in raw:
                continue
            v = raw[k]
            integer = k == "give_up_after"
            if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)) or v <= 0:
                kind = "an int >= 1" if integer else "a number > 0 (seconds)"
                self.bad(f"supervise.{k} must be {kind}, got {v!r}", self.at.key("supervise", k))
                continue
            kw[k] = v
        return Supervision(**kw)

    # --- across the file -------------------------------------------------------------------

    def links(self, launch: Launch) -> None:
        """Every endpoint dialled is one a host listens on, with the same protocol; a TLS lab
        has TLS on every link."""
        listeners: list[tuple[str, str, str, int]] = []  # (host, proto, addr, port)
        for h in launch.hosts.values():
            for ep in (*(h.router.listen if h.router else ()), *h.listen):
                proto, addr, port = _split(ep)
                listeners.append((h.name, proto, addr, port))
        for h in launch.hosts.values():
            dials = [("connect", ep) for ep in h.connect]
            if h.router is not None:
                dials += [("router.connect", ep) for ep in h.router.connect]
            for what, ep in dials:
                line = self.at.key(f"hosts.{h.name}", what.split(".")[0])
                msg = _unmatched(ep, h, launch, listeners)
                if msg:
                    self.bad(f"host {h.name!r} {what}: {msg}", line)
        self.secured(launch)
        for name, h in launch.hosts.items():
            if h.router is None and not h.connect and not h.listen and _far(launch, name):
                self.bad(
                    f"host {name!r} has no router and no endpoints, so its agents can only meet "
                    "on its own loopback; give it connect = [...] to reach the others",
                    self.at.table(f"hosts.{name}"),
                )

    def secured(self, launch: Launch) -> None:
        """A TLS lab has TLS on every link; with write rights, every link ends at a router."""
        if launch.tls_dir is not None:
            for h in launch.hosts.values():
                eps = [*(h.router.listen + h.router.connect if h.router else ()), *h.listen]
                eps += list(h.connect)
                for ep in eps:
                    if not ep.startswith("tls/"):
                        self.bad(
                            f"host {h.name!r}: {ep} is not a TLS endpoint; in a lab with [tls] "
                            "every link is (tls/HOST:PORT)",
                            self.at.table(f"hosts.{h.name}"),
                        )
        if launch.write_rights:
            for name, h in launch.hosts.items():
                if h.listen:
                    self.bad(
                        f"host {name!r} listens as a peer, but with write rights every link "
                        "goes through a router (which enforces them); drop its listen, or "
                        "set tls.write_rights = false",
                        self.at.key(f"hosts.{name}", "listen"),
                    )

    def files(self, launch: Launch, host: str | None) -> None:
        mine = [h for h in launch.hosts if host is None or h == host]
        for h in mine:
            spec = launch.hosts[h]
            names = ([h] if spec.router is not None else []) + [a.name for a in launch.on(h)]
            line = self.at.table("tls")
            for i, n in enumerate(names):
                tls = launch.tls_for(n)
                if tls is None:
                    break
                if i == 0 and not Path(tls.ca).is_file():
                    self.bad(f"host {h!r}: the lab CA's certificate {tls.ca} is missing", line)
                absent = [Path(f).name for f in (tls.cert, tls.key) if not Path(f).is_file()]
                if absent:
                    self.bad(
                        f"host {h!r}: no certificate for {n} ({' and '.join(absent)} missing "
                        f"in {Path(tls.cert).parent}; `cortex certs issue CA_DIR {n}` makes it)",
                        line,
                    )
            for a in launch.on(h):
                if a.config is not None and not a.config.is_file():
                    self.bad(
                        f"agent {a.name!r}: config file {a.config} does not exist",
                        self.at.key("agents", "config", self.entry[a.name]),
                    )

    def settings(self, launch: Launch, agent: AgentSpec) -> None:
        """The agent's merged configuration loads, and its kind takes its params."""
        from agents.builtin import AGENTS
        from agents.params import parse_params

        line = self.at.table("agents", self.entry[agent.name])
        if agent.config is not None and agent.config.is_file():
            try:
                own = tomllib.loads(agent.config.read_text(encoding="utf-8"))
            except tomllib.TOMLDecodeError as exc:
                self.bad(f"agent {agent.name!r}: config file {agent.config}: {exc}", line)
                return
            for k, why in (
                ("zenoh", "the launch file says how its agents reach the graph"),
                ("graph", "the launch file names the graph"),
            ):
                if k in own and (k == "zenoh" or own[k] != launch.graph):
                    self.bad(f"agent {agent.name!r}: {agent.config} sets {k!r}; {why}", line)
            own_id = (own.get("agent") or {}).get("id")
            if own_id is not None and own_id != agent.id:
                self.bad(
                    f"agent {agent.name!r}: {agent.config} says agent.id = {own_id}, the "
                    f"launch file {agent.id}",
                    line,
                )
        elif agent.config is not None:
            return  # (named by files())
        try:
            cfg = launch.agent_config(agent)
            # (Zenoh's own check of the keys; files named are on the agent's host, not here)
            check_settings(
                ZenohSettings.from_mapping(
                    {k: v for k, v in cfg["zenoh"].items() if k not in ("tls", "config_file")}
                )
            )
            cls = AGENTS[agent.kind]
            parse_params(cls.Params, cfg.get("params") or {}, cls.kind)
        except (ConfigError, ZenohSetupError, DSRError) as exc:
            self.bad(f"agent {agent.name!r}: {exc}", line)


def _same(line: int | None, _key: str) -> int | None:
    return line


def _far(launch: Launch, name: str) -> bool:
    """Whether the lab has other hosts that host ``name``'s agents must reach."""
    return any(n != name for n in launch.hosts)


def _split(endpoint: str) -> tuple[str, str, int]:
    """``proto/ADDR:PORT`` -> (proto, addr, port); ValueError naming what is wrong."""
    proto, sep, rest = endpoint.partition("/")
    addr, colon, port = rest.rpartition(":")
    if not sep or not colon or not proto or not addr or not port.isdigit():
        raise ValueError(f"an endpoint looks like tcp/HOST:PORT, got {endpoint!r}")
    if not 0 < int(port) < 65536:
        raise ValueError(f"port {port} of {endpoint!r} is out of range")
    return proto, addr, int(port)


def _unmatched(
    endpoint: str, dialler: HostSpec, launch: Launch, listeners: list[tuple[str, str, str, int]]
) -> str | None:
    """Why no host of the launch listens where ``endpoint`` dials (None: one does)."""
    proto, addr, port = _split(endpoint)
    same_port = []
    for host, lp, la, lport in listeners:
        if lport != port:
            continue
        h = launch.hosts[host]
        reachable = (
            la == addr
            or (la in ANY_ADDR and addr in h.addresses)
            or (host == dialler.name and addr in LOCAL and la in (*ANY_ADDR, *LOCAL))
        )
        if not reachable:
            continue
        if lp == proto:
            return None
        same_port.append(f"{host} listens on {lp}/{la}:{lport}")
    if same_port:
        return f"{endpoint}: a protocol mismatch ({'; '.join(same_port)})"
    return f"no host listens on {endpoint} (a listen endpoint, or 0.0.0.0 with that address)"
