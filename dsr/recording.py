"""Recordings of a graph in MCAP files: what a replica received, and the graph at any instant.

A :class:`Recorder` writes, on the robotics ecosystem's own container (MCAP: chunked,
zstd-compressed, indexed; the ``mcap`` package), every replication message its replica
receives, as it came off the wire, logged at its receive time (wall clock, ns), on channel
:data:`MESSAGES`; and a full snapshot of the replica on :data:`SNAPSHOTS`, once at the start
and then every ``keyframe_s`` (a keyframe). The graph's name, the wire version and the
recorder's clock drift bound go in the file's ``cortex`` metadata record. Beside them, what the
tools people already use open (:mod:`dsr.foxglove`): the RT tree on :data:`TF` as the replica
moves (:meth:`Recorder.follow`, :meth:`Recorder.views`), the tree's frames on :data:`SCENE`,
camera frames as images (:meth:`Recorder.frame`). Messages are written in chunks of
``chunk_bytes``: what a crash loses is the chunk being filled.

A :class:`Recording` reads one back without replaying it live: :meth:`Recording.graph_at`
rebuilds the graph as the recorder's replica had it at an instant (the last keyframe at or
before it, then the messages received after that keyframe up to the instant: replication
messages are CRDT updates, so one the keyframe already holds changes nothing), each message
checked as the recorder's replica checked it, at its recorded instant (:class:`RecordedClock`,
:func:`feed`), and :meth:`Recording.changes` iterates the change events between two instants.
A recording cut short (a crash, a full disk) or damaged is read up to the damage, with a
warning naming where it stops; nothing raises past the damage.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from dsr import foxglove, wire
from dsr.clock import DEFAULT_MAX_CLOCK_DRIFT_S
from dsr.errors import DSRError
from dsr.graph import Graph, Subscription
from dsr.model import ChangeEvent, EdgeKey, EventKind

__all__ = [
    "CHUNK_BYTES",
    "ENCODING",
    "KEYFRAME_S",
    "MESSAGES",
    "PROFILE",
    "SCENE",
    "SNAPSHOTS",
    "TF",
    "RecordedClock",
    "Recorder",
    "Recording",
    "RecordingError",
    "feed",
]

MESSAGES = "/cortex/messages"
SNAPSHOTS = "/cortex/snapshots"
TF = "/tf"  # foxglove.FrameTransforms: the RT tree
SCENE = "/scene"  # foxglove.SceneUpdate: a marker at each node of the tree
ENCODING = "cortex-dsr-wire"
PROFILE = "cortex"
KEYFRAME_S = 5.0
# a chunk is the unit written, compressed and lost to a crash or damage: 256 KiB is under a
# second of a busy graph's messages
CHUNK_BYTES = 1 << 18
# messages handed to a rebuilt graph at once span at most this much recorded time (far under
# any clock drift bound: each is checked against the clock of one instant in its batch)
BATCH_SPAN_NS = 1_000_000_000

log = logging.getLogger("dsr.recording")


class RecordingError(DSRError):
    """A recording cannot be written or read (not an MCAP file, not a graph's recording)."""


def _mcap() -> Any:
    try:
        import mcap.reader
        import mcap.writer
    except ImportError:  # pragma: no cover - the extra is part of dev
        raise RecordingError(
            "recordings need the mcap package: pip install -e '.[record]'"
        ) from None
    return mcap


class Recorder:
    """Writes a graph's recording to ``path`` (see the module doc). Thread-safe: the
    transport's thread logs messages while another takes keyframes; :meth:`close` ends the
    file (its summary and index) and is idempotent. If writing fails (a full disk), nothing
    raises: the recorder stops writing, :attr:`failed` says why and ``on_fail()`` is called."""

    def __init__(
        self,
        path: str | Path,
        graph: str,
        clock: Callable[[], int] = time.time_ns,
        chunk_bytes: int = CHUNK_BYTES,
        max_clock_drift: float = DEFAULT_MAX_CLOCK_DRIFT_S,
        on_fail: Callable[[], None] | None = None,
    ):
        m = _mcap()
        self._on_fail = on_fail
        self.path = Path(path)
        self.graph = graph
        self._clock = clock
        self._lock = threading.Lock()
        try:
            self._file: IO[bytes] | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"cannot write {self.path}: {exc}") from None
        self._w = m.writer.Writer(self._file, chunk_size=chunk_bytes)
        self._w.start(profile=PROFILE, library="cortex-dsr")
        self._w.add_metadata(
            "cortex",
            {
                "graph": graph,
                "wire_version": str(wire.VERSION),
                "encoding": ENCODING,
                "max_clock_drift_s": repr(float(max_clock_drift)),
            },
        )
        self._messages = self._w.register_channel(MESSAGES, ENCODING, 0, {"graph": graph})
        self._snapshots = self._w.register_channel(SNAPSHOTS, ENCODING, 0, {"graph": graph})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._dirty_rt: set[EdgeKey] = set()
        self._dirty_scene = True
        self.images = 0
        self.failed: str | None = None
        self.messages = 0
        self.keyframes = 0
        self.bytes = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def message(self, payload: bytes, at: int | None = None) -> None:
        """Log one received replication message (at its receive time: now, by default)."""
        self._add(self._messages, payload, at)

    def keyframe(self, snapshot: bytes, at: int | None = None) -> None:
        """Log a full snapshot of the replica."""
        self._add(self._snapshots, snapshot, at)
        self.keyframes += 1

    def follow(self, graph: Graph) -> Subscription:
        """Note what changes in ``graph`` (the recorder's replica) for the Foxglove channels:
        the RT edges whose pose changed, and whether the tree did. :meth:`views` writes them."""
        rt_attrs = {"rt_translation", "rt_rotation_euler_xyz"}

        def on(ev: ChangeEvent) -> None:
            key = ev.edge
            if key is None:
                if ev.kind is EventKind.DELETE_NODE:
                    self._dirty_scene = True
                return
            if key[2] != foxglove.RT:
                return
            if ev.kind is EventKind.UPDATE_EDGE_ATTR:
                if rt_attrs.intersection(ev.attrs):
                    self._dirty_rt.add(key)
            else:  # (an RT edge made or deleted: the tree changed)
                self._dirty_rt.add(key)
                self._dirty_scene = True

        return graph.subscribe(on)

    def views(self, graph: Graph, *, whole: bool = False, at: int | None = None) -> None:
        """Write the Foxglove channels of ``graph``: a ``/tf`` FrameTransforms of the RT
        edges changed since the last call (``whole``: of every RT edge), and a ``/scene``
        SceneUpdate if the tree changed (``whole``: always)."""
        t = self._clock() if at is None else at
        dirty, self._dirty_rt = self._dirty_rt, set()
        frames = foxglove.rt_frames(graph) if whole or dirty else {}
        picked = frames.values() if whole else [frames[k] for k in dirty if k in frames]
        tf = foxglove.transforms(picked, t)
        if tf is not None:
            self._add(self._channel(TF, foxglove.TRANSFORMS), tf, t)
        if whole or self._dirty_scene:
            self._dirty_scene = False
            self._add(self._channel(SCENE, foxglove.SCENE), foxglove.scene(graph, t), t)

    def frame(self, node: str, arrays: Mapping[str, Any], stamp_ns: int) -> None:
        """Write a camera stream's frame (node ``node``'s arrays, taken at ``stamp_ns``) as
        Foxglove RawImages, logged at their receive time."""
        t = self._clock()
        for topic, data in foxglove.images(node, arrays, stamp_ns):
            self._add(self._channel(topic, foxglove.IMAGE), data, t)
            self.images += 1

    def _channel(self, topic: str, schema_name: str) -> int:
        """The channel of ``topic`` (its schema and itself registered on first use; -1 once
        the file is closed, which :meth:`_add` drops)."""
        ch = self._channels.get(topic)
        if ch is not None:
            return ch
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None and self._file is not None:
                sid = self._schemas.get(schema_name)
                if sid is None:
                    sid = self._schemas[schema_name] = self._w.register_schema(
                        schema_name, foxglove.SCHEMA_ENCODING, foxglove.schema(schema_name)
                    )
                ch = self._channels[topic] = self._w.register_channel(
                    topic, foxglove.SCHEMA_ENCODING, sid
                )
        return -1 if ch is None else ch

    def _add(self, channel: int, data: bytes, at: int | None) -> None:
        t = self._clock() if at is None else at
        with self._lock:
            if self._file is None or channel < 0:
                return  # (closed: a message still in flight from the transport)
            try:
                self._w.add_message(channel, log_time=t, data=bytes(data), publish_time=t)
            except OSError as exc:  # (a full disk, a lost mount: the file ends here)
                self._fail(exc)
                return
            if channel == self._messages:
                self.messages += 1
            self.bytes += len(data)
            self.first_ns = t if self.first_ns is None else min(self.first_ns, t)
            self.last_ns = t if self.last_ns is None else max(self.last_ns, t)

    def tap(self, transport: Any) -> Any:
        """``transport``, with every message it hands its replica logged first (with the same
        capabilities: a batch delivery stays one)."""
        return (_BatchTap if hasattr(transport, "set_batch_handler") else _Tap)(transport, self)

    def now(self) -> int:
        return self._clock()

    def _fail(self, exc: OSError) -> None:
        """Writing failed (under the lock): the file is left as it is, read up to there like
        a crash's, and nothing more is written; :attr:`failed` says why."""
        self.failed = f"writing {self.path} failed: {exc}"
        log.error("%s; the recording ends there", self.failed)
        f, self._file = self._file, None
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()
        if self._on_fail is not None:
            self._on_fail()

    def close(self) -> None:
        """End the file (its summary and index); idempotent. If writing failed, now or
        before, :attr:`failed` says why (the file is read up to there)."""
        with self._lock:
            f, self._file = self._file, None
            if f is None:
                return
            try:
                self._w.finish()
                f.close()
            except OSError as exc:
                self._file = f
                self._fail(exc)


