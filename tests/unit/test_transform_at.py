"""Transforms at an instant (``graph.rt.transform_at``), against analytic motion.

A frame slides at constant speed and another turns at a constant rate about a fixed axis, both
written every 1/128 s with their stamps; between two recorded poses the lookup interpolates
translation linearly and rotation by slerp, which is exact for such motion. So through a chain
of six RT edges, any instant inside the history must come back to within float64 rounding.
(Pose attributes are float32 vectors, as CORTEX's are: every pose written here, the static
ones and each sample of the motion, is exactly representable in them, so that the only error
left is the lookup's.)
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsr import Graph, OutsideHistory
from dsr._posehist import SLACK
from dsr.errors import DSRError
from dsr.rtmath import invert, make_rt

STEP_NS = 7_812_500  # a pose every 1/128 s
SAMPLES = 129  # 1 s of motion
VELOCITY = np.array([128.0, -64.0, 32.0])  # mm/s: whole mm at every sample
RATE = 1.0  # rad/s about the turner's x axis: 1/128 rad steps
T0 = time.time_ns() - 60 * 1_000_000_000  # (a minute ago: every stamp is in the past)


STATIC = {  # parent -> child: (translation, euler), tilted so that the turn's axis is general
    ("world", "base"): ([100.0, 50.0, 700.0], [0.125, -0.25, 0.375]),
    ("turner", "wrist"): ([0.0, 0.0, 80.0], [0.0, 0.5, 0.0]),
    ("wrist", "camera"): ([12.0, -30.0, 5.5], [-0.375, 0.0, 1.25]),
    ("camera", "tip"): ([0.0, 3.25, 40.0], [0.25, 0.125, -0.5]),
}
OFFSET = np.array([10.0, 20.0, 30.0])
TURNER_AT = np.array([0.0, 0.0, 150.0])


def _slider(s: float) -> np.ndarray:
    return make_rt(OFFSET + VELOCITY * s, [0.0, 0.0, 0.0])


def _turner(s: float) -> np.ndarray:
    return make_rt(TURNER_AT, [RATE * s, 0.0, 0.0])


def _truth(s: float) -> np.ndarray:
    """world <- tip at s seconds after T0."""
    m: np.ndarray = make_rt(*STATIC[("world", "base")]) @ _slider(s) @ _turner(s)
    for key in (("turner", "wrist"), ("wrist", "camera"), ("camera", "tip")):
        m = m @ make_rt(*STATIC[key])
    return m


def _chain(history_s: float = 5.0, history: int = 8192) -> Graph:
    g = Graph(1, history_s=history_s, history=history)
    g.insert_node("root", "world")
    for name in ("base", "slider", "turner", "wrist", "camera", "tip"):
        g.insert_node("transform", name)
    for (p, c), (t, r) in STATIC.items():
        g.rt.insert_or_assign(p, c, t, r, timestamp=T0)
    for i in range(SAMPLES):
        s = i * STEP_NS / 1e9
        stamp = T0 + i * STEP_NS
        g.rt.insert_or_assign("base", "slider", OFFSET + VELOCITY * s, [0, 0, 0], timestamp=stamp)
        g.rt.insert_or_assign("slider", "turner", TURNER_AT, [RATE * s, 0, 0], timestamp=stamp)
    return g


GRAPH = _chain()


def _errors(m: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Translation error (mm) and the angle (rad) of the rotation between the two (by atan2
    of its axis part and its cosine: precise for tiny angles, which acos is not)."""
    dt = float(np.linalg.norm(m[:3, 3] - truth[:3, 3]))
    d = m[:3, :3].T @ truth[:3, :3]
    axis = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2
    return dt, math.atan2(float(np.linalg.norm(axis)), (np.trace(d) - 1) / 2)


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=0, max_value=(SAMPLES - 1) * STEP_NS))
def test_inside_the_history_a_six_edge_chain_matches_the_motion(offset_ns: int) -> None:
    m = GRAPH.rt.transform_at("world", "tip", T0 + offset_ns)
    dt, dr = _errors(m, _truth(offset_ns / 1e9))
    assert dt < 1e-6 and dr < 1e-9, (dt, dr)
    # and between two frames on either side of the moving ones: camera <- base
    back = GRAPH.rt.transform_at("camera", "base", T0 + offset_ns)
    cam = _truth(offset_ns / 1e9) @ invert(make_rt(*STATIC[("camera", "tip")]))  # world <- cam
    expect = invert(cam) @ make_rt(*STATIC[("world", "base")])
    dt, dr = _errors(back, expect)
    assert dt < 1e-6 and dr < 1e-9, (dt, dr)


