"""The one Zenoh session a process's DSRGraph objects share (opened on first use)."""

from __future__ import annotations

import threading
from typing import Any

from dsr.zenoh.session import ZenohSettings, open_session

_lock = threading.Lock()
_session: Any = None
_settings: ZenohSettings | None = None


def configure(settings: ZenohSettings | None) -> None:
    """Use ``settings`` for the next session (None: defaults plus CORTEX_ZENOH_* variables)."""
    global _settings
    shutdown()
    _settings = settings


def session() -> Any:
    global _session
    with _lock:
        if _session is None:
            _session = open_session((_settings or ZenohSettings()).with_env())
        return _session


def shutdown() -> None:
    """Close the shared session (every DSRGraph on it stops replicating)."""
    global _session
    with _lock:
        if _session is not None:
            _session.close()
            _session = None
