"""The outbound sender: inline at a low rate, coalesced past its rate, in order, nothing lost."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from dsr import default_registry, wire
from dsr.zenoh.framing import unframe
from dsr.zenoh.sender import INLINE_BURST, Sender


class Wire:
    """Stands in for Zenoh's put: every sample (when, on which thread, its payloads)."""

    def __init__(self) -> None:
        self.samples: list[tuple[float, str, list[bytes]]] = []
        self._cv = threading.Condition()

    def put(self, key: str, sample: bytes) -> None:
        _, parts = unframe(sample, 7)
        with self._cv:
            self.samples.append((time.monotonic(), threading.current_thread().name, parts))
            self._cv.notify_all()

    def wait_for_payloads(self, n: int, timeout: float) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: sum(len(p) for *_, p in self.samples) >= n, timeout)


def _payload(i: int) -> bytes:
    return wire.encode(wire.MsgKind.HELLO, 7, default_registry(), i)


def _sender(w: Wire, rate_hz: float) -> Sender:
    s = Sender(w.put, name="test", queue_size=10_000, send_timeout=1.0,
               max_message_bytes=1 << 20, rate_hz=rate_hz)  # fmt: skip
    s.start()
    return s


def test_past_its_rate_a_sender_coalesces_and_keeps_every_payload_in_order() -> None:
    w = Wire()
    writer_done = threading.Event()
    put = w.put

    def held_put(key: str, sample: bytes) -> None:
        # the sender thread's first sample waits until the writer is done: whatever is written
        # meanwhile must queue behind it and leave together, however fast this machine is
        if threading.current_thread().name.startswith("dsr-send"):
            writer_done.wait(10.0)
        put(key, sample)

    s = Sender(held_put, name="test", queue_size=10_000, send_timeout=1.0,
               max_message_bytes=1 << 20, rate_hz=200.0)  # fmt: skip
    s.start()
    for i in range(2000):  # as fast as the loop goes: far past 200 Hz
        s.send("k", _payload(i))
    writer_done.set()
    assert w.wait_for_payloads(2000, 10.0)
    s.stop()
    assert [p for *_, ps in w.samples for p in ps] == [_payload(i) for i in range(2000)]
    queued = [t for t, name, _ in w.samples if name.startswith("dsr-send")]
    # the inline burst, then the held sample and what gathered behind it
    assert len(w.samples) - len(queued) <= INLINE_BURST + 1
    assert len(queued) <= 3
    # samples off the sender's thread leave at most once per 1 / rate
    assert all(b - a >= 1 / 200.0 - 1e-4 for a, b in itertools.pairwise(queued))


def test_below_its_rate_every_payload_leaves_at_once_on_the_writers_thread() -> None:
    w = Wire()
    s = _sender(w, rate_hz=1000.0)
    for i in range(20):
        s.send("k", _payload(i))
        assert len(w.samples) == i + 1  # put before send returned
        time.sleep(0.002)  # the writer's own pace: 500 Hz at most, half the sender's rate
    s.stop()
    assert [len(ps) for *_, ps in w.samples] == [1] * 20
    assert {name for _, name, _ in w.samples} == {threading.current_thread().name}


def test_a_sender_rate_must_be_positive() -> None:
    with pytest.raises(ValueError, match="rate_hz must be > 0"):
        Sender(lambda k, b: None, name="x", queue_size=1, send_timeout=1.0,
               max_message_bytes=1, rate_hz=0.0)  # fmt: skip


def test_payloads_for_different_keys_leave_in_the_order_they_were_sent() -> None:
    w = Wire()
    keys: list[str] = []
    put = w.put

    def keyed(key: str, sample: bytes) -> None:
        keys.append(key)
        put(key, sample)

    s = Sender(keyed, name="test", queue_size=100, send_timeout=1.0,
               max_message_bytes=1 << 20, rate_hz=1.0)  # fmt: skip
    s.start()
    order = [("all", 0), ("all", 1), ("to", 2), ("all", 3), ("to", 4), ("all", 5), ("to", 6),
             ("to", 7), ("all", 8)]  # fmt: skip
    for key, i in order:  # past the inline burst they queue and leave together
        s.send(key, _payload(i))
    assert w.wait_for_payloads(len(order), 10.0)
    s.stop()
    assert [p for *_, ps in w.samples for p in ps] == [_payload(i) for _, i in order]
    assert len(keys) < len(order)  # (the last five waited for the sender: a run shared one)


def test_an_inline_put_waits_for_a_payload_the_sender_thread_took_but_did_not_put() -> None:
    w = Wire()
    s = Sender(w.put, name="test", queue_size=100, send_timeout=1.0,
               max_message_bytes=1 << 20, rate_hz=1.0)  # fmt: skip
    took, go = threading.Event(), threading.Event()
    get = s._queue.get

    def held_get(*args: object, **kw: object) -> object:
        item = get(*args, **kw)  # type: ignore[arg-type]
        if item is not None:
            took.set()
            go.wait(10.0)  # the sender thread holds the payload, not yet its lock
        return item

    s._queue.get = held_get  # type: ignore[method-assign,assignment]
    s.start()
    s._tokens, s._tokens_at = 0.0, time.monotonic()  # no token: the first payload queues
    s.send("to", _payload(1))
    assert took.wait(10.0)
    s._tokens = INLINE_BURST  # a token now: the next payload could go inline, ahead of it
    s.send("all", _payload(2))
    go.set()
    assert w.wait_for_payloads(2, 10.0)
    s.stop()
    assert [p for *_, ps in w.samples for p in ps] == [_payload(1), _payload(2)]
