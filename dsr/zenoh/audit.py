"""What a router's access control refuses, one log line per refusal.

Zenoh's access control drops what its rules deny and says so only in its own log, at trace
level, in lines of the ``zenoh::net::routing::interceptor::access_control`` target (a check
of each message, and a block of checks whenever it caches the permissions of a declared key
expression). :func:`audit_zenoh_log` turns that target on, reads Zenoh's log (Zenoh writes
it to the process's standard output) through a pipe, and hands each refusal of a message to
a :class:`RefusalLog`, which logs the first of each kind (who, what, where) at once and the
repeats as a count every ``every_s``. The cached checks a declaration triggers are not
refusals of anything sent and are not reported. Zenoh's other log lines pass through.

The price: Zenoh formats two trace lines per message it routes (its ingress and egress
checks), which the relay thread reads every ``_BATCH_S`` and mostly skips unparsed;
``benchmarks/bench_audit.py`` measures what that costs a router.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import select
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["ACL_TARGET", "AclLogParser", "Refusal", "RefusalLog", "audit_zenoh_log"]

log = logging.getLogger("dsr.zenoh.audit")

ACL_TARGET = "zenoh::net::routing::interceptor::access_control"

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_LINE = re.compile(r"ThreadId\((?P<thread>\d+)\)\s+(?P<target>\S+): (?P<msg>.*)$")
_CHECK = re.compile(
    r"^(?P<cached>Using cached result: )?(?P<zid>[0-9a-f]+)(?: on (?P<face>\S+))? is "
    r"(?P<un>un)?authorized to (?P<action>.+?) \((?P<flow>ingress|egress)\) on (?P<key>\S+)$"
)
_CACHING = re.compile(r"^ACL \((?P<flow>\w+)\): caching permissions for `(?P<key>[^`]*)`")
_NAME = re.compile(r"CertCommonName\((?P<name>[^)]*)\)")
_PIPE_BYTES = 1 << 20  # (F_SETPIPE_SZ: room for what comes while the relay thread waits)
_BATCH_S = 0.05  # the relay reads this often (waking per line costs a router more than Zenoh)


@dataclass(frozen=True)
class Refusal:
    """A message the router's access control dropped: from ``zid`` (``who``, the common name
    of its link's certificate, when Zenoh named it), ``action`` on ``key``."""

    zid: str
    who: str | None
    action: str
    flow: str
    key: str

    def __str__(self) -> str:
        who = f"certificate {self.who!r}" if self.who is not None else "a session"
        return (
            f"access refused: {who} (zid {self.zid[:8]}) may not {self.action} "
            f"on {self.key} ({self.flow})"
        )


class AclLogParser:
    """Reads Zenoh's access-control log lines (ANSI colours allowed); :meth:`feed` returns
    the refusal a line reports, if it reports one.

    A line after ``caching permissions for `K``` in the same thread, about ``K``, is one of
    the checks Zenoh makes of every action when it caches a declared key expression: it names
    the certificate behind a zid (remembered, since a later cached check names only the zid)
    but refuses nothing sent."""

    def __init__(self) -> None:
        self.names: dict[str, str] = {}
        self._caching: dict[str, str] = {}

    @property
    def in_block(self) -> bool:
        """Whether a caching block may still be going on in some thread (else a line that
        is neither a refusal nor a block's start can be skipped unread)."""
        return bool(self._caching)

    def feed(self, line: str) -> Refusal | None:
        m = _LINE.search(_ANSI.sub("", line.rstrip("\n")))
        if m is None or m["target"] != ACL_TARGET:
            return None
        thread, msg = m["thread"], m["msg"]
        head = _CACHING.match(msg)
        if head is not None:
            self._caching[thread] = head["key"]
            return None
        check = _CHECK.match(msg)
        caching = self._caching.pop(thread, None)
        if check is None:
            return None
        zid = check["zid"]
        name = _NAME.search(check["face"] or "")
        if name is not None:
            self.names[zid] = name["name"]
        if caching is not None and not check["cached"] and check["key"] == caching:
            self._caching[thread] = caching  # (the block goes on)
            return None
        if not check["un"]:
            return None
        return Refusal(zid, self.names.get(zid), check["action"], check["flow"], check["key"])


