"""A Linux PM QoS CPU latency request: keep idle CPUs out of states slower to leave than asked.

Between the writes of a 1 kHz loop a CPU goes idle. How long it then takes to get going again
depends on its idle state: a virtual CPU that halts is rescheduled by the host, and comes back
with cold caches; a physical one in a deep C-state takes tens of microseconds to wake. That
wake-up is paid at each end of every replicated write. Writing a latency bound in microseconds
to ``/dev/cpu_dma_latency`` and keeping the file open tells the kernel's idle governor to use
only states that wake within it (0: poll, never halt), for as long as the file is open; the
kernel drops the request when the holder exits, crash included. The price: idle CPUs spin, so
a machine never idles (power, heat, and on a VM the host core stays busy). It is what
``cyclictest`` and tuned's latency-performance profile do, and it is off unless asked for.
"""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path
from types import TracebackType

from dsr.errors import DSRError

__all__ = ["DEVICE", "CpuLatencyRequest", "current_cpu_latency_us", "request_cpu_latency"]

log = logging.getLogger("agents.cpu_latency")

DEVICE = "/dev/cpu_dma_latency"
MAX_US = 2_000_000_000  # the device takes a signed 32-bit int


class CpuLatencyRequest:
    """The request of ``max_us`` microseconds, held while this object is open."""

    def __init__(self, max_us: int, device: str | Path = DEVICE) -> None:
        if isinstance(max_us, bool) or not isinstance(max_us, int) or not 0 <= max_us <= MAX_US:
            raise DSRError(
                f"a CPU latency bound is an int of microseconds in [0, {MAX_US}], got {max_us!r}"
            )
        self.max_us = max_us
        self.device = str(device)
        self._fd: int | None = os.open(self.device, os.O_WRONLY)
        try:
            os.write(self._fd, struct.pack("<i", max_us))
        except OSError:
            os.close(self._fd)
            self._fd = None
            raise

    @property
    def held(self) -> bool:
        return self._fd is not None

    def close(self) -> None:
        """Drop the request (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)

    def __enter__(self) -> CpuLatencyRequest:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def request_cpu_latency(max_us: int, device: str | Path = DEVICE) -> CpuLatencyRequest | None:
    """Hold a request if the kernel lets this process; else log why and return None (the
    process runs on, with the machine's default idle behaviour). A bad bound raises."""
    try:
        req = CpuLatencyRequest(max_us, device)
    except OSError as exc:
        log.warning(
            "cannot hold a CPU latency request of %d us on %s (%s); running with the "
            "default idle states. It needs write access to the device (root, or a udev "
            "rule giving it to this user).",
            max_us,
            device,
            exc.strerror or exc,
        )
        return None
    log.info(
        "holding a CPU latency request of %d us (%s): idle CPUs will not sleep deeper",
        max_us,
        device,
    )
    return req


def current_cpu_latency_us(device: str | Path = DEVICE) -> int:
    """The bound the kernel applies now (the smallest request held by anyone)."""
    with open(device, "rb") as f:
        raw = f.read(4)
    if len(raw) != 4:
        raise DSRError(f"{device}: expected a 4-byte value, read {len(raw)} bytes")
    return int(struct.unpack("<i", raw)[0])
