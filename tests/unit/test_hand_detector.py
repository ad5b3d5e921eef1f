"""The hand detector's fingertips grasp a cube in the simulation; MediaPipe is optional."""

from __future__ import annotations

import numpy as np
import pytest

from agents.perception.hands import FingertipWriter, ScriptedPinch
from dsr import Graph
from dsr.world import load_world, packaged_worlds
from sim.handler import SimulationHandler


def test_a_scripted_pinch_grasps_lifts_and_puts_back_the_cube() -> None:
    g = Graph(1, "hands")
    load_world(g, packaged_worlds()["kinova_table"])
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [437.0, 0.0, 20.0], [0.0, 0.0, 0.4])
    h = SimulationHandler(g)  # (told no fingertip noise: the hand node states it)
    writer = FingertipWriter(g, "camera", sigma_mm=8.0)
    hand = ScriptedPinch(np.random.default_rng(2), sigma_mm=8.0, dropout=0.05)
    held, heights, emas = [], [], set()
    try:
        h.tick()
        for _ in range(180):  # 9 s at 20 Hz: one whole cycle
            e = g.get_edge("root", "cube_0", "virtual_RT")
            from dsr.rtmath import make_rt

            world_cube = make_rt(e["rt_translation"], e["rt_rotation_euler_xyz"])
            writer.update(hand.tips(world_cube, g.rt.transform("root", "camera")))
            h.tick()
            held.append(g.find_edge("right_hand", "cube_0", "grasping") is not None)
            emas |= {gr.ema for gr in h.grasps.values()}
            heights.append(float(g.get_edge("root", "cube_0", "virtual_RT")["rt_translation"][2]))
        assert g.rt.parent_of("right_hand") == g.id_of("camera")
        assert g.rt.parent_of("thumb_tip") == g.id_of("right_hand")
        assert any(held) and not held[-1]  # grasped, then released
        stated = g.get_node("right_hand")
        assert stated is not None
        assert stated.get("noise_sigma_mm") == pytest.approx(8.0 * np.sqrt(0.6 / 1.4))
        assert stated.get("smoothing_ema") == pytest.approx(0.6)
        assert len(emas) == 1 and emas.pop() == pytest.approx(0.6)  # (the grasp took it)
        assert max(heights) > 90.0  # lifted about 10 cm with the fingers
        assert heights[-1] == pytest.approx(20.0, abs=1.0)  # back on the table
    finally:
        h.close()


def test_a_lost_hand_drops_its_fingertips_after_the_hysteresis() -> None:
    g = Graph(1, "hands")
    load_world(g, packaged_worlds()["kinova_table"])
    w = FingertipWriter(g, "camera", hysteresis=2)
    w.update([np.array([0.0, 0.0, 500.0]), np.array([60.0, 0.0, 500.0])])
    assert g.find_edge("right_hand", "index_tip", "RT") is not None
    w.update(None)
    assert g.find_edge("right_hand", "index_tip", "RT") is not None
    w.update(None)
    assert g.find_edge("right_hand", "index_tip", "RT") is None
    with pytest.raises(ValueError, match="0 < ema <= 1"):
        FingertipWriter(g, ema=0.0)


def test_mediapipe_loads_and_finds_no_hand_on_a_blank_frame() -> None:
    pytest.importorskip("mediapipe", reason="the optional 'hands' extra is not installed")
    from agents.perception.hands import MediaPipeHands
    from hw.camera import D415_640

    mp = MediaPipeHands(D415_640)
    try:
        blank = np.zeros((480, 640, 3), np.uint8)
        assert mp.tips(blank, np.zeros((480, 640), np.float32)) is None
    finally:
        mp.close()