class RefusalLog:
    """Logs each kind of refusal (zid, action, flow, key) the first time at once, and then
    how many more came, at most once every ``every_s`` per kind."""

    def __init__(
        self,
        emit: Callable[[str], None],
        every_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.emit, self.every_s, self.clock = emit, every_s, clock
        self.total = 0
        self._since: dict[Refusal, tuple[float, int]] = {}  # kind -> (last line, repeats since)

    def refused(self, r: Refusal) -> None:
        self.total += 1
        seen = self._since.get(r)
        if seen is None:
            self._since[r] = (self.clock(), 0)
            self.emit(str(r))
            return
        self._since[r] = (seen[0], seen[1] + 1)
        self.flush()

    def flush(self) -> None:
        """Log the repeats of each kind whose ``every_s`` is over."""
        now = self.clock()
        for r, (last, n) in list(self._since.items()):
            if n and now - last >= self.every_s:
                self.emit(f"{r}: {n} more in the last {now - last:.0f} s")
                self._since[r] = (now, 0)


def audit_zenoh_log(level: str, emit: Callable[[str], None] | None = None) -> RefusalLog:
    """Turn on Zenoh's log at ``level`` (or as ``RUST_LOG`` says) with its access-control
    checks at trace, and log each refusal through ``emit`` (default: a warning of
    ``dsr.zenoh.audit``). For a router's entry point, once, before its session opens.

    Zenoh writes its log to file descriptor 1, so that becomes a pipe read by a daemon thread;
    ``sys.stdout`` keeps the process's real standard output, and Zenoh's other lines are
    written there as they come."""
    import fcntl

    import zenoh

    sys.stdout.flush()
    real = os.dup(1)
    r, w = os.pipe()
    with contextlib.suppress(OSError):  # (an older kernel: the default size)
        fcntl.fcntl(w, getattr(fcntl, "F_SETPIPE_SZ", 1031), _PIPE_BYTES)
    os.dup2(w, 1)
    os.close(w)
    sys.stdout = os.fdopen(real, "w", buffering=1)
    refusals = RefusalLog(emit if emit is not None else log.warning)
    threading.Thread(
        target=_relay, args=(r, real, refusals), name="zenoh-audit", daemon=True
    ).start()
    os.environ["RUST_LOG"] = f"{os.environ.get('RUST_LOG') or level},{ACL_TARGET}=trace"
    zenoh.init_log_from_env_or(level)
    return refusals


def _relay(r: int, out: int, refusals: RefusalLog) -> None:
    """Read Zenoh's log from ``r`` until it closes, every ``_BATCH_S``. Never stops on an
    error: a relay that stopped reading would block Zenoh's threads once the pipe is full."""
    parser = AclLogParser()
    rest = b""
    while True:
        try:
            ready, _, _ = select.select([r], [], [], 1.0)
            if ready:
                chunk = os.read(r, _PIPE_BYTES)
                if not chunk:
                    return
                *lines, rest = (rest + chunk).split(b"\n")
                passed = _sift(lines, parser, refusals)
                if passed:
                    with contextlib.suppress(OSError):  # (nobody reads our stdout any more)
                        os.write(out, passed)
            refusals.flush()
        except Exception:  # (logged; the reading goes on)
            log.exception("zenoh log relay")
            rest = b""
        time.sleep(_BATCH_S)


def _sift(lines: list[bytes], parser: AclLogParser, refusals: RefusalLog) -> bytes:
    """Hand the refusals among Zenoh's log ``lines`` to ``refusals``; the other targets'
    lines, to pass on."""
    passed = []
    target = ACL_TARGET.encode()
    for raw in lines:
        if target not in raw:
            passed.append(raw + b"\n")
            continue
        if not parser.in_block and b"unauthorized" not in raw and b"caching" not in raw:
            continue  # (the bulk: a message let through)
        refusal = parser.feed(raw.decode("utf-8", "replace"))
        if refusal is not None:
            refusals.refused(refusal)
    return b"".join(passed)
