"""``cortex record`` on a live graph of agent processes, read back with ``dsr.recording`` and
``cortex graph show --file``, and played into another graph with ``cortex replay``: real
Zenoh sessions on loopback."""

from __future__ import annotations

import json
import queue
import random
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from agents._demo_procs import DemoRun
from dsr import Graph
from dsr.recording import MESSAGES, Recording
from dsr.world import dump_world
from dsr.zenoh.testing import free_port, wait_until
from tests.recordings import middle_of_a_chunk_of, scripted

from .procs import AgentProc, Observer, cortex, reap, spawn

pytest.importorskip("mcap")


class _Lines:
    """A child's stderr lines, read on a thread (a wait for one is bounded)."""

    def __init__(self, p: subprocess.Popen[str]) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []
        assert p.stderr is not None
        stream = p.stderr

        def read() -> None:
            for line in stream:
                self.all.append(line)
                self.q.put(line)

        self.thread = threading.Thread(target=read, daemon=True)
        self.thread.start()

    def end(self, p: subprocess.Popen[str], timeout: float = 30) -> str:
        """Wait for ``p`` to exit (its stderr read to the end here); its stdout."""
        out = p.stdout.read() if p.stdout is not None else ""
        p.wait(timeout=timeout)
        self.thread.join(timeout=timeout)
        return out

    def wait_for(self, text: str, timeout: float = 30) -> str:
        try:
            while text not in (line := self.q.get(timeout=timeout)):
                pass
        except queue.Empty:
            raise AssertionError(f"no line with {text!r}; stderr: {''.join(self.all)}") from None
        return line


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A recording of a heartbeat agent (20 Hz) on a seeded world, ended once the graph is
    quiet, and the digest a live replica held at its end."""
    port = free_port()
    path = tmp_path_factory.mktemp("record") / "live.mcap"
    beat = AgentProc(
        "heartbeat", 1, "rec", port, "join_timeout=0.3", "seed_world=kinova_table", "rate_hz=20"
    )
    beat.wait_ready()
    recorder = spawn(port, "record", str(path), "--graph", "rec", "--keyframe-s", "0.5")
    lines = _Lines(recorder)
    obs = Observer("rec", port)
    try:
        obs.graph.join(timeout=10)
        # (the recorder may first warn that it answers no digest of this token-less observer)
        lines.wait_for("recording graph 'rec'")
        wait_until(lambda: _beats(obs.graph) >= 20, 20, "the observer sees the heartbeat")
        first = _beats(obs.graph)
        wait_until(lambda: _beats(obs.graph) >= first + 30, 20, "1.5 s more of beats")
        beat.stop()  # quiet from here: the heartbeat's last value, its node taken off
        wait_until(lambda: not obs.graph.has_node("agent_1"), 20, "the agent gone from the graph")
        live = obs.graph.state_digest()
        recorder.send_signal(signal.SIGINT)
        lines.end(recorder)
        assert recorder.returncode == 0, "".join(lines.all)
    finally:
        reap(recorder)
        obs.close()
        beat.stop()
    return path, live


def _beats(g: Graph) -> int:
    n = g.get_attr("heartbeat_1", "heartbeat", None) if g.has_node("heartbeat_1") else None
    return int(n or 0)


def test_a_recording_of_live_agents_ends_with_the_live_graph(recorded: tuple[Path, str]) -> None:
    path, live = recorded
    with Recording(path) as rec:
        assert rec.damaged is None and rec.graph == "rec" and len(rec.keyframes) >= 3
        assert rec.graph_at().state_digest() == live

        def beat_at(t: int | None) -> int:
            return _beats(rec.graph_at(t))

        times = [t for t, _ in rec.messages(rec.start_ns, None)]
        first, mid, last = beat_at(rec.start_ns), beat_at(times[len(times) // 2]), beat_at(None)
        assert first <= mid <= last and first + 30 <= last  # (1.5 s of 20 Hz beats, at least)
    show = cortex("graph", "dump", "--file", str(path), "--at", "0")
    assert show.returncode == 0, show.stderr
    symbols = json.loads(show.stdout)["DSRModel"]["symbols"].values()
    assert any(n["name"] == "heartbeat_1" for n in symbols)


def test_record_refuses_what_it_cannot_do(tmp_path: Path) -> None:
    port = free_port()
    live = Observer("full", port, presence=True)
    try:
        live.graph.insert_node("root", "world")
        res = cortex("record", "/dev/full", "--graph", "full", "--seconds", "0.5", port=port)
        assert res.returncode != 0 and "writing /dev/full failed" in res.stderr, res.stderr
        assert "No space left on device" in res.stderr
    finally:
        live.close()
    p = spawn(port, "record", str(tmp_path / "x.mcap"), "--graph", "nobody", "--timeout", "0.5")
    _out, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "no live graph 'nobody'" in err
    bad = cortex("graph", "show", "--file", str(tmp_path / "no.mcap"))
    assert bad.returncode != 0 and "no recording" in bad.stderr


def test_a_replay_ends_with_the_recorded_graph_in_a_replica_that_joined(
    recorded: tuple[Path, str],
) -> None:
    path, live = recorded
    with Recording(path) as rec:
        n_messages = sum(1 for _ in rec.messages(rec.start_ns, None))
    port = free_port()
    player = spawn(port, "replay", str(path), "--speed", "2", "--hold", "--json")
    lines = _Lines(player)
    obs: Observer | None = None
    try:
        assert "into graph 'rec_replay' at x2" in lines.wait_for("playing")
        obs = Observer("rec_replay", port, presence=True)
        # (it answers no HELLO for the recorded agents: a replica that reaches them waits)
        obs.graph.join(timeout=10, reach=False)
        seen: list[int] = []

        def caught_up() -> bool:
            assert obs is not None
            seen.append(_beats(obs.graph))
            return obs.graph.state_digest() == live

        wait_until(caught_up, 30, "the joined replica holds the recorded graph's end")
        # played at its pace, not handed over at once: the beats came one after the other
        assert seen == sorted(seen) and len(set(seen)) >= 5, seen
        lines.wait_for("holding graph 'rec_replay'")
        player.send_signal(signal.SIGINT)
        out = lines.end(player)
        assert player.returncode == 0, "".join(lines.all)
    finally:
        reap(player)
        if obs is not None:
            obs.close()
    figures = json.loads(out)
    assert figures["digest"] == live and figures["into"] == "rec_replay"
    assert figures["messages"] == n_messages and figures["damaged"] is None


def test_a_replayed_window_ends_with_the_graph_at_its_end(recorded: tuple[Path, str]) -> None:
    path, _live = recorded
    with Recording(path) as rec:
        span = (rec.end_ns - rec.start_ns) / 1e9
        a, b = round(span / 4, 3), round(span * 3 / 4, 3)
        at_end = rec.graph_at(rec.start_ns + round(b * 1e9))
    res = cortex(
        "replay", str(path), "--from", str(a), "--to", str(b), "--speed", "4", "--json",
        port=free_port(),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    figures = json.loads(res.stdout)
    assert figures["digest"] == at_end.state_digest() and figures["reached_s"] == pytest.approx(b)
    assert "no other replica holds graph 'rec_replay'" in res.stderr


@pytest.mark.parametrize("damage", ["cut", "garbled"])
def test_a_damaged_recording_replays_up_to_the_damage(tmp_path: Path, damage: str) -> None:
    """Cut short (a crash) or with random bytes in the middle of a chunk: played up to the
    damage, which is named, and ended cleanly there."""
    path = tmp_path / "whole.mcap"
    scripted(path, steps=200, keyframe_every=50, chunk_bytes=4096)  # (many chunks)
    bad = tmp_path / f"{damage}.mcap"
    data = bytearray(path.read_bytes())
    if damage == "cut":
        data = data[: len(data) * 2 // 3]
    else:
        mid = middle_of_a_chunk_of(path, MESSAGES)
        data[mid : mid + 64] = random.Random(3).randbytes(64)
    bad.write_bytes(bytes(data))
    res = cortex("replay", str(bad), "--speed", "50", "--json", port=free_port())
    assert res.returncode == 0, res.stderr
    assert "stopped there" in res.stderr
    figures = json.loads(res.stdout)
    with Recording(bad) as rec:  # (the graph at the last message before the damage)
        readable = rec.graph_at(rec.start_ns + round(figures["reached_s"] * 1e9)).state_digest()
    with Recording(path) as whole:
        n = sum(1 for _ in whole.messages())
    assert figures["damaged"] and figures["digest"] == readable and figures["messages"] < n


def test_replay_refuses_what_it_cannot_do(recorded: tuple[Path, str]) -> None:
    path, _live = recorded
    port = free_port()
    busy = Observer("busy", port, presence=True)
    try:
        res = cortex("replay", str(path), "--graph", "busy", "--json", port=port)
        assert res.returncode != 0 and "graph 'busy' is live" in res.stderr
    finally:
        busy.close()
    for args, why in (
        (["--from", "99"], "--from 99.0 is outside the recording"),
        (["--from", "1", "--to", "0.5"], "--to 0.5 is before --from 1.0"),
        (["--speed", "0"], "--speed must be a finite number > 0"),
        (["--graph", "a/b"], "graph name 'a/b': use 1-64 letters"),
    ):
        res = cortex("replay", str(path), *args, "--json", port=port)
        assert res.returncode != 0 and why in res.stderr, res.stderr
    res = cortex("replay", str(path.with_name("none.mcap")), "--json", port=port)
    assert res.returncode != 0 and "no recording" in res.stderr


def _stable_spans(trace: list[tuple[int, str]], end: int, at_least_ns: int) -> list[int]:
    """The middles of the spans of at least ``at_least_ns`` over which a replica's digest
    (sampled as ``(time ns, digest)`` on each change) did not change."""
    spans = [*zip(trace, [*trace[1:], (end, "")], strict=True)]
    return [(a[0] + b[0]) // 2 for a, b in spans if b[0] - a[0] >= at_least_ns]


def test_the_demo_agents_recorded_and_replayed_end_with_the_live_graph(tmp_path: Path) -> None:
    """The demo's agents (the arm at 5 Hz with 3 cubes, the scene estimator, the simulation
    handler) recorded while they work: at instants when a test replica's graph stood still
    for 0.1 s, the recording's graph then is that replica's; once the agents have stopped,
    the recording ends with the live graph, and so does its replay in another graph."""
    run = DemoRun()
    path = tmp_path / "demo.mcap"
    recorder: subprocess.Popen[str] | None = None
    trace: list[tuple[int, str]] = []
    try:
        assert run.keeper("demo", "kinova_table") is not None
        recorder = spawn(
            run.port, "record", str(path), "--graph", "demo", "--keyframe-s", "1", "--streams"
        )
        workers = [
            run.start(*a)
            for a in (
                ("arm-controller", "--id", "4", "--graph", "demo", "--set", "rate_hz=5",
                 "--set", "params.cubes=3", "--set", "params.seed=11"),
                ("scene-estimator", "--id", "5", "--graph", "demo"),
                ("simulation-handler", "--id", "2", "--graph", "demo"),
            )
        ]  # fmt: skip
        assert all(w is not None for w in workers), [p.log_tail() for p in run.procs]
        g = run.observe(3)

        def sampled() -> bool:
            d = g.state_digest()
            if not trace or trace[-1][1] != d:
                trace.append((time.time_ns(), d))
            return g.has_node("cube_2") and len(trace) > 60

        wait_until(sampled, 60, "the agents at work (3 cubes, 60 changes seen)")
        middles = _stable_spans(trace, time.time_ns(), 100_000_000)
        for w in workers:
            assert w is not None
            w.stop()
        wait_until(
            lambda: not any(g.has_node(f"agent_{i}") for i in (2, 4, 5)), 20, "the agents gone"
        )
        wait_until(lambda: (sampled() or True) and trace[-1][0] < time.time_ns() - 500_000_000,
                   20, "the graph still for 0.5 s")  # fmt: skip
        live = g.state_digest()
        recorder.send_signal(signal.SIGINT)
        _out, err = recorder.communicate(timeout=30)
        assert recorder.returncode == 0, err
    finally:
        if recorder is not None:
            reap(recorder)
        run.close()
    _opens_in_foxglove(path)
    assert len(middles) >= 3, trace
    with Recording(path) as rec:
        assert rec.damaged is None and rec.graph_at().state_digest() == live
        held = dict(trace)
        at = {t: next(d for s, d in reversed(trace) if s <= t) for t in middles}
        for t, digest in at.items():
            assert rec.graph_at(t).state_digest() == digest, (t, held.get(t))
        first = next(iter(at))
        shown = dump_world(rec.graph_at(first))
        at_s = f"{(first - rec.start_ns) / 1e9:.6f}"
    dumped = cortex("graph", "dump", "--file", str(path), "--at", at_s)  # (the same, from the CLI)
    assert dumped.returncode == 0, dumped.stderr
    assert json.loads(dumped.stdout) == shown
    port = free_port()
    player = spawn(port, "replay", str(path), "--speed", "4", "--hold")
    lines = _Lines(player)
    obs: Observer | None = None
    try:
        lines.wait_for("into graph 'demo_replay'")
        obs = Observer("demo_replay", port, presence=True)
        obs.graph.join(timeout=10, reach=False)
        lines.wait_for("holding graph 'demo_replay'", 60)
        wait_until(lambda: obs is not None and obs.graph.state_digest() == live, 30, "replayed")
    finally:
        reap(player)
        if obs is not None:
            obs.close()


def _opens_in_foxglove(path: Path) -> None:
    """What a tool outside the project reads of a recording of the demo: the RT tree on /tf
    (the camera's frame among its children), a scene, the wrist camera's colour and depth."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()
                   if c.schema_id}  # fmt: skip
        children: set[str] = set()
        encodings: dict[str, str] = {}
        for _s, channel, _m, msg in reader.iter_decoded_messages(topics=list(schemas)):
            if channel.topic == "/tf":
                children |= {t.child_frame_id for t in msg.transforms}
            elif schemas[channel.topic] == "foxglove.RawImage":
                assert len(msg.data) == msg.step * msg.height > 0
                encodings[channel.topic] = msg.encoding
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/scene"] == "foxglove.SceneUpdate"
    cameras = [n for n in children if "camera" in n]
    assert cameras, children
    assert {"rgb8", "16UC1"} <= set(encodings.values()), encodings


