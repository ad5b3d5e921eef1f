"""The live graph viewer: a web page served by an agent with a replica of its own.

:mod:`~agents.viewer.changes` (what changed since a page last drew), :mod:`~agents.viewer.views`
and :mod:`~agents.viewer.scene3d` (what the panes show), :mod:`~agents.viewer.edits` (the page's
writes, checked), :mod:`~agents.viewer.frames` (camera images), :mod:`~agents.viewer.page` (the
NiceGUI page) and :mod:`~agents.viewer.agent` (the agent that serves it).
"""

__all__: list[str] = []
