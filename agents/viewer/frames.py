"""A camera node's live RGB and depth, as JPEG images for the page.

The viewer subscribes to a camera's stream (the key its node's ``stream_key`` names) only while
a page shows it, keeps the latest frame only (as every stream reader does), and encodes each
frame once, however many pages fetch it. Depth (uint16 mm or float metres) is drawn grey, near
bright, scaled to the frame's own range of readings.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from dsr import Graph
from dsr.errors import DSRError
from dsr.zenoh.streams import Frame, StreamReader

__all__ = ["FrameSource", "Frames", "depth_image", "encode_jpeg"]

CHANNELS = ("rgb", "depth")


def depth_image(depth: Any, depth_range_mm: tuple[float, float] | None = None) -> Any:
    """A depth array as an 8-bit grey image: near bright, far dark, no reading black.

    The grey scale spans ``depth_range_mm``, by default the frame's own readings (2nd to 98th
    percentile), so a close scene and a far one both show their relief.
    """
    d = np.asarray(depth)
    mm = d.astype(np.float32) if d.dtype == np.uint16 else d.astype(np.float32) * 1000.0
    valid = np.isfinite(mm) & (mm > 0)
    if depth_range_mm is None:
        if not valid.any():
            return np.zeros(mm.shape, dtype=np.uint8)
        sample = mm[::4, ::4] if mm.ndim == 2 else mm  # the range from 1 pixel in 16: cheap
        readings = sample[np.isfinite(sample) & (sample > 0)]
        if readings.size < 256:  # a small image: every reading
            readings = mm[valid]
        lo, hi = (float(v) for v in np.percentile(readings, [2.0, 98.0]))
    else:
        lo, hi = depth_range_mm
    scaled = 1.0 - (np.clip(np.where(valid, mm, hi), lo, hi) - lo) / max(hi - lo, 1e-6)
    out = (scaled * 255.0).astype(np.uint8)
    out[~valid] = 0
    return out


def encode_jpeg(image: Any, quality: int = 80) -> bytes:
    """An (h, w) or (h, w, 3) uint8 image as JPEG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


class Frames(Protocol):
    """What the page and its routes ask of a camera source: the live streams
    (:class:`FrameSource`) or a recording's images
    (:class:`~agents.viewer.playback.RecordedFrames`)."""

    def latest(self, node: int) -> Frame | None: ...

    def jpeg(self, node: int, channel: str) -> tuple[int, bytes] | None: ...

    def received(self, node: int) -> int: ...

    def prune(self) -> None: ...

    def close(self) -> None: ...


class FrameSource:
    """The latest frame of each camera a page shows, encoded once per frame.

    ``idle_s``: a stream nobody asked for in that long is unsubscribed (:meth:`prune`).
    """

    def __init__(
        self,
        session: Any,
        graph: Graph,
        *,
        idle_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.session = session
        self.graph = graph
        self.idle_s = idle_s
        self._clock = clock
        self._lock = threading.Lock()
        self._readers: dict[int, StreamReader] = {}
        self._asked: dict[int, float] = {}
        self._jpeg: dict[tuple[int, str], tuple[int, int, bytes]] = {}  # (received, seq, jpeg)
        self.encoded = 0

    def _reader(self, node: int) -> StreamReader:
        with self._lock:
            r = self._readers.get(node)
            if r is None:
                r = self._readers[node] = StreamReader.of_node(self.session, self.graph, node)
            self._asked[node] = self._clock()
            return r

    def latest(self, node: int) -> Frame | None:
        """The newest frame of ``node``'s stream (DSRError if it has no stream)."""
        if self.session is None:
            raise DSRError("this viewer has no Zenoh session: it shows no streams")
        return self._reader(node).latest()

    def jpeg(self, node: int, channel: str) -> tuple[int, bytes] | None:
        """(frame seq, JPEG) of ``channel`` ("rgb" or "depth") of the latest frame, or None
        before the first frame."""
        if channel not in CHANNELS:
            raise DSRError(f"no channel {channel!r}: a camera stream shows {CHANNELS}")
        count = self.received(node)
        with self._lock:
            cached = self._jpeg.get((node, channel))
        if cached is not None and cached[0] == count:  # nothing new came: no decode either
            return cached[1], cached[2]
        frame = self.latest(node)
        if frame is None or channel not in frame.arrays:
            return None
        if cached is not None and cached[1] == frame.seq:
            return cached[1], cached[2]
        arr = frame[channel]
        image = depth_image(arr) if channel == "depth" else np.asarray(arr, dtype=np.uint8)
        out = (frame.seq, encode_jpeg(image))
        with self._lock:
            self._jpeg[(node, channel)] = (count, *out)
            self.encoded += 1
        return out

    def received(self, node: int) -> int:
        """How many frames of ``node``'s stream arrived so far (cheap: no decode); a page
        polls it to learn that a new frame is there."""
        if self.session is None:
            raise DSRError("this viewer has no Zenoh session: it shows no streams")
        return self._reader(node).received

    def prune(self) -> None:
        """Unsubscribe the streams no page asked for lately."""
        now = self._clock()
        with self._lock:
            idle = [n for n, t in self._asked.items() if now - t > self.idle_s]
            readers = [self._readers.pop(n) for n in idle if n in self._readers]
            for n in idle:
                self._asked.pop(n, None)
                for ch in CHANNELS:
                    self._jpeg.pop((n, ch), None)
        for r in readers:
            r.close()

    def close(self) -> None:
        with self._lock:
            readers, self._readers = list(self._readers.values()), {}
        for r in readers:
            r.close()