class _Tap:
    """A transport whose deliveries to the replica pass through a recorder."""

    def __init__(self, inner: Any, rec: Recorder) -> None:
        self._inner = inner
        self._rec = rec

    def open(self, agent_id: int, handler: Callable[[bytes], None]) -> None:
        rec = self._rec

        def logged(payload: bytes) -> None:
            rec.message(payload)
            handler(payload)

        self._inner.open(agent_id, logged)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class _BatchTap(_Tap):
    def set_batch_handler(self, fn: Callable[[Sequence[bytes]], None]) -> None:
        rec = self._rec

        def logged(payloads: Sequence[bytes]) -> None:
            now = rec.now()
            for p in payloads:
                rec.message(p, now)
            fn(payloads)

        self._inner.set_batch_handler(logged)


class RecordedClock:
    """The wall clock of a graph rebuilt from a recording: the recorded instant it has reached
    (ns; :func:`feed` sets it). A delta is checked against the clock of the replica that
    received it (one stamped further back than the clock drift bound is stale), so a recording
    read an hour later must be checked at its own instants, not at the reader's."""

    def __init__(self, t: int = 0) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


def feed(graph: Graph, clock: RecordedClock, items: Iterable[tuple[int, bytes]]) -> int:
    """Hand ``graph`` (on ``clock``) the recorded (log time, message) ``items``, in batches
    of at most :data:`BATCH_SPAN_NS` of recorded time, the clock at each batch's last log time:
    what the recording's replica accepted then, it accepts. Returns how many it handed."""
    batch: list[bytes] = []
    first = 0
    n = 0
    for t, data in items:
        if batch and t - first > BATCH_SPAN_NS:
            graph.receive_many(batch)
            batch = []
        if not batch:
            first = t
        clock.t = max(clock.t, t)
        batch.append(data)
        n += 1
    if batch:
        graph.receive_many(batch)
    return n


