"""Fixtures shared by the tests that start agents as processes."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.integration.procs import AgentProc


@pytest.fixture
def procs() -> Iterator[list[AgentProc]]:
    """A list to put started agent processes in; each is stopped after the test, and the end
    of its stderr printed (pytest shows it when the test failed)."""
    started: list[AgentProc] = []
    yield started
    for p in started:
        p.stop()
        if p.stderr:
            print(f"--- agent {p.agent_id} stderr (last 30 lines) ---")
            print("".join(p.stderr[-30:]), end="")
