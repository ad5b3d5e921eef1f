"""Opening Zenoh sessions for the graph: modes, endpoints and zero-config on one machine.

Zero-config (no endpoints given): every process on the host meets at a *rendezvous* range of
``rendezvous_ports`` loopback ports (8 from ``tcp/127.0.0.1:7447`` unless told otherwise).
Each process binds the first free port of the range (or, when all are taken, an ephemeral
one) and connects to every other port of it; Zenoh's gossip then meshes them all directly. So
no process is a door: a newcomer reaches every live holder of the range, and one that died or
hangs (SIGSTOP) delays nobody - a connection to it just never completes. A later process
takes a freed port over and the others reconnect to it. Multicast scouting is off unless
asked for, so nothing leaves the host. On several machines, name the peers or routers to
connect to (``connect``) and what to listen on (``listen``), or give a Zenoh JSON5 config
file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import threading
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dsr.errors import DSRError

__all__ = [
    "DEFAULT_RENDEZVOUS",
    "ENV_VARIABLES",
    "TlsFiles",
    "ZenohSettings",
    "ZenohSetupError",
    "check_settings",
    "close_before_exit",
    "dialled",
    "env_layer",
    "log_zenoh",
    "open_session",
]

log = logging.getLogger("dsr.zenoh")

DEFAULT_RENDEZVOUS = "tcp/127.0.0.1:7447"
DEFAULT_RENDEZVOUS_PORTS = 8
MODES = ("peer", "client", "router")


class ZenohSetupError(DSRError):
    """A Zenoh session could not be configured or opened."""


@dataclass(frozen=True)
class TlsFiles:
    """The files of Zenoh's TLS with mutual authentication (``cortex certs`` makes them): the
    lab CA's certificate, and this process's certificate and key, used on both ends of its
    links (what it listens on and what it dials). Paths as given; :meth:`missing` says which
    do not exist."""

    ca: str
    cert: str
    key: str

    def __post_init__(self) -> None:
        for name in ("ca", "cert", "key"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v:
                raise ZenohSetupError(f"zenoh.tls.{name} must be a file path, got {v!r}")

    @classmethod
    def from_mapping(cls, m: Any) -> TlsFiles:
        if not isinstance(m, Mapping):
            raise ZenohSetupError(f"zenoh.tls must be a section (ca, cert, key), got {m!r}")
        unknown = sorted(set(m) - {"ca", "cert", "key"})
        if unknown:
            raise ZenohSetupError(f"unknown key zenoh.tls.{unknown[0]}; known: ca, cert, key")
        absent = [k for k in ("ca", "cert", "key") if k not in m]
        if absent:
            raise ZenohSetupError(f"zenoh.tls needs ca, cert and key; {', '.join(absent)} missing")
        return cls(ca=m["ca"], cert=m["cert"], key=m["key"])

    def missing(self) -> list[str]:
        """The files that do not exist, as ``"cert /path"`` items."""
        return [f"{n} {p}" for n, p in self.items() if not Path(p).is_file()]

    def items(self) -> list[tuple[str, str]]:
        return [("ca", self.ca), ("cert", self.cert), ("key", self.key)]

    def zenoh_json(self) -> dict[str, Any]:
        """The ``transport/link/tls`` section of a Zenoh config."""
        return {
            "root_ca_certificate": self.ca,
            "enable_mtls": True,
            "listen_private_key": self.key,
            "listen_certificate": self.cert,
            "connect_private_key": self.key,
            "connect_certificate": self.cert,
        }


@dataclass(frozen=True)
class ZenohSettings:
    """How a process joins the Zenoh network. ``rendezvous=None`` disables zero-config."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    rendezvous: str | None = DEFAULT_RENDEZVOUS
    rendezvous_ports: int = DEFAULT_RENDEZVOUS_PORTS
    # How long a link's handshake may take (Zenoh's own default is 10 s). A peer that hangs
    # (SIGSTOP) accepts TCP but never answers; closing a session waits for that handshake,
    # so this also bounds how long a short-lived CLI takes to exit.
    handshake_timeout_ms: int = 2000
    # How long a peer's open() waits for scouting before it returns (Zenoh's default is
    # 500 ms, and a third of the opens of a peer dialling a live router took all of it). A
    # replica waits for its peers itself (join), so nothing needs that wait.
    scouting_delay_ms: int = 0
    multicast: bool = False
    config_file: str | None = None
    tls: TlsFiles | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ZenohSetupError(f"zenoh mode must be one of {MODES}, got {self.mode!r}")
        for ep in (*self.listen, *self.connect, *([self.rendezvous] if self.rendezvous else [])):
            if not isinstance(ep, str) or "/" not in ep:
                raise ZenohSetupError(f"a Zenoh endpoint looks like tcp/HOST:PORT, got {ep!r}")
        n = self.rendezvous_ports
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 64:
            raise ZenohSetupError(f"rendezvous_ports must be an int in [1, 64], got {n!r}")
        if self.rendezvous:
            _ring(self.rendezvous, n)  # a port that leaves room for the range
        h = self.handshake_timeout_ms
        if isinstance(h, bool) or not isinstance(h, int) or h < 100:
            raise ZenohSetupError(f"handshake_timeout_ms must be an int >= 100, got {h!r}")
        d = self.scouting_delay_ms
        if isinstance(d, bool) or not isinstance(d, int) or d < 0:
            raise ZenohSetupError(f"scouting_delay_ms must be an int >= 0, got {d!r}")

    def ring(self) -> list[str]:
        """The rendezvous endpoints of this host (empty when zero-config is off)."""
        return _ring(self.rendezvous, self.rendezvous_ports) if self.rendezvous else []

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> ZenohSettings:
        """From a config section: mode, listen, connect, rendezvous, multicast, config_file,
        tls (a section: ca, cert, key), extra (a section of Zenoh config keys, such as
        ``"transport/link/tx/lease" = 30000``, set over the rest; checked against Zenoh's
        own config when a session opens, or by :func:`check_settings`)."""
        known = {
            "mode",
            "listen",
            "connect",
            "rendezvous",
            "rendezvous_ports",
            "handshake_timeout_ms",
            "scouting_delay_ms",
            "multicast",
            "config_file",
            "tls",
            "extra",
        }
        unknown = set(m) - known
        if unknown:
            raise ZenohSetupError(
                f"unknown zenoh settings {sorted(unknown)}; known: {sorted(known)}"
            )
        kw: dict[str, Any] = {}
        for k in ("listen", "connect"):
            if k in m:
                kw[k] = tuple(_as_list(m[k]))
        for k in ("mode", "config_file"):
            if k in m:
                kw[k] = m[k]
        if "rendezvous" in m:
            kw["rendezvous"] = m["rendezvous"] or None
        if "multicast" in m:
            kw["multicast"] = _as_bool(m["multicast"])
        if m.get("tls"):
            kw["tls"] = TlsFiles.from_mapping(m["tls"])
        if "extra" in m:
            extra = m["extra"]
            if not isinstance(extra, Mapping) or not all(isinstance(k, str) for k in extra):
                raise ZenohSetupError(
                    "zenoh.extra is a table of Zenoh config keys, e.g. "
                    f'"transport/link/tx/lease" = 30000; got {extra!r}'
                )
            kw["extra"] = dict(extra)
        for k in ("rendezvous_ports", "handshake_timeout_ms", "scouting_delay_ms"):
            if k in m:
                try:
                    kw[k] = int(m[k])
                except (TypeError, ValueError):
                    raise ZenohSetupError(f"{k} must be an int, got {m[k]!r}") from None
        return cls(**kw)

    def with_env(self, env: Mapping[str, str] | None = None) -> ZenohSettings:
        """These settings overridden by the ``CORTEX_ZENOH_*`` variables (see env_layer)."""
        layer = env_layer(os.environ if env is None else env)
        if not layer:
            return self
        merged = ZenohSettings.from_mapping(layer)
        return replace(self, **{k: getattr(merged, k) for k in layer})


