"""Recordings (:mod:`dsr.recording`): what a replica received, read back at any instant.

A writer replica and a recording one meet on the in-memory hub; the recorder's transport is
tapped, so every message delivered to it is logged with a receive time from a fake clock
that the test steps, and a keyframe is taken now and then. Reading the file back must give,
at each instant, exactly the graph the recording replica held then (digests equal), and a
file cut short or damaged in the middle is read up to the damage, never raising past it.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from dsr import Graph, Hub
from dsr.recording import MESSAGES, SNAPSHOTS, Recorder, Recording, RecordingError

pytest.importorskip("mcap")


class Clock:
    def __init__(self) -> None:
        self.t = 1_700_000_000_000_000_000

    def __call__(self) -> int:
        return self.t


def _record(
    path: Path, steps: int = 60, keyframe_every: int = 15, chunk_bytes: int = 1 << 18
) -> dict[int, str]:
    """Record ``steps`` rounds of writes; the recording replica's digest after each round,
    by the recorder's clock time."""
    hub = Hub(seed=5)
    clock = Clock()
    # (every replica on the fake clock, years back: a recording is read long after it was made)
    w = Graph(1, transport=hub.transport(), clock=clock)
    rec = Recorder(path, "rec", clock=clock, chunk_bytes=chunk_bytes)
    r = Graph(2, transport=rec.tap(hub.transport()), clock=clock)
    rng = random.Random(7)
    digests: dict[int, str] = {}
    try:
        w.insert_node("root", "world")
        hub.run_until_quiet()
        rec.keyframe(r.snapshot())
        digests[clock.t] = r.state_digest()
        for i in range(steps):
            clock.t += 10_000_000  # 10 ms a round
            name = f"cube_{rng.randrange(8)}"
            if not w.has_node(name):
                w.insert_node("cube", name)
                w.rt.insert_or_assign("world", name, [i, 0, 0], [0, 0, 0])
            elif rng.random() < 0.2:
                w.delete_node(name)
            else:
                w.set_attr(name, "pos_x", float(i))
                w.rt.insert_or_assign("world", name, [i, 2 * i, 0], [0, 0, 0.01 * i])
            hub.run_until_quiet()
            if i % keyframe_every == keyframe_every - 1:
                rec.keyframe(r.snapshot())
            digests[clock.t] = r.state_digest()
    finally:
        rec.close()
        r.close()
        w.close()
    return digests


def test_the_graph_at_every_instant_is_the_recording_replicas(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path)
    with Recording(path) as rec:
        assert rec.damaged is None and rec.graph == "rec"
        assert len(rec.keyframes) == 1 + 60 // 15
        for t, digest in digests.items():
            assert rec.graph_at(t).state_digest() == digest, t
        assert rec.graph_at().state_digest() == list(digests.values())[-1]
        assert rec.start_ns == rec.keyframes[0]
        with pytest.raises(RecordingError, match="before the recording's first snapshot"):
            rec.graph_at(rec.start_ns - 1)


def test_changes_between_two_instants_are_the_events_of_those_messages(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path)
    times = sorted(digests)
    with Recording(path) as rec:
        t0, t1 = times[10], times[30]
        g = rec.graph_at(t0)
        events = list(rec.changes(t0, t1))
        assert events and all(t0 < t <= t1 for t, _ev in events)
        assert sorted({t for t, _ in events}) == [t for t in times if t0 < t <= t1]
        for _t, data in rec.messages(t0, t1):
            g.receive(data)
        assert g.state_digest() == digests[t1]


def test_a_recording_opens_with_the_mcap_reader_of_any_tool(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "g.mcap"
    _record(path, steps=10)
    with open(path, "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert topics == {MESSAGES, SNAPSHOTS}
        assert reader.get_header().profile == "cortex"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["cortex"]["graph"] == "rec"


def test_a_recording_cut_short_is_read_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path, steps=200, keyframe_every=50, chunk_bytes=4096)  # (many chunks)
    whole = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])  # (a crash: no summary, a chunk cut)
    with Recording(cut) as rec:
        assert rec.damaged is not None
        end = rec.end_ns
        assert min(digests) <= end < max(digests)
        # what it holds up to the cut is the replica's state then
        held = [t for t in digests if t <= end]
        assert rec.graph_at(held[-1]).state_digest() == digests[held[-1]]


def test_random_bytes_in_the_middle_are_a_warning_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path, steps=200, keyframe_every=50, chunk_bytes=4096)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = random.Random(1).randbytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with Recording(path) as whole:
        n = len(list(whole.messages()))
    with Recording(bad) as rec:
        got = list(rec.messages())  # (through every chunk: the damaged one stops it)
        assert rec.damaged is not None and len(got) < n
        assert got == [m for m in got if m[0] <= got[-1][0]]
        assert rec.graph_at(rec.end_ns).state_digest() in digests.values()


def test_what_is_not_a_recording_is_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no recording"):
        Recording(tmp_path / "none.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable MCAP recording"):
        Recording(junk)
