"""A replica's record of a run, streamed to files as it happens (so a ``kill -9`` loses at
most the last flush): ``{stem}.hist``, the writes it issued, and ``{stem}.vis``, when remote
register values arrived (msgpack rows, appended)."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import IO, Any

import msgpack

__all__ = ["Recorder", "read_rows"]


class Recorder:
    """Rows of the history and of the arrivals, flushed to their files every ``every`` s."""

    def __init__(self, stem: Path, every: float = 0.1) -> None:
        self.writes: list[list[Any]] = []
        self.arrivals: list[list[Any]] = []
        self._files: dict[str, IO[bytes]] = {
            "writes": open(f"{stem}.hist", "ab"),  # noqa: SIM115 - closed in close()
            "arrivals": open(f"{stem}.vis", "ab"),  # noqa: SIM115
        }
        self._lock = threading.Lock()
        self._packer = msgpack.Packer()  # one, reused: packb() makes one per row
        self._stop = threading.Event()
        self._every = every
        self._thread = threading.Thread(target=self._loop, name="recorder", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self._every):
            self.flush()

    def flush(self) -> None:
        with self._lock:
            for name, f in self._files.items():
                rows = getattr(self, name)  # (drained in place: writers keep appending to it)
                n = len(rows)
                if n:
                    chunk = rows[:n]
                    del rows[:n]
                    pack = self._packer.pack
                    f.write(b"".join([pack(r) for r in chunk]))
                    f.flush()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.flush()
        for f in self._files.values():
            f.close()


def read_rows(path: Path) -> list[Any]:
    """Every row of a recorder's file ([] if it was never written)."""
    if not path.exists():
        return []
    with path.open("rb") as f:
        return list(msgpack.Unpacker(f, raw=False, strict_map_key=False))
