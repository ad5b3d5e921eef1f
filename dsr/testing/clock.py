"""Clocks that tests move by hand."""

from __future__ import annotations

__all__ = ["FakeClock", "FakeMonotonic"]


class FakeClock:
    """A wall clock in ns (a :class:`~dsr.graph.Graph`'s ``clock``): every reading moves it
    ``step`` ns on."""

    def __init__(self, start: int = 1_000_000_000, step: int = 1_000_000) -> None:
        self.t = start
        self.step = step

    def __call__(self) -> int:
        self.t += self.step
        return self.t


class FakeMonotonic:
    """A monotonic clock in seconds that moves only when told (:meth:`advance`)."""

    def __init__(self, start: float = 0.0) -> None:
        self.t = start

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError("a monotonic clock does not go back")
        self.t += seconds
