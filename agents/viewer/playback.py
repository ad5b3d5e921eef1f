"""A recording in the viewer (``cortex viewer --file FILE.mcap``): the graph at a slider's instant.

The page is the live viewer's, drawn from a local graph that :class:`Playback` keeps at the
instant the slider names: moving forward hands it the recorded messages in between (each
checked at its recorded instant, as :mod:`dsr.recording` does; their change events redraw what
they touch, as a live graph's do); moving back, or far ahead, rebuilds the graph from the
keyframe before the instant and puts the new one in the old one's place (every page then
redraws in full). Play runs the recording on at its pace from where the slider is. Every
browser looking shares one position. Nothing is written. :class:`RecordedFrames` gives the
camera tab the recorded images at the instant; :mod:`agents.viewer.recorded` serves it all.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from agents.viewer.frames import CHANNELS, depth_image, encode_jpeg
from dsr import Graph
from dsr.errors import DSRError
from dsr.foxglove import image_array, image_topic
from dsr.recording import RecordedClock, Recording, feed
from dsr.zenoh.streams import Frame

__all__ = ["FORWARD_S", "PLAY_HZ", "Playback", "RecordedFrames"]

FORWARD_S = 10.0
"""A move forward by at most this much is played on; a longer one rebuilds from a keyframe."""
PLAY_HZ = 20.0


class Playback:
    """The graph of ``recording`` at an instant (``at_s``, seconds from its start), starting at
    its start. ``on_graph(graph)`` is called when a rebuild puts a new graph in place."""

    def __init__(
        self, recording: Recording, on_graph: Callable[[Graph], None] | None = None
    ) -> None:
        self.recording = recording
        self.on_graph = on_graph
        self.span_s = (recording.end_ns - recording.start_ns) / 1e9
        self.speed = 1.0
        self._lock = threading.Lock()
        self._t = recording.start_ns
        self.graph, self._clock = self._rebuilt(self._t)
        self._playing = threading.Event()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def at_s(self) -> float:
        return float(self._t - self.recording.start_ns) / 1e9

    @property
    def now_ns(self) -> int:
        """The instant shown (ns, the recording's log time)."""
        return int(self._t)

    @property
    def playing(self) -> bool:
        return self._playing.is_set()

    def _rebuilt(self, t: int) -> tuple[Graph, RecordedClock]:
        rec = self.recording
        clock = RecordedClock()
        g = Graph(0, rec.graph or "world", clock=clock, max_clock_drift=rec.max_clock_drift_s)
        rec.replica(t, g, clock)
        return g, clock

    def seek(self, at_s: float) -> None:
        """Show the graph at ``at_s`` (clamped to the recording)."""
        at_s = min(max(float(at_s), 0.0), self.span_s)
        rec = self.recording
        with self._lock:
            t = rec.start_ns + round(at_s * 1e9)
            if t == self._t:
                return
            if self._t < t <= self._t + FORWARD_S * 1e9:
                feed(self.graph, self._clock, rec.messages(self._t, t))
                self._clock.t = max(self._clock.t, t)
                self._t = t
                return
            g, clock = self._rebuilt(t)
            self.graph, self._clock, self._t = g, clock, t
        if self.on_graph is not None:
            self.on_graph(g)

    def play(self) -> None:
        """Run on from here at ``speed`` times the recorded pace, until the end or pause."""
        if self.at_s >= self.span_s:
            self.seek(0.0)
        self._playing.set()
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._run, name="playback", daemon=True)
            self._thread.start()

    def pause(self) -> None:
        self._playing.clear()

    def _run(self) -> None:
        last = time.monotonic()
        while self._playing.is_set() and not self._closed.wait(1.0 / PLAY_HZ):
            now = time.monotonic()
            self.seek(self.at_s + (now - last) * self.speed)
            last = now
            if self.at_s >= self.span_s:
                self._playing.clear()

    def close(self) -> None:
        self._playing.clear()
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class RecordedFrames:
    """The camera images of a recording (``cortex record --streams``) at the playback's
    instant, for the viewer's camera tab: the same calls as the live
    :class:`~agents.viewer.frames.FrameSource`. Each image is the last one the recording
    logged at or before the instant; it is read on its own file handle (the playback reads on
    another thread) and encoded once per image shown. ``received`` changes when the image
    shown does (what the page's MJPEG stream polls)."""

    def __init__(self, path: Path, playback: Playback) -> None:
        self.recording = Recording(path)
        self.playback = playback
        self._lock = threading.Lock()
        self._at: dict[int, tuple[int, int]] = {}  # node -> (instant looked at, its log time)
        self._jpeg: dict[tuple[int, str], tuple[int, bytes]] = {}

    def _name(self, node: int) -> str:
        n = self.playback.graph.find_node(node)
        if n is None or n.get("stream_key") is None:
            raise DSRError(f"node {node} publishes no stream in this recording")
        return n.name

    def _frame_at(self, node: int, channel: str) -> tuple[int, bytes] | None:
        return self.recording.last(image_topic(self._name(node), channel), self.playback.now_ns)

    def received(self, node: int) -> int:
        """The log time of the colour image shown (0: none yet), looked up once per instant."""
        now = self.playback.now_ns
        with self._lock:
            seen = self._at.get(node)
            if seen is not None and seen[0] == now:
                return seen[1]
            found = self._frame_at(node, "rgb") or self._frame_at(node, "depth")
            t = 0 if found is None else found[0]
            self._at[node] = (now, t)
            return t

    def latest(self, node: int) -> Frame | None:
        """The frame shown: the images of ``node``'s stream at the instant (None: none yet)."""
        arrays = {}
        t = 0
        with self._lock:
            for ch in CHANNELS:
                got = self._frame_at(node, ch)
                if got is not None:
                    t = max(t, got[0])
                    arrays[ch] = image_array(got[1])[2]
        return Frame(t, t, arrays) if arrays else None

    def jpeg(self, node: int, channel: str) -> tuple[int, bytes] | None:
        """(the image's log time, JPEG) of ``channel`` at the instant, or None."""
        if channel not in CHANNELS:
            raise DSRError(f"no channel {channel!r}: a camera stream shows {CHANNELS}")
        with self._lock:
            got = self._frame_at(node, channel)
            if got is None:
                return None
            cached = self._jpeg.get((node, channel))
            if cached is not None and cached[0] == got[0]:
                return cached
            a = image_array(got[1])[2]
        image = depth_image(a) if channel == "depth" else a
        out = (got[0], encode_jpeg(image))
        with self._lock:
            self._jpeg[(node, channel)] = out
        return out

    def prune(self) -> None:
        """(Nothing to unsubscribe: the images are in the file.)"""

    def close(self) -> None:
        self.recording.close()
