"""Testing replicas and transports: what :mod:`dsr`'s own tests use, public for yours.

- :class:`Hub` and :class:`HubTransport`: replicas in one process on a network the test pumps,
  with seeded :class:`Faults` (drops, duplicates, reordering, delays, partitions);
- :class:`FakeClock` (wall time in ns) and :class:`FakeMonotonic` (seconds, moved by hand);
- :func:`converge`: heal and run anti-entropy until the replicas agree (bounded);
- :mod:`dsr.testing.conformance`: the suite every :class:`~dsr.transport.Transport` passes,
  run against a :class:`~dsr.testing.conformance.Network` of your transport.
"""

from dsr.testing.clock import FakeClock, FakeMonotonic
from dsr.testing.hub import Faults, Hub, HubTransport, ScheduledHubTransport
from dsr.testing.sync import converge

__all__ = [
    "FakeClock",
    "FakeMonotonic",
    "Faults",
    "Hub",
    "HubTransport",
    "ScheduledHubTransport",
    "converge",
]
