"""The heap of a replica's process frozen every few seconds, out of the collector's full passes.

A replica holds a large heap that lives as long as the process: every node, edge, attribute
register and index of the graph. Python's full collections walk all of it, and they come
when a burst of allocations trips the collector's thresholds, which is exactly when latency
matters: an anti-entropy resync after a partition. The consistency benchmark measured full
collections of 20-105 ms in the middle of heals on graphs of a few thousand nodes, growing with
the graph. :func:`gc.freeze` moves every object that exists to a permanent generation the
collector never walks; done every ``every_s`` seconds, a full collection walks only what the
last seconds allocated and still holds (the same benchmark: the longest collection 16 ms).

Frozen objects are still freed by reference counting the moment nothing refers to them; what
freezing gives up is the collection of reference cycles that were alive at a freeze and
became garbage later. A replica makes few (the full collections of a 150 s benchmark run
found none), and ``gc_freeze_s = 0`` keeps Python's own collector untouched.
"""

from __future__ import annotations

import gc
import threading

__all__ = ["DEFAULT_EVERY_S", "HeapFreezer"]

DEFAULT_EVERY_S = 10.0


class HeapFreezer:
    """Freezes the heap every ``every_s`` seconds from a daemon thread, until :meth:`close`."""

    def __init__(self, every_s: float = DEFAULT_EVERY_S) -> None:
        if not every_s > 0:
            raise ValueError(f"a heap freeze period is > 0 seconds, got {every_s!r}")
        self.every_s = float(every_s)
        self.freezes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="heap-freeze", daemon=True)

    def start(self) -> HeapFreezer:
        gc.freeze()  # (what start-up built: the graph as it joined)
        self.freezes += 1
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            gc.freeze()
            self.freezes += 1

    def close(self) -> None:
        """Stop freezing (what is frozen stays so; :func:`gc.unfreeze` would thaw it)."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
