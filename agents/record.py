"""``cortex record FILE.mcap``: a replica of its own that records a live graph.

It joins the graph as an inspector does (:func:`agents.inspect.inspector`: no agent node, no
HELLO: recording changes nobody's view of which agents there are), but with a liveliness
token: anti-entropy answers live peers only, and it runs anti-entropy, so that what Zenoh
dropped on the way (or what its peers hold and never sent as a delta) is repaired and recorded
too. It takes a snapshot at the start and a keyframe every ``keyframe_s`` and logs every
replication message its replica receives (:mod:`dsr.recording`). It stops on Ctrl-C, SIGTERM
or after ``seconds``, takes a last keyframe and ends the file. Progress goes to stderr every
few seconds.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from agents.inspect import inspector
from dsr import JoinTimeout
from dsr.recording import KEYFRAME_S, Recorder

__all__ = ["PROGRESS_S", "record"]

PROGRESS_S = 5.0
VIEWS_S = 0.02  # the Foxglove transforms and scene are written at most this often (50 Hz)


def record(
    cfg: dict[str, Any],
    path: Path,
    *,
    timeout: float,
    seconds: float | None = None,
    keyframe_s: float = KEYFRAME_S,
    streams: bool = False,
    stop: threading.Event | None = None,
) -> dict[str, Any]:
    """Record graph ``cfg["graph"]`` into ``path`` until ``stop`` is set (or Ctrl-C /
    SIGTERM from the main thread, or ``seconds``); the figures of the recording."""
    if keyframe_s <= 0:
        raise ValueError(f"--keyframe-s must be > 0, got {keyframe_s}")
    name = cfg["graph"]
    done = stop or threading.Event()
    rec = Recorder(path, name, max_clock_drift=float(cfg["max_clock_drift_s"]), on_fail=done.set)
    t0 = time.monotonic()
    try:
        with inspector(cfg, timeout, read_only=True, wrap=rec.tap, token=True) as graph:

            def keyframe() -> None:
                rec.keyframe(graph.snapshot())
                rec.views(graph, whole=True)

            rec.follow(graph)
            keyframe()
            caps = graph.caps
            assert caps is not None and caps.scheduler is not None
            caps.scheduler.add_tick(keyframe_s, keyframe)
            caps.scheduler.add_tick(VIEWS_S, lambda: rec.views(graph))
            graph.start_anti_entropy(1.0)
            tap = _streams(graph, rec) if streams else None
            if threading.current_thread() is threading.main_thread():
                for sig in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(sig, lambda *_: done.set())
            print(
                f"cortex record: recording graph {name!r} into {path}", file=sys.stderr, flush=True
            )
            try:
                _run(done, None if seconds is None else t0 + seconds, rec, t0)
            finally:
                if tap is not None:
                    tap.close()
            keyframe()  # (the end is a keyframe: seeking there is one read)
    except JoinTimeout:
        raise SystemExit(
            f"cortex record: no live graph {name!r} answered within {timeout} s"
        ) from None
    finally:
        rec.close()
    if rec.failed is not None:
        raise SystemExit(f"cortex record: {rec.failed} (the file is read up to there)")
    out = {
        "file": str(path),
        "graph": name,
        "messages": rec.messages,
        "keyframes": rec.keyframes,
        "images": rec.images,
        "bytes_in": rec.bytes,
        "file_bytes": path.stat().st_size if path.exists() else 0,
        "seconds": time.monotonic() - t0,
    }
    written = f"{out['file_bytes']:,} bytes written"
    print(f"cortex record: {_figures(rec, t0)}; {written}", file=sys.stderr)
    return out


def _streams(graph: Any, rec: Recorder) -> Any:
    """Every camera stream of the graph into the recording, as Foxglove images."""
    from dsr.zenoh.streams import StreamsTap

    return StreamsTap(
        graph.transport.session,
        graph.name,
        lambda node, _stream, frame: rec.frame(node, frame.arrays, frame.timestamp_ns),
    )


def _run(done: threading.Event, deadline: float | None, rec: Recorder, t0: float) -> None:
    """Until ``done`` or the (monotonic) deadline, the figures on stderr every PROGRESS_S."""
    while True:
        left = PROGRESS_S if deadline is None else min(PROGRESS_S, deadline - time.monotonic())
        if left <= 0 or done.wait(left):
            return
        print(f"  {_figures(rec, t0)}", file=sys.stderr, flush=True)


def _figures(rec: Recorder, t0: float) -> str:
    return (
        f"{time.monotonic() - t0:.0f} s: {rec.messages:,} messages, {rec.keyframes} keyframes, "
        f"{rec.images} images, {rec.bytes / 1e6:.1f} MB received"
    )