class Recording:
    """A graph's recording, opened for reading (see the module doc). ``start_ns`` is the log
    time of its first snapshot (from there on the graph is known; messages logged while the
    recorder joined come before it), ``end_ns`` its last log time. A whole file is read
    through its index (seeking to an instant reads only the chunks around it); a damaged or
    unfinished one is read once, in order, up to the damage, and ``damaged`` says where it
    stops (None: whole)."""

    def __init__(self, path: str | Path) -> None:
        m = _mcap()
        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingError(f"no recording at {self.path}")
        self.damaged: str | None = None
        self.graph = ""
        self.max_clock_drift_s = DEFAULT_MAX_CLOCK_DRIFT_S
        self._file: IO[bytes] | None = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        self._reader: Any = None
        self._records: list[tuple[int, str, bytes]] | None = None
        self._keyframes: list[int] = []
        try:
            reader = m.reader.SeekingReader(self._file, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise ValueError("no summary (the file was not finished)")
            self._reader = reader
            stats = summary.statistics
            self.start_ns, self.end_ns = stats.message_start_time, stats.message_end_time
            for ch in summary.channels.values():
                if ch.topic in (MESSAGES, SNAPSHOTS) and not self.graph:
                    self.graph = ch.metadata.get("graph", "")
            snapshots = [c for c in summary.channels.values() if c.topic == SNAPSHOTS]
            counts = stats.channel_message_counts
            if not any(counts.get(c.id, 0) for c in snapshots):
                self.close()
                raise RecordingError(f"{self.path} holds no snapshot to start from")
            first = next(reader.iter_messages(topics=[SNAPSHOTS]))[2].log_time
            self.start_ns = max(self.start_ns, first)
            self._read_metadata(reader)
        except RecordingError:
            raise
        except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on damage
            self._reader = None
            self._read_in_order(str(exc))
            if not self._keyframes:
                self.close()
                raise RecordingError(
                    f"{self.path} holds no snapshot to start from" + self._why()
                ) from None

    def _read_metadata(self, reader: Any) -> None:
        """The recorder's settings from the ``cortex`` metadata record (defaults without)."""
        for rec in reader.iter_metadata():
            if rec.name == "cortex":
                self.graph = self.graph or rec.metadata.get("graph", "")
                try:
                    drift = float(rec.metadata.get("max_clock_drift_s", "nan"))
                except ValueError:
                    drift = float("nan")
                if drift > 0:
                    self.max_clock_drift_s = drift

    def _why(self) -> str:
        return f" ({self.damaged})" if self.damaged else ""

    def _read_in_order(self, why: str) -> None:
        from mcap.reader import NonSeekingReader

        assert self._file is not None
        self._file.seek(0)
        records: list[tuple[int, str, bytes]] = []
        try:
            reader = NonSeekingReader(self._file, validate_crcs=True)
            for _s, channel, message in reader.iter_messages(log_time_order=False):
                if channel.topic in (MESSAGES, SNAPSHOTS):
                    records.append((message.log_time, channel.topic, message.data))
                    self.graph = self.graph or channel.metadata.get("graph", "")
            self.damaged = f"not finished ({why}): read in full, in order"
        except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on damage
            if not records:
                self.close()
                raise RecordingError(
                    f"{self.path} is not a readable MCAP recording: {exc}"
                ) from None
            self.damaged = (
                f"damaged or cut short after {len(records)} messages, "
                f"{(records[-1][0] - records[0][0]) / 1e9:.3f} s in: {exc}"
            )
        log.warning("%s: %s; read up to there", self.path, self.damaged)
        try:
            self._file.seek(0)
            self._read_metadata(NonSeekingReader(self._file, validate_crcs=True))
        except Exception:  # noqa: BLE001 - damaged past the metadata: the defaults stand
            pass
        records.sort(key=lambda r: r[0])
        self._records = records
        self._keyframes = [t for t, topic, _d in records if topic == SNAPSHOTS]
        if records and self._keyframes:
            self.start_ns, self.end_ns = self._keyframes[0], records[-1][0]

    def close(self) -> None:
        f, self._file = self._file, None
        if f is not None:
            f.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def keyframes(self) -> list[int]:
        """Log times of the snapshots (ns; of an indexed file, read from it on each call)."""
        if self._records is not None:
            return list(self._keyframes)
        return [t for t, _data in self._iter(SNAPSHOTS, None, None)]

    def keyframe_at(self, at: int) -> tuple[int, bytes] | None:
        """The last snapshot logged at or before ``at`` (ns), with its log time (None: none
        is): an indexed file reads backwards from ``at`` through the chunks until it meets one
        (a seek is a few chunks' read)."""
        return self.last(SNAPSHOTS, at)

    def last(self, topic: str, at: int) -> tuple[int, bytes] | None:
        """The last message on ``topic`` logged at or before ``at`` (ns), with its log time
        (None: none is). A damaged file, read in order, keeps the graph's channels only: its
        other topics (images) give None."""
        if self._records is not None:
            if topic not in (MESSAGES, SNAPSHOTS):
                return None
            found = None
            for t, top, data in self._records:
                if t > at:
                    break
                if top == topic:
                    found = (t, data)
            return found
        try:
            for _s, _c, msg in self._reader.iter_messages(
                topics=[topic], ending_at=at, reverse=True
            ):
                return msg.log_time, msg.data
        except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on damage
            self._damaged_chunk(exc)
        return None

    def _damaged_chunk(self, exc: Exception) -> None:
        """A damaged chunk inside a whole file: what comes before it stands (warned once)."""
        if self.damaged is None:
            self.damaged = f"a damaged chunk: {exc}"
            log.warning("%s: %s; read up to it", self.path, self.damaged)

    def _iter(self, topic: str, t0: int | None, t1: int | None) -> Iterator[tuple[int, bytes]]:
        """(log time, data) on ``topic`` in ``(t0, t1]``, in log-time order."""
        if self._records is not None:
            for t, top, data in self._records:
                if top == topic and (t0 is None or t > t0) and (t1 is None or t <= t1):
                    yield t, data
            return
        try:
            for _s, _c, msg in self._reader.iter_messages(
                topics=[topic], starting_after=t0, ending_at=t1
            ):
                yield msg.log_time, msg.data
        except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on damage
            self._damaged_chunk(exc)

    def messages(self, t0: int | None = None, t1: int | None = None) -> Iterator[tuple[int, bytes]]:
        """The replication messages logged in ``(t0, t1]`` (ns; None: from the start / to
        the end), with their log times, in log-time order."""
        return self._iter(MESSAGES, t0, t1)

    def graph_at(self, at: int | None = None) -> Graph:
        """A local graph as the recorder's replica had it at ``at`` (ns; None: the end)."""
        g, _clock = self._rebuilt(self.end_ns if at is None else at)
        return g

    def replica(self, at: int, graph: Graph, clock: RecordedClock) -> int:
        """Bring ``graph`` (an empty replica on ``clock``) to the state the recording's replica
        had at ``at``: the keyframe before it, then the messages after that keyframe up to
        ``at`` (from the keyframe's own instant on: a message logged with it may be newer than
        it, and one it holds changes nothing). Returns the keyframe's log time."""
        found = self.keyframe_at(at)
        if found is None:
            raise RecordingError(
                f"{at} is before the recording's first snapshot (it starts at {self.start_ns}, "
                f"{(self.start_ns - at) / 1e9:.3f} s later)"
            )
        kf, snap = found
        clock.t = kf
        graph.receive(snap)
        feed(graph, clock, self.messages(kf - 1, at))
        clock.t = max(clock.t, at)
        return kf

    def _rebuilt(self, at: int) -> tuple[Graph, RecordedClock]:
        clock = RecordedClock()
        g = Graph(0, self.graph or "world", clock=clock, max_clock_drift=self.max_clock_drift_s)
        self.replica(at, g, clock)
        return g, clock

    def changes(self, t0: int, t1: int) -> Iterator[tuple[int, ChangeEvent]]:
        """The change events of the graph between ``t0`` and ``t1`` (ns), each with the log
        time of the message that made it: the graph at ``t0``, then each message after it."""
        g, clock = self._rebuilt(t0)
        seen: list[ChangeEvent] = []
        sub = g.subscribe(seen.append)
        try:
            for t, data in self.messages(t0, t1):
                clock.t = max(clock.t, t)
                g.receive(data)
                for ev in seen:
                    yield t, ev
                seen.clear()
        finally:
            sub.cancel()
