"""The outbound side of a transport: a token bucket for inline puts and a coalescing sender.

At a low rate (a token left, nothing queued or being put) a payload is put by the writing
thread itself: it saves a thread hand-off. At a high rate (past ``rate_hz`` samples per
second) it is queued, and one sender thread drains the bounded queue at most once per
``1 / rate_hz`` s, coalescing each run of payloads for one key into one sample (one
:func:`~dsr.zenoh.framing.frame`): a sample costs every receiver far more than the payload
in it, so under load a replica sends fewer, fuller samples, and a write waits at most
``1 / rate_hz`` s for its turn. Payloads leave in the order they were sent, whatever their
key: an anti-entropy reply that overtook a delta sent before it would supersede the delta's
value at the receiver, which would never see it. A full queue blocks the writer for at most
``send_timeout`` and then drops the payload, counted in :attr:`Sender.dropped`; anti-entropy
repairs any loss. A payload may be a producer, called when the sender gets to it (None:
nothing to send any more), so that updates gather in the replica meanwhile.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable

from dsr.errors import DSRError
from dsr.zenoh.framing import frame

__all__ = ["DEFAULT_RATE_HZ", "INLINE_BURST", "MAX_BATCH_BYTES", "Producer", "Sender"]

Producer = Callable[[], bytes | None]
"""Makes a payload when the sender gets to it (None: nothing to send any more)."""

log = logging.getLogger("dsr.zenoh")

MAX_BATCH_BYTES = 1 << 20
DEFAULT_RATE_HZ = 1000.0
"""Samples put at once by the writing thread (a token bucket of this rate, INLINE_BURST deep);
past it, payloads queue and leave together at most this often. A 1 kHz control loop's writes
leave at once; on 2 cores, 4 replicas writing 5,000 attributes/s each hold 19,400 writes/s
in all at 1,000 Hz and 17,900 at 3,000 Hz, with a lag 3 times smaller (benchmarks/README.md;
500 Hz: 18,800 and smaller still)."""
INLINE_BURST = 4.0


class Sender:
    """Puts payloads with ``put(key, sample_bytes)``: inline or on its own thread (``name``
    says whose, in logs and in the thread's name)."""

    def __init__(
        self,
        put: Callable[[str, bytes], None],
        *,
        name: str,
        queue_size: int,
        send_timeout: float,
        max_message_bytes: int,
        rate_hz: float = DEFAULT_RATE_HZ,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"a sender's rate_hz must be > 0, got {rate_hz}")
        self._put = put
        self.rate_hz = float(rate_hz)
        self._gap = 1.0 / self.rate_hz
        self.name = name
        self.send_timeout = send_timeout
        self.max_message_bytes = max_message_bytes
        self._queue: queue.Queue[tuple[str, bytes | Producer] | None] = queue.Queue(queue_size)
        self._lock = threading.Lock()  # held while putting: inline puts and batches in order
        self._tokens = INLINE_BURST
        self._tokens_at = 0.0
        # payloads queued and not put yet (one the sender thread took out of the queue
        # included): an inline put waits behind them, or it would overtake them
        self._unsent = 0
        self._unsent_lock = threading.Lock()
        self._put_at = 0.0  # when the last sample was put
        self._closed = False
        self.dropped = 0
        self._thread = threading.Thread(target=self._loop, name=f"dsr-send {name}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Send nothing more; the thread ends after what it already took."""
        self._closed = True
        try:
            self._queue.put_nowait(None)
        except queue.Full:
            pass
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def idle(self) -> bool:
        """Whether nothing waits in the queue (the sender may still be putting a batch)."""
        return self._queue.empty()

    def send(self, key: str, payload: bytes | Producer) -> None:
        """Put ``payload`` on ``key``: now, or queued behind what waits."""
        if self._closed:
            return
        if isinstance(payload, bytes) and len(payload) > self.max_message_bytes:
            raise DSRError(
                f"a message of {len(payload)} bytes exceeds the limit of "
                f"{self.max_message_bytes}; send large data as a stream (dsr.zenoh.streams)"
            )
        # (Several writing threads may race on the tokens; the bucket is a rate, not an
        # invariant.)
        now = time.monotonic()
        tokens = min(INLINE_BURST, self._tokens + (now - self._tokens_at) * self.rate_hz)
        self._tokens_at = now
        if tokens >= 1.0 and not self._unsent and self._lock.acquire(blocking=False):
            try:
                if not self._unsent:
                    self._tokens = tokens - 1.0
                    data = payload if isinstance(payload, bytes) else payload()
                    if data is not None:
                        self._put(key, frame((data,)))
                        self._put_at = now
                    return
            finally:
                self._lock.release()
        self._tokens = tokens
        with self._unsent_lock:
            self._unsent += 1
        try:
            self._queue.put((key, payload), timeout=self.send_timeout)
        except queue.Full:
            with self._unsent_lock:
                self._unsent -= 1
            self.dropped += 1
            log.warning(
                "%s: outbound queue full for %.1f s; dropped a message",
                self.name,
                self.send_timeout,
            )

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            with self._lock:  # producers run here: in order with the inline puts
                # (held while lingering: a payload sent meanwhile queues behind this one)
                gap = self._put_at + self._gap - time.monotonic()
                if gap > 0:
                    time.sleep(gap)  # what is written meanwhile gathers into this sample
                items = [item]
                size = 0
                stop = False
                while size < MAX_BATCH_BYTES:  # coalesce whatever else is already waiting
                    try:
                        nxt = self._queue.get_nowait()
                    except queue.Empty:
                        break
                    if nxt is None:
                        stop = True
                        break
                    items.append(nxt)
                    p = nxt[1]
                    size += len(p) if isinstance(p, bytes) else 1024
                try:
                    # runs of one key share a sample; the samples keep the payloads' order
                    # (a reply that overtook a delta sent before it would supersede its value)
                    runs: list[tuple[str, list[bytes]]] = []
                    for key, p in items:
                        data = p if isinstance(p, bytes) else p()
                        if data is None:
                            continue
                        if runs and runs[-1][0] == key:
                            runs[-1][1].append(data)
                        else:
                            runs.append((key, [data]))
                    for key, parts in runs:
                        self._put(key, frame(parts))
                finally:
                    with self._unsent_lock:
                        self._unsent -= len(items)
                self._put_at = time.monotonic()
            if stop:
                return
