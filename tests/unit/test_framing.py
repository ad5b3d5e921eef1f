"""The Zenoh sample framing and key layout, as pure functions over bytes and strings."""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dsr import DSRError, default_registry, wire
from dsr.zenoh.framing import (
    BATCH,
    SEQ,
    SEQ_HEADER,
    SINGLE,
    FrameRejected,
    Gaps,
    frame,
    message_kind,
    message_sender,
    numbered,
    unframe,
)
from dsr.zenoh.keys import GraphKeys, check_graph_name, last_agent

REG = default_registry()


def _msg(sender: int) -> bytes:
    return wire.encode(wire.MsgKind.HELLO, sender, REG, 7)


@pytest.mark.parametrize("sender", [0, 1, 127, 128, 255, 256, 65535, 65536, 2**32 - 1])
def test_the_sender_is_read_without_decoding(sender: int) -> None:
    m = _msg(sender)
    assert message_sender(m) == sender
    assert message_sender(b"\x00" + m, 1) == sender
    assert wire.decode(m, REG).sender == sender


@pytest.mark.parametrize("kind", list(wire.MsgKind))
def test_the_kind_is_read_without_decoding(kind: wire.MsgKind) -> None:
    m = wire.encode(kind, 300, REG, 7)
    assert message_kind(m) == kind
    for not_one in (b"", b"\x95\x01", b"\x93\x01\x02", b"\x95\x01\xcc\x80"):
        assert message_kind(not_one) is None


def test_one_message_and_a_batch_round_trip() -> None:
    one = frame([_msg(5)])
    assert one[:1] == SINGLE and unframe(one, 5) == (False, [_msg(5)])
    many = frame([_msg(5), _msg(5), _msg(5)])
    assert many[:1] == BATCH and unframe(many, 5) == (True, [_msg(5)] * 3)


@pytest.mark.parametrize(
    ("raw", "reason"),
    [
        (frame([_msg(6)]), "sender"),  # a message of agent 6 on agent 5's key
        (frame([_msg(5), _msg(6)]), "sender"),  # one forged message in a batch
        (SINGLE + b"\x93\x01\x02", "header"),  # not a graph message
        (BATCH + b"\xc1", "batch"),  # not msgpack
        (BATCH + msgpack.packb([1, 2]), "batch"),  # not a list of payloads
        (b"\x07" + _msg(5), "frame"),  # an unknown tag
    ],
)
def test_what_is_not_the_publishers_own_is_rejected_with_its_reason(
    raw: bytes, reason: str
) -> None:
    with pytest.raises(FrameRejected) as err:
        unframe(raw, 5)
    assert err.value.reason == reason and err.value.what


def test_the_key_layout_is_written_once() -> None:
    k = GraphKeys("lab")
    assert k.all(3) == "cortex/lab/all/3" and k.all_any == "cortex/lab/all/*"
    assert k.to(2, 3) == "cortex/lab/to/2/3" and k.to_me(2) == "cortex/lab/to/2/*"
    assert k.alive(3) == "cortex/lab/alive/3" and k.snapshot(3) == "cortex/lab/snapshot/3"
    assert k.stream("camera", "rgbd") == "cortex/lab/stream/camera/rgbd"
    assert GraphKeys("lab", prefix="site1").all(3) == "site1/lab/all/3"
    assert last_agent(k.to(2, 3)) == 3 and last_agent(k.wake(3)) is None
    with pytest.raises(DSRError, match="node name 'a/b'"):
        k.stream("a/b", "rgbd")
    for bad in ("", "a/b", "x" * 65, "a*"):
        with pytest.raises(DSRError, match="it is a Zenoh key"):
            check_graph_name(bad)


def test_a_numbered_sample_carries_its_frame_after_the_header() -> None:
    one = frame([_msg(5)])
    raw = numbered(0xDEADBEEF, 7, one)
    assert raw[:1] == SEQ and raw[SEQ_HEADER:] == one
    assert int.from_bytes(raw[1:5], "big") == 0xDEADBEEF and int.from_bytes(raw[5:9], "big") == 7


@given(
    st.lists(st.booleans(), min_size=1, max_size=300),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
)
def test_gaps_count_every_sample_lost_between_two_that_arrived(
    arrived: list[bool], epoch: int, start: int
) -> None:
    """Samples numbered from any start (wrapping at 2**32), some lost on the way: the count is
    the lost ones after the first that arrived and before the last; each is reported with
    the sample after it."""
    gaps = Gaps()
    reported = 0
    for i, ok in enumerate(arrived):
        if ok:
            reported += gaps.see(3, numbered(epoch, start + i, b""))
    got = [i for i, ok in enumerate(arrived) if ok]
    expected = 0 if not got else sum(1 for i in range(got[0], got[-1]) if not arrived[i])
    assert reported == gaps.lost == expected


def test_gaps_take_repeats_late_samples_and_a_new_epoch_as_no_loss() -> None:
    gaps = Gaps()
    assert gaps.see(1, numbered(9, 1, b"")) == 0  # the first heard of the publisher
    assert gaps.see(1, numbered(9, 4, b"")) == 2  # 2 and 3 lost
    assert gaps.see(1, numbered(9, 4, b"")) == 0  # a repeat
    assert gaps.see(1, numbered(9, 3, b"")) == 0  # one that arrives late
    assert gaps.see(1, numbered(10, 50, b"")) == 0  # restarted: a new epoch
    assert gaps.see(1, numbered(10, 52, b"")) == 1
    assert gaps.see(2, numbered(9, 100, b"")) == 0  # another publisher, its own numbers
    assert gaps.lost == 3


def test_gaps_forget_publishers_rather_than_grow() -> None:
    gaps = Gaps()
    for p in range(Gaps.MAX_PUBLISHERS + 10):
        gaps.see(p, numbered(1, 1, b""))
    assert len(gaps._last) <= Gaps.MAX_PUBLISHERS
