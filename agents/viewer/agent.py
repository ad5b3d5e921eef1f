"""The viewer agent: a replica of its own, served as a web page (``cortex viewer``).

The agent joins the graph like any other (so it never slows the robot's agents: it reads its
own replica, and they do not wait for it), then serves the page with NiceGUI on ``port``, on
``listen`` (127.0.0.1 by default; a lab network address to be seen from other machines).
Several browsers may look at once; each draws at its own pace. With ``read_only`` every edit
is refused with a message on the page.

Besides the page it serves read-only routes (:mod:`agents.viewer.routes`): camera frames and
streams, and mesh files.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agents.runtime import Agent
from agents.viewer.changes import ChangeLog
from agents.viewer.edits import Editor
from agents.viewer.frames import FrameSource
from dsr.errors import DSRError

if TYPE_CHECKING:  # (the page module imports NiceGUI: only once the viewer serves)
    from agents.viewer.page import ViewerContext

__all__ = ["ViewerAgent", "ViewerParams", "serve"]

log = logging.getLogger("agents.viewer")


@dataclass(frozen=True)
class ViewerParams:
    port: int = 8080
    listen: str = "127.0.0.1"
    read_only: bool = False
    frame_hz: float = 30.0

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ValueError(f"params.port must be a TCP port (1-65535), got {self.port}")
        if not 1.0 <= self.frame_hz <= 60.0:
            raise ValueError(f"params.frame_hz must be in [1, 60], got {self.frame_hz}")
        if not self.listen:
            raise ValueError("params.listen must name an address (127.0.0.1, 0.0.0.0, ...)")


def _need_web() -> None:
    try:
        import fastapi  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise DSRError("the viewer needs the viewer extra: pip install -e '.[viewer]'") from None


def serve(
    ctx: ViewerContext, params: ViewerParams, title: str
) -> tuple[Any, threading.Thread, str]:
    """Serve the viewer's page on ``ctx`` (and its routes) on ``params``' address, from a
    thread of its own; the server, its thread and the page's URL once it serves."""
    import uvicorn
    from fastapi import FastAPI

    from agents.viewer.routes import add_routes

    app = FastAPI()
    add_routes(app, lambda: ctx.graph, ctx.frames)
    _mount(app, ctx, title)
    config = uvicorn.Config(
        app, host=params.listen, port=params.port, log_level="warning", lifespan="on"
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="viewer-http", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not server.started and thread.is_alive():
        if time.monotonic() > deadline:
            break
        time.sleep(0.02)
    if not server.started:
        raise DSRError(
            f"the viewer could not serve on {params.listen}:{params.port} "
            "(is the port taken? choose another with --port)"
        )
    if not ctx.editor.read_only and not _loopback(params.listen):
        log.warning(
            "the viewer on %s takes edits from anyone who can reach port %d: it has no "
            "login; give --read-only to a viewer the lab network sees",
            params.listen,
            params.port,
        )
    return server, thread, f"http://{params.listen}:{params.port}/"


def _mount(app: Any, ctx: ViewerContext, title: str) -> None:
    from nicegui import ui

    from agents.viewer.page import PageView

    def root() -> None:
        ui.page_title(f"CORTEX viewer · {title}")
        PageView(ctx)

    ui.run_with(
        app,
        root=root,
        title=f"CORTEX viewer · {title}",
        show_welcome_message=False,
        # a page keeps its state through a stall or a network hiccup this long (it also
        # sets the socket's ping timeout: 0.4 of it)
        reconnect_timeout=20.0,
    )


def _loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return address == "localhost"


class ViewerAgent(Agent):
    """The live graph viewer, served as a web page."""

    kind = "viewer"
    default_rate_hz = 2.0
    Params = ViewerParams
    params: ViewerParams

    def on_start(self) -> None:
        _need_web()
        from agents.viewer.page import ViewerContext

        self.changes = ChangeLog(self.g)
        self.editor = Editor(self.g, read_only=self.params.read_only)
        self.frames = FrameSource(self._session, self.g)
        ctx = ViewerContext(
            self.g, self.changes, self.editor, self.frames, frame_hz=self.params.frame_hz
        )
        self.context = ctx
        self.server, self._thread, self.url = serve(ctx, self.params, self.graph_name)
        log.info("viewer of graph %r at %s", self.graph_name, self.url)
        print(json.dumps({"event": "viewer", "url": self.url}), flush=True)

    def on_stop(self) -> None:
        server = getattr(self, "server", None)
        if server is not None:
            server.should_exit = True
            self._thread.join(timeout=10.0)
        if getattr(self, "frames", None) is not None:
            self.frames.close()
        if getattr(self, "changes", None) is not None:
            self.changes.close()
