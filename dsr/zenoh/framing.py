"""How graph messages travel in Zenoh samples: pure functions over bytes.

A sample holds one graph message (tag ``0x00`` then the message) or a batch the sender
coalesced (tag ``0x01`` then a msgpack list of messages). The receiver checks every message's
sender field against the agent its key names before the replica decodes it, so an agent can
only speak for itself.

A replica's broadcasts are numbered: tag ``0x02``, the publisher's epoch (4 bytes, a random
number drawn when its transport opens) and the sample's sequence number (4 bytes, from 1),
both big-endian, then one of the samples above. Zenoh delivers one publisher's samples in
order but drops some under congestion (its default), and the replica's broadcast channel
drops its oldest when full: a receiver finds each such loss as a gap in the numbers
(:class:`Gaps`) instead of waiting for anti-entropy to stumble on it. A new epoch is a new
incarnation of the publisher (a restart), not a loss.
"""

from __future__ import annotations

from collections.abc import Sequence

import msgpack

__all__ = [
    "BATCH",
    "SEQ",
    "SEQ_HEADER",
    "SINGLE",
    "FrameRejected",
    "Gaps",
    "frame",
    "message_kind",
    "message_sender",
    "numbered",
    "unframe",
]

SINGLE, BATCH, SEQ = b"\x00", b"\x01", b"\x02"
SEQ_HEADER = 9
"""The bytes a numbered sample adds before its frame: the tag, the epoch, the number."""
_SEQ_MOD = 1 << 32


class FrameRejected(Exception):
    """A sample that does not carry graph messages of its publisher: ``reason`` is the
    refusal's kind (one log line per kind and interval), ``what`` says what arrived."""

    def __init__(self, reason: str, what: str) -> None:
        super().__init__(f"{reason}: {what}")
        self.reason = reason
        self.what = what


def frame(parts: Sequence[bytes]) -> bytes:
    """One sample's bytes for one or several messages."""
    if len(parts) == 1:
        return SINGLE + parts[0]
    packed: bytes = msgpack.packb(list(parts), use_bin_type=True)
    return BATCH + packed


def numbered(epoch: int, seq: int, framed: bytes) -> bytes:
    """``framed`` (a :func:`frame`) as sample ``seq`` of a publisher's ``epoch``."""
    head = (epoch % _SEQ_MOD).to_bytes(4, "big") + (seq % _SEQ_MOD).to_bytes(4, "big")
    return SEQ + head + framed


class Gaps:
    """The numbered samples of each publisher found missing: the losses between it and here.

    :meth:`see` takes each numbered sample's header as it arrives and says how many samples
    of its publisher were skipped just before it (0 for the first one heard of an epoch, for
    a repeat, and for one that arrives late: only a number past the next one is a loss). It
    remembers a bounded number of publishers (past it, it forgets them all: forged keys
    cannot make it grow)."""

    MAX_PUBLISHERS = 4096

    def __init__(self) -> None:
        self._last: dict[int, tuple[int, int]] = {}  # publisher -> (epoch, highest number)
        self.lost = 0

    def see(self, publisher: int, raw: bytes) -> int:
        """The samples of ``publisher`` lost before the numbered sample ``raw``."""
        epoch = int.from_bytes(raw[1:5], "big")
        seq = int.from_bytes(raw[5:9], "big")
        last = self._last.get(publisher)
        if last is None and len(self._last) >= self.MAX_PUBLISHERS:
            self._last.clear()
        if last is None or last[0] != epoch:
            self._last[publisher] = (epoch, seq)
            return 0
        ahead = (seq - last[1]) % _SEQ_MOD
        if ahead == 0 or ahead >= _SEQ_MOD // 2:  # a repeat, or one overtaken: no loss
            return 0
        self._last[publisher] = (epoch, seq)
        self.lost += ahead - 1
        return ahead - 1


def message_kind(b: bytes, at: int = 0) -> int | None:
    """The kind field of a graph message starting at ``b[at]`` (msgpack ``[VERSION, kind,
    sender, ...]``), read without decoding the message; None if it is not there."""
    if len(b) < at + 3 or b[at] != 0x95 or b[at + 1] > 0x7F or b[at + 2] > 0x7F:
        return None
    return b[at + 2]


def message_sender(b: bytes, at: int = 0) -> int | None:
    """The sender field of a graph message starting at ``b[at]`` (msgpack ``[VERSION, kind,
    sender, ...]``), read without decoding the message; None if it is not there."""
    if len(b) < at + 4 or b[at] != 0x95 or b[at + 1] > 0x7F or b[at + 2] > 0x7F:
        return None
    tag, i = b[at + 3], at + 4
    if tag <= 0x7F:
        return tag
    width = {0xCC: 1, 0xCD: 2, 0xCE: 4}.get(tag)
    if width is None or len(b) < i + width:
        return None
    return int.from_bytes(b[i : i + width], "big")


def _wrong_sender(sender: int | None, publisher: int) -> FrameRejected:
    if sender is None:
        return FrameRejected(
            "header", "a frame that is not a graph message (no [version, kind, sender, ...] header)"
        )
    return FrameRejected("sender", f"a message of agent {sender} on agent {publisher}'s key")


def unframe(raw: bytes, publisher: int) -> tuple[bool, list[bytes]]:
    """The messages of a sample published by agent ``publisher``, and whether it was a batch.

    Raises FrameRejected for an unknown tag, a malformed batch, or a message whose sender is
    not ``publisher``.
    """
    tag = raw[:1]
    if tag == SINGLE:
        sender = message_sender(raw, 1)
        if sender != publisher:
            raise _wrong_sender(sender, publisher)
        return False, [raw[1:]]
    if tag == BATCH:
        try:
            parts = msgpack.unpackb(raw[1:], raw=False)
            if type(parts) is not list or not all(type(p) is bytes for p in parts):
                raise ValueError("not a list of payloads")
        except Exception as exc:  # noqa: BLE001 - msgpack raises several unrelated types on hostile bytes
            raise FrameRejected("batch", f"a malformed batch: {str(exc)[:100]}") from None
        for p in parts:
            sender = message_sender(p)
            if sender != publisher:
                raise _wrong_sender(sender, publisher)
        return True, parts
    raise FrameRejected("frame", "a message with an unknown frame tag")
