"""pydsr over the network: a file seeds a live graph, no file joins it."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

from dsr import EventKind, Graph, JoinTimeout
from dsr.world import packaged_worlds
from dsr.zenoh.testing import free_port, loopback_settings, wait_until
from dsr.zenoh.transport import ZenohTransport
from pydsr import Attribute, DSRGraph, Node, _net, signals
from tests.integration.procs import ROOT, reap


@pytest.fixture(autouse=True)
def own_network() -> Iterator[None]:
    _net.configure(loopback_settings(free_port()))
    yield
    _net.shutdown()


def test_a_file_seeds_the_graph_and_a_graph_without_file_joins_it() -> None:
    seeder = DSRGraph(0, "pylab", 11, str(packaged_worlds()["kinova_table"]))
    joiner = DSRGraph(0, "pylab", 12)
    try:
        assert joiner.ready and seeder.ready  # the constructor returns a ready replica
        assert joiner.get_node("camera") is not None
        nid = joiner.insert_node(Node(12, "cube", "cube_7"))
        wait_until(lambda: seeder.get_node("cube_7") is not None, 10, "the joiner's write")
        cube = seeder.get_node(nid)
        assert cube is not None and cube.agent_id == 12
        wait_until(lambda: seeder.get_node("agent_12") is not None, 10, "presence")
    finally:
        joiner.close()
        seeder.close()


def test_graphs_one_after_another_in_one_process() -> None:
    for i in range(3):
        with DSRGraph(0, "serial", 20 + i, str(packaged_worlds()["kinova_table"])) as g:
            assert g.get_node("camera") is not None


def test_joining_with_nobody_there_raises_a_clear_error() -> None:
    with pytest.raises(JoinTimeout, match="nobody_home"):
        DSRGraph(0, "nobody_home", 13, join_timeout=0.3)


def test_a_restarted_seeding_agent_leaves_the_live_graphs_newer_values_in_place() -> None:
    world = str(packaged_worlds()["kinova_table"])
    first = DSRGraph(0, "reseed", 11, world)
    other = DSRGraph(0, "reseed", 12)
    try:
        cam = other.get_node("camera")
        assert cam is not None
        assert cam.attrs["cam_depth_height"].value == 480  # the file's
        cam.attrs["cam_depth_height"] = Attribute(720, 12)  # newer than the file
        assert other.update_node(cam)
        wait_until(
            lambda: first.get_node("camera").attrs["cam_depth_height"].value == 720,
            10,
            "the new value at the seeder",
        )
        first.close()  # the seeding agent goes, and comes back with its file
        again = DSRGraph(0, "reseed", 11, world)
        try:
            for g in (again, other):
                assert g.get_node("camera").attrs["cam_depth_height"].value == 720
        finally:
            again.close()
    finally:
        other.close()


WRITER = """
import sys, time
from pydsr import Attribute, DSRGraph, Node
g = DSRGraph(0, "restart", 30, sys.argv[1])  # the same command every time: with its file
node = g.get_node("counter")
if node is None:
    g.insert_node(Node(30, "object", "counter"))
    node = g.get_node("counter")
count = node.attrs["heartbeat"].value if "heartbeat" in node.attrs else 0
print(count, flush=True)
while True:  # 1 kHz
    count += 1
    node.attrs["heartbeat"] = Attribute(count, 30)
    g.update_node(node)
    time.sleep(0.001)
"""


def test_a_pydsr_writer_restarted_with_its_file_loses_no_write_at_1khz() -> None:
    """Killed and restarted with the same id and file: it joins the live graph (the file
    left unread) and is ready only once it reaches the reader; anti-entropy is off, so a
    write left for it would be a gap in the counter."""
    port = free_port()
    _net.configure(loopback_settings(port))
    env = {
        **os.environ,
        "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}",
        "PYTHONUNBUFFERED": "1",
    }
    world = str(packaged_worlds()["kinova_table"])

    def writer() -> tuple[subprocess.Popen[str], int]:
        p = subprocess.Popen(
            [sys.executable, "-c", WRITER, world],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            stdin=subprocess.DEVNULL,
        )
        assert p.stdout is not None
        line = p.stdout.readline()
        assert line.strip(), p.stderr.read() if p.stderr else ""
        return p, int(line)

    first, c = writer()
    assert c == 0
    reader = Graph(31, "restart", transport=ZenohTransport(_net.session(), "restart"))
    seen: list[int] = []
    procs = [first]
    try:
        reader.join(timeout=10)
        reader.subscribe(
            lambda ev: seen.append(v) if (v := ev.value_of("heartbeat")) else None,
            {EventKind.UPDATE_NODE_ATTR},
        )
        wait_until(lambda: len(seen) >= 200, 20, "the first writer's counter")
        reap(first)
        second, c0 = writer()
        procs.append(second)
        assert c0 >= 200  # it joined the live graph: the file would have said nothing
        wait_until(lambda: bool(seen) and seen[-1] >= c0 + 500, 20, "the restarted writer")
        new = [v for v in seen if v > c0]
        assert new[:500] == list(range(c0 + 1, c0 + 501)), "writes after the restart lost"
    finally:
        for p in procs:
            reap(p)
        reader.close()


FLOOD = """
import sys
from pydsr import Attribute, DSRGraph, Node
g = DSRGraph(0, "flood", 40, sys.argv[1])
g.insert_node(Node(40, "object", "counter"))
node = g.get_node("counter")
print("ready", flush=True)
sys.stdin.readline()  # the reader is there
for i in range(1, int(sys.argv[2]) + 1):  # flat out
    node.attrs["heartbeat"] = Attribute(i, 40)
    g.update_node(node)
print("done", flush=True)
sys.stdin.readline()
"""


def test_a_pydsr_handler_reads_every_value_of_a_flat_out_writer() -> None:
    """As in CORTEX: the UPDATE_NODE_ATTR handler reads the node with get_node and finds each
    value written, in order, although the writer's updates travel coalesced."""
    port = free_port()
    _net.configure(loopback_settings(port))
    env = {
        **os.environ,
        "CORTEX_ZENOH_RENDEZVOUS": f"tcp/127.0.0.1:{port}",
        "PYTHONUNBUFFERED": "1",
    }
    n = 20_000
    writer = subprocess.Popen(
        [sys.executable, "-c", FLOOD, str(packaged_worlds()["kinova_table"]), str(n)],
        cwd=ROOT,
        env=env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert writer.stdout is not None and writer.stdin is not None
    try:
        assert writer.stdout.readline().strip() == "ready", (
            writer.stderr.read() if writer.stderr else ""
        )
        reader = DSRGraph(0, "flood", 41)
        read: list[int] = []

        def on_attr(nid: int, names: list[str]) -> None:
            node = reader.get_node(nid)
            if node is not None and "heartbeat" in names:
                read.append(node.attrs["heartbeat"].value)

        signals.connect(reader, signals.UPDATE_NODE_ATTR, on_attr)
        writer.stdin.write("go\n")
        writer.stdin.flush()
        assert writer.stdout.readline().strip() == "done"
        wait_until(lambda: bool(read) and read[-1] == n, 30, "the last value")
        assert read == list(range(1, n + 1))
        reader.close()
    finally:
        reap(writer)
