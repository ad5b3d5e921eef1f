from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dsr import DSRError, Graph, MalformedWorld, ValueType
from dsr.world import dump_world, load_world, packaged_worlds, save_world
from tests.conftest import SHARED_WORLD


def _round_trip(path: Path, tmp_path: Path) -> None:
    g = Graph(1)
    load_world(g, path, register_types=True)
    out = tmp_path / "out.json"
    save_world(g, out)
    g2 = Graph(2)
    load_world(g2, out, register_types=True)
    assert dump_world(g) == dump_world(g2)
    for n in g.nodes():
        m = g2.get_node(n.id)
        assert (m.name, m.type) == (n.name, n.type)
        assert {k: a.type for k, a in m.attrs.items()} == {k: a.type for k, a in n.attrs.items()}


def test_packaged_worlds_load_and_round_trip(tmp_path: Path) -> None:
    worlds = packaged_worlds()
    assert "kinova_table" in worlds
    for path in worlds.values():
        _round_trip(path, tmp_path)
    g = Graph(1)
    load_world(g, worlds["kinova_table"])
    cam = g.rt.transform_point("root", [0, 0, 0], "camera")
    assert abs(cam[2] - 650) < 1e-3  # the wrist camera 650 mm above the table


@pytest.mark.skipif(not SHARED_WORLD.exists(), reason="../shared/worlds is not beside the clone")
def test_the_cortex_world_loads_and_round_trips(tmp_path: Path) -> None:
    g = Graph(1)
    assert load_world(g, SHARED_WORLD) == 41
    assert len(g.edges("RT")) == 39
    assert g.get_node("root").attrs["parent"].type == ValueType.UINT64
    assert g.get_node("viriato_head_camera_sensor")["cam_rgb"] == b""
    assert g.rt.parent_of("floor") == g.id_of("root")
    _round_trip(SHARED_WORLD, tmp_path)
    raw = json.loads(SHARED_WORLD.read_text())
    mine = dump_world(g)["DSRModel"]["symbols"]
    assert set(mine) == set(raw["DSRModel"]["symbols"])  # ids kept as in the file


@pytest.mark.parametrize(
    ("doc", "match"),
    [
        ({"nope": 1}, "DSRModel"),
        ({"DSRModel": {"symbols": {"1": {"id": "x", "name": "a", "type": "world"}}}}, "integer"),
        ({"DSRModel": {"symbols": {"1": {"id": "1", "name": "a", "type": "ufo"}}}}, "ufo"),
        (
            {
                "DSRModel": {
                    "symbols": {
                        "1": {
                            "id": "1",
                            "name": "a",
                            "type": "world",
                            "attribute": {"level": {"type": 99, "value": 1}},
                        }
                    }
                }
            },
            "type tag",
        ),
        (
            {
                "DSRModel": {
                    "symbols": {
                        "1": {
                            "id": "1",
                            "name": "a",
                            "type": "world",
                            "attribute": {"level": {"type": 0, "value": "x"}},
                        }
                    }
                }
            },
            "level",
        ),
        (
            {
                "DSRModel": {
                    "symbols": {
                        "1": {
                            "id": "1",
                            "name": "a",
                            "type": "world",
                            "links": [{"src": "1", "dst": "2", "label": "RT"}],
                        }
                    }
                }
            },
            "not a symbol",
        ),
    ],
)
def test_malformed_worlds_give_clear_errors(doc: dict[str, object], match: str) -> None:
    with pytest.raises(MalformedWorld, match=match):
        load_world(Graph(1), doc)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(MalformedWorld, match="does not exist"):
        load_world(Graph(1), tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(MalformedWorld, match="not valid JSON"):
        load_world(Graph(1), bad)
    g = Graph(1)
    load_world(g, packaged_worlds()["kinova_table"])
    with pytest.raises(DSRError, match="already used"):
        load_world(g, packaged_worlds()["kinova_table"])


def test_a_dump_of_a_live_graph_loads_into_another_agent_and_replicates() -> None:
    from dsr import Hub

    a = Graph(5)
    load_world(a, packaged_worlds()["kinova_table"])
    a.insert_node("transform", "cube_9")
    a.rt.insert_or_assign("camera", "cube_9", [1, 2, 3], [0, 0, 0])
    a.insert_node("transform", "kid")
    a.rt.insert_or_assign("cube_9", "kid", [1, 0, 0], [0, 0, 0])
    doc = dump_world(a)
    hub = Hub()
    b = Graph(6, transport=hub.transport())
    c = Graph(7, transport=hub.transport())
    load_world(b, doc)  # ids of agent 5 become ids of agent 6, references follow
    hub.run_until_quiet()
    for g in (b, c):
        assert g.id_of("cube_9") >> 32 == 6 and g.rt.parent_of("kid") == g.id_of("cube_9")
        assert g.get_attr("kid", "parent") == g.id_of("cube_9")
        assert np.allclose(g.rt.transform("root", "kid"), a.rt.transform("root", "kid"))
    assert c.stats()["rejected"] == 0
