"""``cortex record`` on a live graph of agent processes, read back with ``dsr.recording`` and
``cortex graph show --file``: real Zenoh sessions on loopback."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from dsr.recording import Recording
from dsr.zenoh.testing import free_port, wait_until

from .procs import AgentProc, Observer, cortex, reap, spawn

pytest.importorskip("mcap")


def test_a_recording_of_live_agents_ends_with_the_live_graph(tmp_path: Path) -> None:
    port = free_port()
    path = tmp_path / "live.mcap"
    beat = AgentProc(
        "heartbeat", 1, "rec", port, "join_timeout=0.3", "seed_world=kinova_table", "rate_hz=20"
    )
    beat.wait_ready()
    recorder = spawn(port, "record", str(path), "--graph", "rec", "--keyframe-s", "0.5")
    obs = Observer("rec", port)
    try:
        obs.graph.join(timeout=10)
        assert recorder.stderr is not None
        assert "recording graph 'rec'" in recorder.stderr.readline()

        def beats() -> int:
            n = (
                obs.graph.get_attr("heartbeat_1", "heartbeat", None)
                if obs.graph.has_node("heartbeat_1")
                else None
            )
            return int(n or 0)

        wait_until(lambda: beats() >= 20, 20, "the observer sees the heartbeat")
        first = beats()
        wait_until(lambda: beats() >= first + 30, 20, "1.5 s more of beats")
        beat.stop()  # quiet from here: the heartbeat's last value, its node taken off
        wait_until(lambda: not obs.graph.has_node("agent_1"), 20, "the agent gone from the graph")
        live = obs.graph.state_digest()
        recorder.send_signal(signal.SIGINT)
        _out, err = recorder.communicate(timeout=30)
        assert recorder.returncode == 0, err
    finally:
        reap(recorder)
        obs.close()
        beat.stop()
    with Recording(path) as rec:
        assert rec.damaged is None and rec.graph == "rec" and len(rec.keyframes) >= 3
        assert rec.graph_at().state_digest() == live

        def beat_at(t: int | None) -> int:
            g = rec.graph_at(t)
            if not g.has_node("heartbeat_1"):
                return 0
            return int(g.get_attr("heartbeat_1", "heartbeat", 0))

        times = [t for t, _ in rec.messages(rec.start_ns, None)]
        first, mid, last = beat_at(rec.start_ns), beat_at(times[len(times) // 2]), beat_at(None)
        assert first <= mid <= last and first + 30 <= last  # (1.5 s of 20 Hz beats, at least)
    show = cortex("graph", "dump", "--file", str(path), "--at", "0")
    assert show.returncode == 0, show.stderr
    symbols = json.loads(show.stdout)["DSRModel"]["symbols"].values()
    assert any(n["name"] == "heartbeat_1" for n in symbols)


def test_record_refuses_what_it_cannot_do(tmp_path: Path) -> None:
    port = free_port()
    p = spawn(port, "record", str(tmp_path / "x.mcap"), "--graph", "nobody", "--timeout", "0.5")
    _out, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "no live graph 'nobody'" in err
    bad = cortex("graph", "show", "--file", str(tmp_path / "no.mcap"))
    assert bad.returncode != 0 and "no recording" in bad.stderr
