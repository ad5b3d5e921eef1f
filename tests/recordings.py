"""Helpers of the recording tests: a scripted recording, and where to damage one.

:func:`scripted` records a writer replica and a recording one on the in-memory hub: the
recorder's transport is tapped, so every message delivered to it is logged with a receive
time from a fake clock that it steps (years back: a recording is read long after it was made),
and a keyframe is taken now and then.
"""

from __future__ import annotations

import random
from pathlib import Path

from dsr import Graph, Hub
from dsr.recording import Recorder
from dsr.testing import FakeClock

__all__ = ["middle_of_a_chunk_of", "scripted"]


def scripted(
    path: Path, steps: int = 60, keyframe_every: int = 15, chunk_bytes: int = 1 << 18
) -> dict[int, str]:
    """Record ``steps`` rounds of writes; the recording replica's digest after each round,
    by the recorder's clock time."""
    hub = Hub(seed=5)
    clock = FakeClock(start=1_700_000_000_000_000_000, step=0)  # (stepped by hand)
    # (every replica on the fake clock, years back: a recording is read long after it was made)
    w = Graph(1, transport=hub.transport(), clock=clock)
    rec = Recorder(path, "rec", clock=clock, chunk_bytes=chunk_bytes)
    r = Graph(2, transport=rec.tap(hub.transport()), clock=clock)
    rng = random.Random(7)
    digests: dict[int, str] = {}
    rec.follow(r)

    def keyframe() -> None:
        rec.keyframe(r.snapshot())
        rec.views(r, whole=True)

    try:
        w.insert_node("root", "world")
        hub.run_until_quiet()
        keyframe()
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
            rec.views(r)
            if i % keyframe_every == keyframe_every - 1:
                keyframe()
            digests[clock.t] = r.state_digest()
    finally:
        rec.close()
        r.close()
        w.close()
    return digests


def middle_of_a_chunk_of(path: Path, topic: str) -> int:
    """The file offset of the middle of the middle chunk holding messages of ``topic``."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ids = {c.id for c in summary.channels.values() if c.topic == topic}
    chunks = [c for c in summary.chunk_indexes if ids & set(c.message_index_offsets)]
    c = chunks[len(chunks) // 2]
    return int(c.chunk_start_offset + c.chunk_length // 2)
