"""``cortex viewer --file FILE.mcap``: the viewer's page on a recording, with its time slider.

The page is the live viewer's (:mod:`agents.viewer.page`), drawn from the graph a
:class:`~agents.viewer.playback.Playback` keeps at the slider's instant. It is read-only (a
recording is not edited) and needs no network. The camera tab shows the recorded images
(``cortex record --streams``) at the slider's instant
(:class:`~agents.viewer.playback.RecordedFrames`).
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path

from agents.viewer.agent import ViewerParams, serve
from agents.viewer.changes import ChangeLog
from agents.viewer.edits import Editor
from agents.viewer.page import ViewerContext
from agents.viewer.playback import Playback, RecordedFrames
from dsr import Graph
from dsr.recording import Recording

__all__ = ["serve_recording"]


def serve_recording(path: Path, port: int, listen: str, stop: threading.Event | None = None) -> int:
    """``cortex viewer --file``: serve the viewer on the recording at ``path`` (read-only,
    with its time slider) until ``stop`` is set, or Ctrl-C / SIGTERM from the main thread."""
    params = ViewerParams(port=port, listen=listen, read_only=True)
    done = stop or threading.Event()
    with Recording(path) as rec:
        pb = Playback(rec)
        changes = ChangeLog(pb.graph)
        frames = RecordedFrames(path, pb)
        ctx = ViewerContext(
            pb.graph, changes, Editor(pb.graph, read_only=True), frames,
            frame_hz=params.frame_hz, playback=pb,
        )  # fmt: skip

        def swapped(g: Graph) -> None:
            ctx.graph = g
            changes.rebind(g)

        pb.on_graph = swapped
        if rec.damaged:
            print(f"cortex viewer: {path}: {rec.damaged}", file=sys.stderr)
        server, thread, url = serve(ctx, params, f"recording {path.name}")
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: done.set())
        print(json.dumps({"event": "viewer", "url": url, "file": str(path)}), flush=True)
        try:
            done.wait()
        finally:
            server.should_exit = True
            thread.join(timeout=10.0)
            pb.close()
            changes.close()
            frames.close()
    return 0
