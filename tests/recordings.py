"""Helpers of the recording tests (what damages a recording where it matters)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["middle_of_a_chunk_of"]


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
