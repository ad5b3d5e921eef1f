"""Streams: large or high-rate binary data (RGB-D frames) beside the graph, not in it.

Every replica would receive every frame if frames were attributes, and frames would hold up
small updates. A stream travels on its own Zenoh key, ``cortex/<graph>/stream/<node>/<name>``,
published with congestion control DROP (a slow reader loses frames, never slows the writer),
and readers keep only the latest frame. The graph node gets the stream's metadata
(``stream_key``, sizes, intrinsics) and, at a low rate, ``stream_last_timestamp`` and
``stream_frame_count``.

A frame is a set of named numpy arrays with one timestamp; on the wire a small msgpack header
followed by the raw array buffers, which the reader wraps with ``numpy.frombuffer`` (no copy).
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from dsr._admit import cut
from dsr.errors import DSRError
from dsr.graph import Graph
from dsr.model import NodeRef
from dsr.rtmath import Array
from dsr.zenoh.keys import GraphKeys

__all__ = ["Frame", "StreamReader", "StreamWriter", "StreamsTap", "stream_key"]

_HDR = struct.Struct("<I")  # header length
MAX_HEADER = 64 * 1024


def stream_key(graph: str, node: str, name: str) -> str:
    return GraphKeys(graph).stream(node, name)


@dataclass(frozen=True)
class Frame:
    """One frame: ``arrays`` are read-only views over the received buffer."""

    seq: int
    timestamp_ns: int
    arrays: Mapping[str, Array]

    def __getitem__(self, name: str) -> Array:
        return self.arrays[name]


MAX_ARRAYS = 64


def encode_frame(seq: int, ts: int, arrays: Mapping[str, Array]) -> bytes:
    meta = []
    bufs = []
    for name, a in arrays.items():
        arr = np.ascontiguousarray(a)
        meta.append([name, arr.dtype.str, list(arr.shape)])
        bufs.append(arr.data)
    header = msgpack.packb([seq, ts, meta], use_bin_type=True)
    return b"".join([_HDR.pack(len(header)), header, *bufs])


def _array_spec(entry: object) -> tuple[str, np.dtype[Any], list[int]]:
    """One array's (name, dtype, shape) from a frame header, checked: it comes from another
    process. Only plain numeric dtypes (bool, ints, floats, complex) are taken."""
    if not isinstance(entry, list) or len(entry) != 3:
        raise DSRError(f"stream frame array entry {cut(entry)} is not [name, dtype, shape]")
    name, dtype, shape = entry
    if not isinstance(name, str) or not isinstance(dtype, str) or not isinstance(shape, list):
        raise DSRError(f"stream frame array entry {cut(entry)} is not [name, dtype, shape]")
    try:
        dt = np.dtype(dtype)
    except (TypeError, ValueError):
        raise DSRError(f"stream frame array {name!r}: unknown dtype {cut(dtype)}") from None
    if dt.kind not in "biufc" or dt.fields is not None or dt.subdtype is not None:
        raise DSRError(f"stream frame array {name!r}: dtype {dtype!r} is not a plain number")
    if len(shape) > 8 or not all(isinstance(d, int) and 0 <= d < 2**31 for d in shape):
        raise DSRError(f"stream frame array {name!r}: bad shape {cut(shape)}")
    return name, dt, shape


def decode_frame(raw: bytes | memoryview) -> Frame:
    mv = memoryview(raw)
    if len(mv) < 4:
        raise DSRError("stream frame too short")
    (n,) = _HDR.unpack(mv[:4])
    if n > MAX_HEADER or 4 + n > len(mv):
        raise DSRError("stream frame header is malformed")
    try:
        seq, ts, meta = msgpack.unpackb(mv[4 : 4 + n], raw=False)
    except Exception as exc:  # noqa: BLE001 - msgpack raises several unrelated types on bad bytes
        raise DSRError(f"stream frame header is malformed: {exc}") from None
    if not isinstance(seq, int) or not isinstance(ts, int) or not isinstance(meta, list):
        raise DSRError("stream frame header is malformed: [seq, timestamp, arrays] expected")
    if len(meta) > MAX_ARRAYS:
        raise DSRError(f"stream frame has {len(meta)} arrays, more than {MAX_ARRAYS}")
    off = 4 + n
    arrays: dict[str, Array] = {}
    for entry in meta:
        name, dt, shape = _array_spec(entry)
        count = int(np.prod(shape)) if shape else 1
        size = count * dt.itemsize
        if off + size > len(mv):
            raise DSRError(f"stream frame truncated in array {name!r}")
        arrays[name] = np.frombuffer(mv, dtype=dt, count=count, offset=off).reshape(shape)
        off += size
    return Frame(int(seq), int(ts), arrays)


class StreamWriter:
    """Publishes frames of node ``node``'s stream ``name`` and keeps its metadata in the graph.

    ``meta`` holds extra metadata attributes (``stream_width``, ``stream_fx``, ...), written
    once; the frame count and last timestamp are written every ``meta_every`` seconds.
    """

    def __init__(
        self,
        session: Any,
        graph: Graph,
        node: NodeRef,
        name: str,
        *,
        meta: Mapping[str, Any] | None = None,
        meta_every: float = 1.0,
        encoding: str = "raw",
    ) -> None:
        import zenoh

        self.graph = graph
        n = graph.get_node(node)
        self.node = n.name
        self.key = stream_key(graph.name, n.name, name)
        self._pub = session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.DROP, express=True
        )
        self.seq = 0
        self.meta_every = meta_every
        self._last_meta = 0.0
        graph.update_node(
            self.node, {"stream_key": self.key, "stream_encoding": encoding, **(meta or {})}
        )

    def publish(self, arrays: Mapping[str, Array], timestamp_ns: int | None = None) -> int:
        """Send one frame; returns its sequence number."""
        self.seq += 1
        ts = time.time_ns() if timestamp_ns is None else timestamp_ns
        self._pub.put(encode_frame(self.seq, ts, arrays))
        now = time.monotonic()
        if now - self._last_meta >= self.meta_every:
            self._last_meta = now
            self.graph.update_node(
                self.node, {"stream_last_timestamp": ts, "stream_frame_count": self.seq}
            )
        return self.seq

    def close(self) -> None:
        self._pub.undeclare()


class StreamReader:
    """Keeps the latest frame of a stream (older ones are dropped, never queued)."""

    def __init__(self, session: Any, key: str) -> None:
        self.key = key
        self._latest: bytes | None = None
        self._seq_seen = 0
        self._cv = threading.Condition()
        self.received = 0
        self.malformed = 0
        self._sub = session.declare_subscriber(key, self._on_sample)

    @classmethod
    def of_node(cls, session: Any, graph: Graph, node: NodeRef) -> StreamReader:
        """The reader of the stream whose key the node's ``stream_key`` attribute names."""
        key = graph.get_attr(node, "stream_key", None)
        if not isinstance(key, str):
            raise DSRError(f"node {node!r} has no stream_key attribute: it publishes no stream")
        return cls(session, key)

    def _on_sample(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        with self._cv:
            self._latest = data
            self.received += 1
            self._cv.notify_all()

    def latest(self) -> Frame | None:
        """The newest frame received, or None."""
        with self._cv:
            raw = self._latest
        if raw is None:
            return None
        try:
            return decode_frame(raw)
        except DSRError:
            self.malformed += 1
            return None

    def wait(self, timeout: float) -> Frame | None:
        """The next frame newer than the last one returned by wait(); None on timeout."""
        deadline = time.monotonic() + timeout
        while True:
            with self._cv:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)
            f = self.latest()
            if f is not None and f.seq != self._seq_seen:
                self._seq_seen = f.seq
                return f

    def close(self) -> None:
        self._sub.undeclare()


class StreamsTap:
    """Every stream of graph ``graph``, frame by frame: ``on_frame(node, stream, frame)`` on
    Zenoh's thread for each frame that arrives (a malformed one is counted and skipped; the
    publisher drops frames a slow tap cannot take, as for any reader)."""

    def __init__(
        self, session: Any, graph: str, on_frame: Callable[[str, str, Frame], None]
    ) -> None:
        self.received = 0
        self.malformed = 0
        self._on_frame = on_frame
        self._sub = session.declare_subscriber(GraphKeys(graph).streams, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        parts = str(sample.key_expr).split("/")
        try:
            frame = decode_frame(sample.payload.to_bytes())
        except DSRError:
            self.malformed += 1
            return
        self.received += 1
        self._on_frame(parts[-2], parts[-1], frame)

    def close(self) -> None:
        self._sub.undeclare()
