"""An agent configured with ``cpu_latency_us`` holds the kernel's request while it runs."""

from __future__ import annotations

import os

import pytest

from agents.builtin import IdleAgent
from agents.config import load_config
from agents.cpu_latency import DEVICE, current_cpu_latency_us
from dsr.zenoh.session import open_session
from dsr.zenoh.testing import free_port, loopback_settings

needs_device = pytest.mark.skipif(
    not (os.path.exists(DEVICE) and os.access(DEVICE, os.W_OK)),
    reason=f"{DEVICE} is missing or not writable here (needs Linux and root)",
)


@needs_device
def test_an_agent_holds_its_cpu_latency_request_until_it_stops() -> None:
    before = current_cpu_latency_us()
    bound = min(before, 7) if before > 0 else 0
    session = open_session(loopback_settings(free_port()))
    try:
        cfg = load_config(
            None,
            ["graph=pmqos", "agent.id=41", "join_timeout=0.05", f"cpu_latency_us={bound}"],
            env={},
        )
        agent = IdleAgent(cfg, session=session)
        agent.start()
        assert agent.cpu_latency is not None and agent.cpu_latency.held
        assert current_cpu_latency_us() <= bound
        agent.stop()
        assert agent.cpu_latency is None
        assert current_cpu_latency_us() == before
    finally:
        session.close()
