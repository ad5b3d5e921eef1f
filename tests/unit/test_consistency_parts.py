"""The consistency benchmark's parts on their own: schedules, mixes, the checker's rules."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from agents.consistency.checker import Arrivals, check, classify
from agents.consistency.faults import PRESETS, parse_schedule
from agents.consistency.run import BenchConfig, run
from agents.consistency.workload import MIX_PRESETS, Mix, Write


def test_a_schedule_reads_every_kind() -> None:
    s = parse_schedule(
        "at 2 partition 1 for 3; at 2s split 1,2|3,4 for 3\n"
        "at 1 loss 2 30% for 4  # a comment\n"
        "at 1 bandwidth 3 256kbit for 4; at 3 kill 2 for 1; at 3 stop 3 for 500ms\n"
        "at 4 late 4; at 0 skew 1 -10min",
        4,
        20,
    )
    kinds = [(f.kind, f.at, f.duration, f.value) for f in s.faults]
    assert kinds == [
        ("partition", 2, 3, None),
        ("split", 2, 3, None),
        ("loss", 1, 4, 30.0),
        ("bandwidth", 1, 4, "256kbit"),
        ("kill", 3, 1, None),
        ("stop", 3, 0.5, None),
        ("late", 4, None, None),
        ("skew", 0, None, -600e9),
    ]
    assert s.faults[1].groups == (frozenset({1, 2}), frozenset({3, 4}))


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("at 1 explode 1 for 2", "unknown fault"),
        ("at 1 partition 9 for 2", "not in 1..4"),
        ("at 1 partition 1", "needs 'for DURATION'"),
        ("at x partition 1 for 2", "not a duration"),
        ("at 1 loss 1 300% for 2", "(0, 100]"),
        ("at 1 loss 1 lots for 2", "a percentage like 30%, got 'lots'"),
        ("at 1 bandwidth 1 fast for 2", "a rate"),
        ("at 1 late 1", "seeds the graph"),
        ("partition 1", "at T KIND"),
    ],
)
def test_a_bad_schedule_says_what_is_wrong(text: str, says: str) -> None:
    with pytest.raises(ValueError, match=re.escape(says)):
        parse_schedule(text, 4, 20)


@pytest.mark.parametrize("name", sorted(PRESETS))
@pytest.mark.parametrize("n", [2, 4, 8])
def test_every_preset_fits_every_size(name: str, n: int) -> None:
    for f in parse_schedule(name, n, 30).faults:
        assert f.replicas <= set(range(1, n + 1))
        assert f.end is None or f.end <= 30


def test_a_toml_schedule(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('[[fault]]\nat = 1\nkind = "stop"\nreplicas = [2]\nfor = 2\n')
    (f,) = parse_schedule(str(p), 3, 10).faults
    assert (f.kind, f.replicas, f.duration) == ("stop", frozenset({2}), 2.0)


def test_mixes() -> None:
    assert Mix.parse("attr=5,hot=2").weights == {"attr": 5.0, "hot": 2.0}
    for name in MIX_PRESETS:
        assert Mix.parse(name).weights == MIX_PRESETS[name]
    for bad, says in (
        ("attr", "op=weight"),
        ("teleport=1", "unknown operations"),
        ("attr=x", "not a number"),
        ("attr=0", "not all 0"),
    ):
        with pytest.raises(ValueError, match=says):
            Mix.parse(bad)


def _w(keys: list[tuple[object, ...]], stamp: tuple[int, int], agent: int = 1) -> Write:
    return Write(agent, 1, "attr", 0, 1, True, stamp, keys, keys[0])


def test_classify_follows_the_documented_rule() -> None:
    a = ("A", 7, "x")
    w = _w([a], (10, 1))
    assert classify(w, {a: (10, 1)}) == "present"
    assert classify(w, {a: (11, 0)}) == "superseded"  # a later stamp wins
    assert classify(w, {a: (10, 2)}) == "superseded"  # ties break on the agent id
    assert classify(w, {a: (9, 3)}) == "lost"  # an older value kept: lost
    assert classify(w, {}) == "lost"
    assert classify(w, {("G", 7): (1, 1)}) == "superseded"  # its node deleted
    b = ("B", 1, 2, "in", "w")
    wb = _w([b], (10, 1))
    assert classify(wb, {("E", 1, 2, "in"): (12, 2)}) == "superseded"  # a newer edge
    assert classify(wb, {("E", 1, 2, "in"): (8, 2)}) == "lost"


def test_a_delete_whose_grave_was_collected_stands_and_still_supersedes() -> None:
    g = _w([("G", 7)], (10, 1))
    attr = _w([("A", 7, "x")], (9, 1))
    assert classify(g, {}) == "lost"  # no grave, not collected: the delete is gone
    assert classify(g, {}, gone={7}) == "present"  # collected: the delete stands
    assert classify(g, {("N", 7): (1, 1)}, gone={7}) == "lost"  # but the node came back
    assert classify(attr, {}, gone={7}) == "superseded"  # its node is deleted


def test_check_names_lost_writes_and_tells_a_crash_from_a_loss() -> None:
    a, b = ("A", 7, "x"), ("A", 7, "y")
    w1, w2 = _w([a], (10, 1)), _w([b], (11, 1))
    finals = {1: {a: (10, 1)}, 2: {}}  # w1 missing at 2; w2 nowhere
    v = check([(0, w1), (0, w2)], finals, {1: "d", 2: "e"}, {1: [], 2: []},
              {1: Arrivals([]), 2: Arrivals([])}, {(1, 0)}, [], [])  # fmt: skip
    assert v.counts == {"lost": 1, "indeterminate": 1}
    assert v.lost[0]["keys"] == [list(a)] and v.lost[0]["lost_at"] == [2]
    assert v.divergent == [2] or v.divergent == [1]
    assert not v.consistent


def test_visibility_is_the_first_arrival_of_a_stamp_at_least_the_writes() -> None:
    a = ("A", 7, "x")
    arr = Arrivals([[100, list(a), 9, 1], [200, list(a), 12, 2], [300, list(a), 10, 1]])
    assert arr.visible(_w([a], (10, 1))) == 200  # superseded on arrival by (12, 2)
    assert arr.visible(_w([a], (13, 1))) is None
    assert Arrivals([[50, ["G", 7], None, None]]).visible(_w([a], (13, 1))) == 50


def test_a_run_refuses_a_directory_that_holds_another_runs_records(tmp_path: Path) -> None:
    (tmp_path / "r1.0.hist").write_bytes(b"")
    with pytest.raises(ValueError, match="holds another run's records"):
        run(BenchConfig(hosts="loopback", run_dir=tmp_path))


def test_the_hosts_speak_the_link_they_are_given() -> None:
    from agents.consistency.hosts import LoopbackHosts

    assert LoopbackHosts(2).endpoint(1).startswith("tcp/127.0.0.1:")
    assert LoopbackHosts(2, link="udp").endpoint(2).startswith("udp/127.0.0.1:")
    with pytest.raises(ValueError, match="a link is one of tcp, udp"):
        LoopbackHosts(2, link="quic")
    with pytest.raises(ValueError, match="--link is tcp or udp"):
        BenchConfig(link="quic").validate()


def test_a_replica_that_dies_at_start_says_why(tmp_path: Path) -> None:
    """The benchmark's error for a replica that exits at once names its exit code and the
    last line of its log (where its traceback ends), not a bare "exited"."""
    import sys

    from agents.consistency.procs import ReplicaProcess

    code = "import sys; sys.stderr.write('Traceback...\\nValueError: no such key\\n'); sys.exit(3)"
    p = ReplicaProcess(
        1,
        {"incarnation": 0},
        lambda argv: [sys.executable, "-c", code],
        lambda status: None,
        tmp_path / "r1.log",
    )
    try:
        with pytest.raises(RuntimeError, match=r"replica 1 exited \(code 3\): ValueError: no such"):
            p.expect("ready", 30)
    finally:
        p.reap()
