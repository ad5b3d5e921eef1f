"""The viewer's read-only HTTP routes beside its page.

- ``/viewer/frame/NODE/rgb|depth``: the latest frame of a camera node's stream, as JPEG;
- ``/viewer/stream/NODE/rgb|depth``: the same as an MJPEG stream (``multipart/x-mixed-replace``),
  one part per new frame, which an ``<img>`` shows as it comes: a frame costs the page no
  request (the way robot web consoles show cameras);
- ``/viewer/mesh/NODE``: the STL file a ``mesh`` node's ``path`` names, if it exists.

Node ids come from the URL: each is looked up in the replica and checked (a node with a stream,
a mesh node with a readable STL file) before anything is read.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Callable

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, Response, StreamingResponse

from agents.viewer.frames import Frames
from agents.viewer.scene3d import mesh_file
from dsr import Graph
from dsr.errors import DSRError

__all__ = ["BOUNDARY", "add_routes"]

BOUNDARY = "cortexframe"
STREAM_POLL_S = 0.005
"""How often a stream looks for a new frame (a 30 Hz camera has one every 33 ms)."""


async def _mjpeg(frames: Frames, node: int, channel: str, request: Request) -> AsyncIterator[bytes]:
    """Each new frame as one part, until the page goes; encoding runs off the event loop."""
    last, seen = -1, -1
    while not await request.is_disconnected():
        try:
            count = frames.received(node)
            if count == seen:  # nothing arrived: look again soon, on the loop, no thread
                await asyncio.sleep(STREAM_POLL_S)
                continue
            seen = count
            got = await asyncio.to_thread(frames.jpeg, node, channel)
        except DSRError:
            return
        if got is None or got[0] == last:
            await asyncio.sleep(STREAM_POLL_S)
            continue
        last = got[0]
        head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(got[1])}\r\n\r\n"
        yield head.encode() + got[1] + b"\r\n"


def add_routes(app: FastAPI, graph: Callable[[], Graph], frames: Frames | None) -> None:
    """Add the viewer's routes to ``app``: ``graph()`` is the graph shown now; ``frames``
    its camera images (the live streams, or a recording's; None: no camera)."""

    def source() -> Frames:
        if frames is None:
            raise HTTPException(404, "this viewer shows no camera")
        return frames

    def frame(node: int, channel: str) -> Response:
        try:
            got = source().jpeg(node, channel)
        except DSRError as exc:
            raise HTTPException(404, str(exc)) from None
        if got is None:
            raise HTTPException(404, "no frame yet")
        return Response(got[1], media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    async def stream(node: int, channel: str, request: Request) -> StreamingResponse:
        src = source()
        try:
            await asyncio.to_thread(src.jpeg, node, channel)
        except DSRError as exc:
            raise HTTPException(404, str(exc)) from None
        return StreamingResponse(
            _mjpeg(src, node, channel, request),
            media_type=f"multipart/x-mixed-replace; boundary={BOUNDARY}",
            headers={"Cache-Control": "no-store"},
        )

    def mesh(node: int) -> FileResponse:
        n = graph().find_node(node)
        path = mesh_file(n) if n is not None and n.type == "mesh" else None
        if path is None:
            raise HTTPException(404, f"node {node} names no mesh file this viewer can read")
        return FileResponse(path, media_type="model/stl")

    app.add_api_route("/viewer/frame/{node}/{channel}", frame, methods=["GET"])
    app.add_api_route("/viewer/stream/{node}/{channel}", stream, methods=["GET"])
    app.add_api_route("/viewer/mesh/{node}", mesh, methods=["GET"])