ENV_VARIABLES = frozenset(
    f"CORTEX_ZENOH_{v}"
    for v in (
        "MODE",
        "LISTEN",
        "CONNECT",
        "RENDEZVOUS",
        "RENDEZVOUS_PORTS",
        "MULTICAST",
        "CONFIG",
        "HANDSHAKE_TIMEOUT_MS",
    )
)
"""The environment variables :func:`env_layer` reads."""


def env_layer(env: Mapping[str, str]) -> dict[str, Any]:
    """Settings from ``CORTEX_ZENOH_MODE``, ``_LISTEN``, ``_CONNECT`` (comma-separated),
    ``_RENDEZVOUS`` (empty: off), ``_RENDEZVOUS_PORTS``, ``_MULTICAST``, ``_CONFIG`` and
    ``_HANDSHAKE_TIMEOUT_MS``, as a config section (:data:`ENV_VARIABLES`)."""
    out: dict[str, Any] = {}
    for var, key in (
        ("MODE", "mode"),
        ("LISTEN", "listen"),
        ("CONNECT", "connect"),
        ("RENDEZVOUS", "rendezvous"),
        ("RENDEZVOUS_PORTS", "rendezvous_ports"),
        ("MULTICAST", "multicast"),
        ("CONFIG", "config_file"),
        ("HANDSHAKE_TIMEOUT_MS", "handshake_timeout_ms"),
    ):
        v = env.get(f"CORTEX_ZENOH_{var}")
        if v is not None:
            out[key] = v
    return out