def test_after_the_last_pose_that_pose_holds_and_at_a_sample_it_is_exact() -> None:
    last = T0 + (SAMPLES - 1) * STEP_NS
    later = GRAPH.rt.transform_at("world", "tip", last + 10**12)
    assert np.allclose(later, GRAPH.rt.transform("world", "tip"), atol=1e-9)
    at = GRAPH.rt.transform_at("world", "tip", T0 + 37 * STEP_NS)
    dt, dr = _errors(at, _truth(37 * STEP_NS / 1e9))
    assert dt < 1e-6 and dr < 1e-9


def test_before_the_history_the_error_names_the_edge_and_its_span() -> None:
    with pytest.raises(OutsideHistory) as err:
        GRAPH.rt.transform_at("world", "tip", T0 - 1_000_000)
    e = err.value
    assert e.span is not None and e.span[0] == T0 and e.at == T0 - 1_000_000
    assert e.edge == "'camera' -> 'tip'"  # (the first edge up from the source)
    assert str(T0) in str(e) and "before the first" in str(e)
    with pytest.raises(DSRError, match="int of ns"):
        GRAPH.rt.transform_at("world", "tip", 1.5)  # type: ignore[arg-type]


def test_the_history_keeps_its_last_seconds_and_drops_older_poses() -> None:
    g = Graph(1, history_s=0.25)
    g.insert_node("root", "world")
    g.insert_node("transform", "slider")
    n, step = 300, 10_000_000  # 3 s of poses, 10 ms apart
    for i in range(n):
        g.rt.insert_or_assign(
            "world", "slider", [float(i), 0, 0], [0, 0, 0], timestamp=T0 + i * step
        )
    hist = g.rt.history("world", "slider")
    first, last = hist[0][0], hist[-1][0]
    assert last == T0 + (n - 1) * step
    # at least the window (and the pose that holds at its start), at most SLACK poses more
    assert last - first >= 250_000_000
    assert len(hist) <= 25 + 1 + SLACK
    inside = g.rt.transform_at("world", "slider", last - 200_000_000)
    assert abs(inside[0, 3] - (n - 1 - 20)) < 1e-9
    with pytest.raises(OutsideHistory):
        g.rt.transform_at("world", "slider", T0 + step)


def test_the_count_bound_holds_exactly_and_a_late_stamp_goes_in_its_place() -> None:
    g = Graph(1, history=4, history_s=0)
    g.insert_node("root", "world")
    g.insert_node("transform", "f")
    for i in (0, 1, 3, 2):  # the pose stamped 2 arrives last (its writer's clock is behind)
        g.rt.insert_or_assign("world", "f", [10.0 * i, 0, 0], [0, 0, 0], timestamp=T0 + i * STEP_NS)
    assert [h[0] for h in g.rt.history("world", "f")] == [T0 + i * STEP_NS for i in range(4)]
    mid = g.rt.transform_at("world", "f", T0 + 2 * STEP_NS + STEP_NS // 2)
    assert abs(mid[0, 3] - 25.0) < 1e-9
    g.rt.insert_or_assign("world", "f", [40.0, 0, 0], [0, 0, 0], timestamp=T0 + 4 * STEP_NS)
    assert len(g.rt.history("world", "f")) == 4


def test_bad_history_settings_are_refused() -> None:
    bad: list[dict[str, Any]] = [
        {"history": 0},
        {"history": 2.5},
        {"history_s": -1},
        {"history_s": float("nan")},
    ]
    for kw in bad:
        with pytest.raises(DSRError, match="history"):
            Graph(1, **kw)


def test_an_agents_pose_history_follows_its_configuration() -> None:
    from agents.builtin import IdleAgent
    from agents.config import load_config
    from dsr.zenoh.session import open_session
    from dsr.zenoh.testing import free_port, loopback_settings

    session = open_session(loopback_settings(free_port()))
    try:
        sets = ["graph=hist", "agent.id=41", "join_timeout=0.05", "pose_history_s=1.0"]
        agent = IdleAgent(load_config(None, sets, env={}), session=session)
        agent.start()
        try:
            g = agent.graph
            g.insert_node("root", "world")
            g.insert_node("transform", "f")
            step = 10_000_000
            for i in range(400):  # 4 s of poses, 10 ms apart
                g.rt.insert_or_assign("world", "f", [i, 0, 0], [0, 0, 0], timestamp=T0 + i * step)
            assert abs(g.rt.transform_at("world", "f", T0 + 350 * step)[0, 3] - 350) < 1e-9
            with pytest.raises(OutsideHistory):  # 2.5 s before the last: beyond its 1 s
                g.rt.transform_at("world", "f", T0 + 149 * step)
        finally:
            agent.stop()
    finally:
        session.close()
