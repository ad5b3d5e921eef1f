"""What a replica accepts: one set of checks for every entry, local or remote (private).

A local write that fails a check raises (the caller learns why); a remote entry that fails is
refused, counted by reason, and logged once per sender and reason per interval, with names cut
short (a refused message must not be able to flood the log). The checks:

* a stamp no more than ``max_clock_drift`` ahead of the local wall clock (a remote stamp far in
  the future would win its register for ever and drag every clock along);
* a registered attribute has its registered type (unregistered ones carry their type in the
  register, and the larger stamp wins, type and all);
* a value of at most ``max_attr_bytes`` (larger data goes through streams);
* the RT pose attributes (``rt_translation``, ``rt_rotation_euler_xyz`` and their velocities)
  are 3 finite numbers;
* node and edge types are in the registry; a node record's writer is its creator; a record for
  a known id never changes its name, type or creator; the root cannot be deleted.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from dsr.model import Attribute
from dsr.registry import Registry

__all__ = ["SCALARS", "Refusals", "attr_problem", "cut", "value_bytes"]

log = logging.getLogger("dsr.replica")

ROOT_TYPE = "root"
POSE_ATTRS = frozenset(
    {
        "rt_translation",
        "rt_rotation_euler_xyz",
        "rt_translation_velocity",
        "rt_rotation_euler_xyz_velocity",
    }
)
DEFAULT_MAX_ATTR_BYTES = 1 << 20
SCALARS = frozenset({int, float, bool, type(None)})
"""Value types whose size and shape need no check."""


def cut(x: Any, n: int = 40) -> str:
    """``repr(x)`` cut to about ``n`` characters (what goes into a log line or an error)."""
    if isinstance(x, str | bytes | bytearray) and len(x) > n:
        return f"{x[:n]!r}... ({len(x)} {'chars' if isinstance(x, str) else 'bytes'})"
    r = repr(x)
    return r if len(r) <= n + 10 else f"{r[:n]}... ({len(r)} chars)"


def value_bytes(v: Any) -> int:
    """About how many bytes a value takes on the wire (what the size bound counts)."""
    t = type(v)
    if t in SCALARS:
        return 8
    if t is bytes:
        return len(v)
    if t is str:
        n = len(v)
        return n if n < 1 << 16 else len(v.encode("utf-8", "surrogatepass"))
    if isinstance(v, np.ndarray):
        return int(v.nbytes)
    return 8


def attr_problem(registry: Registry, name: str, a: Attribute, max_bytes: int) -> str | None:
    """Why attribute ``name`` = ``a`` is not acceptable (None: it is). No stamp check here."""
    registered = registry.attribute_types.get(name)
    if registered is not None and registered is not a.type:
        return f"type: attribute {cut(name)} is registered as {registered.name}, not {a.type.name}"
    v = a.value
    if type(v) in SCALARS:
        return None
    size = value_bytes(v)
    if size > max_bytes:
        return (
            f"size: attribute {cut(name)} holds {size} bytes, over the limit of "
            f"{max_bytes}; send large data as a stream (dsr.zenoh.streams)"
        )
    if name in POSE_ATTRS and (
        not isinstance(v, np.ndarray) or len(v) != 3 or not math.isfinite(sum(v.tolist()))
    ):
        return f"pose: {name} must be 3 finite numbers, got {cut(v)}"
    return None


class Refusals:
    """Counts refused remote entries by reason and logs each (sender, reason) once per
    ``interval`` seconds, with how many were refused in between."""

    def __init__(self, interval: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = interval
        self._clock = clock
        self.by_reason: dict[str, int] = {}
        self._last: dict[tuple[int, str], list[float]] = {}  # -> [logged at, refused since]

    @property
    def total(self) -> int:
        return sum(self.by_reason.values())

    def refuse(self, graph: str, sender: int | None, problem: str, what: str = "an entry") -> None:
        """Count ``problem`` (its reason is the text before the first colon) and log it unless
        the same sender had the same reason logged within ``interval``."""
        reason = problem.split(":", 1)[0]
        self.by_reason[reason] = self.by_reason.get(reason, 0) + 1
        now = self._clock()
        key = (-1 if sender is None else sender, reason)
        seen = self._last.get(key)
        if seen is not None and now - seen[0] < self.interval:
            seen[1] += 1
            return
        if len(self._last) > 4096:  # many forged senders: forget, do not grow
            self._last.clear()
        more = f" ({int(seen[1])} more since the last report)" if seen and seen[1] else ""
        self._last[key] = [now, 0]
        who = "a peer" if sender is None else f"agent {sender}"
        log.warning("graph %r refused %s from %s: %s%s", graph, what, who, problem[:300], more)
