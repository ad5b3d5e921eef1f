"""The router's refusal log: Zenoh's access-control lines read into refusals, counted."""

from __future__ import annotations

from dsr.zenoh.audit import ACL_TARGET, AclLogParser, Refusal, RefusalLog

ZID = "8c61bf5573a9a846102752d2c2121e4"
FACE = f"Interface(lo)+CertCommonName(beat)+Transport(Tls)+{ZID}"


def _line(msg: str, thread: int = 8, level: str = "TRACE") -> str:
    """A line as Zenoh writes it (ANSI colours included)."""
    return (
        f"\x1b[2m2026-12-20T17:24:35.473414Z\x1b[0m \x1b[35m{level}\x1b[0m rx-0 "
        f"ThreadId({thread:02d}) \x1b[2m{ACL_TARGET}\x1b[0m\x1b[2m:\x1b[0m {msg}\n"
    )


def _check(key: str, action: str = "Put", un: bool = True, flow: str = "ingress") -> str:
    return f"{ZID} on {FACE} is {'un' if un else ''}authorized to {action} ({flow}) on {key}"


def test_a_refused_message_is_a_refusal_naming_the_certificate() -> None:
    p = AclLogParser()
    r = p.feed(_line(_check("cortex/acl/all/2")))
    assert r == Refusal(ZID, "beat", "Put", "ingress", "cortex/acl/all/2")
    assert "certificate 'beat'" in str(r) and "Put on cortex/acl/all/2" in str(r)


def test_what_is_let_through_and_other_targets_are_no_refusals() -> None:
    p = AclLogParser()
    assert p.feed(_line(_check("cortex/acl/all/3", un=False))) is None
    assert p.feed(_line(f"Using cached result: {ZID} is authorized to Put (ingress) on k")) is None
    other = _line(_check("k")).replace(ACL_TARGET, "zenoh::net::routing")
    assert p.feed(other) is None
    assert p.feed("not a log line at all\n") is None


def test_the_checks_of_a_caching_block_refuse_nothing_but_name_the_zid() -> None:
    """Zenoh checks every action when it caches a declared key expression; a refusal cached
    there names only the zid, which the block named."""
    p = AclLogParser()
    block = [
        "ACL (ingress): caching permissions for `cortex/acl/all/2` ...",
        _check("cortex/acl/all/2", "Query", un=False),
        _check("cortex/acl/all/2", "Reply"),
        _check("cortex/acl/all/2", "Put"),
        _check("cortex/acl/all/2", "Declare/Undeclare Liveliness Token"),
    ]
    assert all(p.feed(_line(m)) is None for m in block)
    cached = f"Using cached result: {ZID} is unauthorized to Put (ingress) on cortex/acl/all/2"
    assert p.feed(_line(cached)) == Refusal(ZID, "beat", "Put", "ingress", "cortex/acl/all/2")
    # the block ended with another key: a check of another key is a message's again
    assert p.feed(_line(_check("cortex/acl/to/2/2"))) is not None


def test_a_block_in_one_thread_does_not_hide_a_refusal_in_another() -> None:
    p = AclLogParser()
    assert p.feed(_line("ACL (ingress): caching permissions for `k` ...", thread=8)) is None
    assert p.feed(_line(_check("k"), thread=9)) is not None
    assert p.feed(_line(_check("k"), thread=8)) is None


def test_repeats_are_counted_and_logged_once_per_period() -> None:
    now = [0.0]
    lines: list[str] = []
    log = RefusalLog(lines.append, every_s=10.0, clock=lambda: now[0])
    a = Refusal(ZID, "beat", "Put", "ingress", "cortex/acl/all/2")
    b = Refusal(ZID, "beat", "Put", "ingress", "cortex/acl/to/2/2")
    log.refused(a)
    log.refused(b)
    assert len(lines) == 2  # (the first of each kind at once)
    for _ in range(50):
        now[0] += 0.1
        log.refused(a)
    assert len(lines) == 2
    now[0] = 10.5
    log.flush()
    assert lines[2].endswith(": 50 more in the last 10 s") and "all/2" in lines[2]
    log.flush()
    assert len(lines) == 3 and log.total == 52  # (b had no repeats: nothing more of it)
