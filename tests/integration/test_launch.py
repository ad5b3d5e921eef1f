"""``cortex launch`` on one machine: real agent processes over real Zenoh on loopback.

A host's agents come up; one killed with SIGKILL is restarted by the supervisor and catches
up; one that keeps crashing at start is given up on, and the launcher's status says so;
SIGTERM to the launcher stops every child, agents first.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from dsr.zenoh.testing import free_port, wait_until
from tests.integration.procs import Launcher, Observer, launch_argv

pytestmark = pytest.mark.slow


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def port() -> int:
    return free_port()


def test_a_hosts_agents_are_supervised_restarted_and_stopped(tmp_path: Path, port: int) -> None:
    file = tmp_path / "one.toml"
    file.write_text(
        f"""graph = "launched"
[supervise]
fast_s = 1.0               # (a run longer than this that crashes restarts at once)

[hosts.here]
rendezvous = "tcp/127.0.0.1:{port}"

[[agents]]
host = "here"
kind = "idle"
id = 1
name = "keeper"
seed_world = "kinova_table"
join_timeout = 0.3

[[agents]]
host = "here"
kind = "heartbeat"
id = 2
name = "beat"
rate_hz = 20.0
"""
    )
    launch = Launcher(launch_argv(file, "here"))
    obs = None
    try:
        launch.expect(event="all-ready")
        pids = {e["name"]: e["pid"] for e in launch.seen if e["event"] == "started"}
        obs = Observer("launched", port)

        def beats() -> int:
            g = obs.replica_of(1) if obs is not None else None
            return int(g.get_attr("heartbeat_2", "heartbeat", 0)) if g is not None else 0

        # (20 beats at 20 Hz: it has run longer than fast_s)
        wait_until(lambda: beats() > 20, 20, "the heartbeat in the keeper's replica")
        os.kill(pids["beat"], signal.SIGKILL)
        launch.expect(event="exit", name="beat", status=-signal.SIGKILL)
        again = launch.expect(event="ready", name="beat", start=2)
        assert again["pid"] != pids["beat"]
        before = beats()
        wait_until(lambda: beats() > before, 20, "the restarted heartbeat's new beats")
        restarted = [ln for ln in launch.log if "beat exited with signal 9" in ln]
        assert restarted and "restart in 0 s" in restarted[0]
        launch.proc.send_signal(signal.SIGTERM)
        assert launch.proc.wait(timeout=30) == 0
        stopped = [e["name"] for e in launch.events.queue if e["event"] == "stopped"]
        assert sorted(stopped) == ["beat", "keeper"]
        assert not _alive(again["pid"])
        assert not _alive(pids["keeper"])
    finally:
        if obs is not None:
            obs.close()
        launch.close()


def test_a_child_that_keeps_crashing_is_given_up_on(tmp_path: Path, port: int) -> None:
    file = tmp_path / "crash.toml"
    file.write_text(
        f"""graph = "nobody_here"
[supervise]
backoff_s = 0.05
give_up_after = 3

[hosts.here]
rendezvous = "tcp/127.0.0.1:{port}"

[[agents]]
host = "here"
kind = "idle"
id = 1
name = "lonely"
alone = "fail"
join_timeout = 0.2
"""
    )
    launch = Launcher(launch_argv(file, "here"))
    try:
        launch.expect(event="gave-up", name="lonely", status=3)
        assert launch.proc.wait(timeout=30) == 1  # (nothing left to run: it ends, failed)
        starts = [e for e in launch.seen if e["event"] == "started"]
        assert [e["start"] for e in starts] == [1, 2, 3]
        text = "".join(launch.log)
        assert "3 fast exits in a row" in text and "giving up on it" in text
        assert "restart in 0.05 s" in text and "restart in 0.1 s" in text  # (backoff doubles)
        assert "[lonely] cortex: no live replica of graph 'nobody_here'" in text
    finally:
        launch.close()
