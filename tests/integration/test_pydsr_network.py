"""pydsr over the network: a file seeds a live graph, no file joins it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from dsr import JoinTimeout
from dsr.world import packaged_worlds
from pydsr import DSRGraph, Node, _net
from tests.netutil import free_port, loopback_settings, wait_until


@pytest.fixture(autouse=True)
def own_network() -> Iterator[None]:
    _net.configure(loopback_settings(free_port()))
    yield
    _net.shutdown()


def test_a_file_seeds_the_graph_and_a_graph_without_file_joins_it() -> None:
    seeder = DSRGraph(0, "pylab", 11, str(packaged_worlds()["kinova_table"]))
    joiner = DSRGraph(0, "pylab", 12)
    try:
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