def test_what_no_delta_brought_is_repaired_into_the_recording(tmp_path: Path) -> None:
    """An entry a live replica holds but never sent as a delta (it came to that replica by
    hand) reaches the recording by anti-entropy: the recorder is a live peer, answered."""
    port = free_port()
    path = tmp_path / "repaired.mcap"
    obs = Observer("fix", port, presence=True)
    recorder: subprocess.Popen[str] | None = None
    try:
        obs.graph.insert_node("root", "world")
        recorder = spawn(port, "record", str(path), "--graph", "fix")
        lines = _Lines(recorder)
        lines.wait_for("recording graph 'fix'")
        elsewhere = Graph(77)
        elsewhere.receive(obs.graph.snapshot())
        elsewhere.insert_node("cube", "ghost")
        obs.graph.receive(elsewhere.snapshot())  # (merged here alone: no delta leaves)
        assert obs.graph.has_node("ghost")
        wait_until(lambda: bool(obs.transport.peers()), 10, "the recorder a live peer")
        (recorder_id,) = obs.transport.peers()

        def repaired() -> bool:
            held = obs.replica_of(recorder_id)
            return held is not None and held.has_node("ghost")

        wait_until(repaired, 30, "the recorder's replica repaired")
        recorder.send_signal(signal.SIGINT)
        lines.end(recorder)
        assert recorder.returncode == 0, "".join(lines.all)
    finally:
        if recorder is not None:
            reap(recorder)
        obs.close()
    with Recording(path) as rec:
        assert not rec.graph_at(rec.start_ns).has_node("ghost")
        assert rec.graph_at().has_node("ghost")