def _ring(rendezvous: str, n: int) -> list[str]:
    head, _, port = rendezvous.rpartition(":")
    try:
        first = int(port)
    except ValueError:
        raise ZenohSetupError(
            f"a rendezvous endpoint looks like tcp/HOST:PORT, got {rendezvous!r}"
        ) from None
    if not 0 < first <= 65536 - n:
        raise ZenohSetupError(f"rendezvous port {first} leaves no room for {n} ports")
    return [f"{head}:{first + i}" for i in range(n)]


def _as_list(v: Any) -> list[str]:
    if isinstance(v, str):
        return [x.strip() for x in v.split(",") if x.strip()]
    if isinstance(v, Sequence):
        return [str(x) for x in v]
    raise ZenohSetupError(f"expected a list of endpoints, got {v!r}")


def _as_bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    s = str(v).strip().lower()
    if s in ("1", "true", "yes", "on"):
        return True
    if s in ("0", "false", "no", "off", ""):
        return False
    raise ZenohSetupError(f"expected a boolean, got {v!r}")


def _config(s: ZenohSettings, listen: Sequence[str], connect: Sequence[str]) -> Any:
    import zenoh

    if s.config_file:
        path = Path(s.config_file)
        if not path.exists():
            raise ZenohSetupError(f"zenoh config file {path} does not exist")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError, or a parse error
            raise ZenohSetupError(f"zenoh config file {path}: {exc}") from None
    else:
        conf = zenoh.Config()
        try:
            conf.insert_json5("transport/unicast/open_timeout", str(s.handshake_timeout_ms))
            conf.insert_json5("scouting/delay", str(s.scouting_delay_ms))
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError
            raise ZenohSetupError(f"bad zenoh setting: {exc}") from None
    if s.tls is not None and s.tls.missing():
        raise ZenohSetupError(f"zenoh.tls: no such file: {'; '.join(s.tls.missing())}")
    try:
        conf.insert_json5("mode", json.dumps(s.mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(s.multicast))
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if s.tls is not None:
            conf.insert_json5("transport/link/tls", json.dumps(s.tls.zenoh_json()))
    except Exception as exc:  # noqa: BLE001 - zenoh's ZError
        raise ZenohSetupError(f"bad zenoh setting: {_reason(exc)}") from None
    for key, value in s.extra.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError
            why = _reason(exc)
            section, _, leaf = key.rpartition("/")
            if why == "unknown key" and section:  # (Zenoh takes some sections whole)
                why += (
                    f"; if {section} is a section Zenoh takes whole, set it as one object: "
                    f'{section}={{"{leaf}": ...}}'
                )
            raise ZenohSetupError(f"bad zenoh setting {key}={json.dumps(value)}: {why}") from None
    return conf


def _reason(exc: Exception) -> str:
    """Zenoh's error without the source location it appends (`... at /path/config.rs:86.`)."""
    text = str(exc)
    cut = text.find(" at /")
    return (text[:cut] if cut > 0 else text).removeprefix("Str(").removesuffix(")").strip('"')


def check_settings(settings: ZenohSettings) -> None:
    """Raise :class:`ZenohSetupError` if Zenoh would refuse ``settings`` (a key it does not
    know, a value of the wrong type, a missing file), without opening a session: what a
    launcher checks before it starts processes that would each fail alone."""
    _config(settings, settings.listen, settings.connect)


# zenoh-python runs callbacks on Python threads that live as long as their session, and the
# interpreter waits for them at exit: a script that forgets close() would never end. So what is
# still open is closed just before the interpreter joins its threads (transports first).
_open_sessions: list[Any] = []
_open_closers: weakref.WeakSet[Any] = weakref.WeakSet()
# the endpoints each open session dials, by id (the list above keeps those sessions alive)
_dialled: dict[int, tuple[str, ...]] = {}
_exit_hook = threading.Lock()
_hooked = False


def close_before_exit(obj: Any) -> None:
    """Call ``obj.close()`` at interpreter exit if it is still alive then (held weakly)."""
    _hook()
    _open_closers.add(obj)


def _hook() -> None:
    global _hooked
    with _exit_hook:
        if _hooked:
            return
        register = getattr(threading, "_register_atexit", None)
        if register is not None:
            with contextlib.suppress(RuntimeError):  # the interpreter is already exiting
                register(_close_leftovers)
        _hooked = True


def _close_leftovers() -> None:
    for obj in list(_open_closers):
        with contextlib.suppress(Exception):
            obj.close()
    for session in _open_sessions:
        with contextlib.suppress(Exception):
            if not session.is_closed():
                session.close()


def _remember(session: Any, endpoints: Sequence[str]) -> Any:
    _hook()
    with _exit_hook:
        _open_sessions[:] = [x for x in _open_sessions if not _closed(x)] + [session]
        live = {id(x) for x in _open_sessions}
        for gone in [k for k in _dialled if k not in live]:
            del _dialled[gone]
        _dialled[id(session)] = tuple(endpoints)
    return session


def dialled(session: Any) -> tuple[str, ...]:
    """The endpoints ``session`` was opened to connect to (none for a session closed since,
    or opened elsewhere): what :func:`dsr.zenoh.links.wait_linked` probes."""
    with _exit_hook:
        return _dialled.get(id(session), ())


def _closed(session: Any) -> bool:
    try:
        return bool(session.is_closed())
    except Exception:  # noqa: BLE001 - a session that cannot say is gone
        return True


def open_session(settings: ZenohSettings | None = None) -> Any:
    """Open a Zenoh session as ``settings`` say (see the module doc for zero-config)."""
    import zenoh

    s = settings or ZenohSettings()
    connect = list(s.connect)
    ring = s.ring()
    attempts: list[tuple[list[str], list[str]]] = []
    if s.listen or s.mode == "client" or not s.rendezvous:
        attempts.append((list(s.listen), connect))
    else:
        # hold the first free port of the range and meet every other holder of it
        for ep in ring:
            attempts.append(([ep], [*connect, *(r for r in ring if r != ep)]))
        ephemeral = s.rendezvous.rsplit(":", 1)[0] + ":0"
        attempts.append(([ephemeral], [*connect, *ring]))
    if s.mode == "client" and s.rendezvous and not s.connect:
        attempts = [([], ring)]
    last: Exception | None = None
    for listen, conn in attempts:
        try:
            session = zenoh.open(_config(s, listen, conn))
            log.debug("zenoh %s session: listen %s, connect %s", s.mode, listen, conn)
            return _remember(session, conn)
        except ZenohSetupError:
            raise
        except Exception as exc:  # noqa: BLE001 - zenoh.ZError: the rendezvous port is taken, and so on
            last = exc
    raise ZenohSetupError(f"cannot open a zenoh session: {last}")


def log_zenoh(level: str = "warn") -> None:
    """Turn on Zenoh's own log (stderr) at ``level``, or as ``RUST_LOG`` says: why a link
    failed (a certificate, a refused connection, ...). For entry points, once."""
    import zenoh

    zenoh.init_log_from_env_or(level)
