"""The PM QoS CPU latency request, against a stand-in file for the device."""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import pytest

from agents.cpu_latency import CpuLatencyRequest, current_cpu_latency_us, request_cpu_latency
from dsr import DSRError


def test_the_bound_is_written_as_the_kernel_reads_it_and_held_until_closed(tmp_path: Path) -> None:
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    with CpuLatencyRequest(250, dev) as req:
        assert req.held and dev.read_bytes() == struct.pack("<i", 250)
        assert current_cpu_latency_us(dev) == 250
    assert not req.held
    req.close()  # idempotent


@pytest.mark.parametrize("bad", [-1, 2**31, 1.5, True, "0"])
def test_a_bad_bound_is_refused(tmp_path: Path, bad: object) -> None:
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    with pytest.raises(DSRError, match="microseconds"):
        CpuLatencyRequest(bad, dev)  # type: ignore[arg-type]
    with pytest.raises(DSRError, match="microseconds"):
        request_cpu_latency(bad, dev)  # type: ignore[arg-type]


def test_without_the_device_the_process_runs_on_and_says_why(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, "agents.cpu_latency"):
        assert request_cpu_latency(0, tmp_path / "absent") is None
    assert "cannot hold a CPU latency request" in caplog.text and "absent" in caplog.text
    short = tmp_path / "short"
    short.write_bytes(b"\x01")
    with pytest.raises(DSRError, match="4-byte"):
        current_cpu_latency_us(short)
