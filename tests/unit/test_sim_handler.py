"""The simulation handler keeps PyBullet and the graph in step both ways."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dsr import VIRTUAL_RT, DSRError, Graph
from dsr.rtmath import Array, make_rt
from dsr.world import load_world, packaged_worlds
from sim.bullet import matrix_from_bullet
from sim.handler import SimulationHandler, _changed
from sim.models import ModelError, load_models
from sim.tracking import Fusion, ema_noise


@pytest.fixture
def scene() -> tuple[Graph, SimulationHandler]:
    g = Graph(1)
    load_world(g, packaged_worlds()["kinova_table"])  # its table's top is at z = 0
    return g, SimulationHandler(g)


def _virtual_z(g: Graph, node: str) -> float:
    e = g.get_edge("root", node, VIRTUAL_RT)
    return float(e["rt_translation"][2])


def test_a_cube_under_the_camera_falls_onto_the_table(
    scene: tuple[Graph, SimulationHandler],
) -> None:
    g, h = scene
    cam_h = g.rt.transform_point("root", [0, 0, 0], "camera")[2]
    cube = g.insert_node("cube", "cube_0")
    # perceived 80 mm too high: the camera looks down from 650 mm; the cube rests at 20 mm
    g.rt.insert_or_assign("camera", cube, [0, 0, cam_h - 100], [0, 0, 0])
    h.tick()
    assert cube in h.bodies
    assert 80 < _virtual_z(g, "cube_0") < 100  # falling: 12 mm in the first 50 ms
    for _ in range(20):
        h.tick()
    assert abs(_virtual_z(g, "cube_0") - 20) < 1.0
    assert h.time == pytest.approx(21 * 0.05)
    # the virtual_RT edge is symbolic: the RT tree still says camera -> cube
    assert g.rt.parent_of(cube) == g.id_of("camera")
    assert g.find_edge("root", cube, "RT") is None


def test_moved_and_deleted_nodes_move_and_leave_the_simulation(
    scene: tuple[Graph, SimulationHandler],
) -> None:
    g, h = scene
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
    for _ in range(5):
        h.tick()
    g.rt.insert_or_assign("root", cube, [300, 50, 20], [0, 0, 0.5])  # new perception
    h.tick()
    pose = h.body_pose(cube)
    assert np.allclose(pose[:2, 3], [300, 50], atol=1.0)
    g.delete_node(cube)
    h.tick()
    assert cube not in h.bodies and h.world.p.getNumBodies(physicsClientId=h.world.cid) == 1


def test_bad_models_and_poseless_cubes_are_reported_and_the_handler_keeps_going(
    scene: tuple[Graph, SimulationHandler],
    caplog: pytest.LogCaptureFixture,
) -> None:
    g, h = scene
    with caplog.at_level(logging.WARNING):
        g.insert_node("cube", "floating_free")  # no RT path to the root
        odd = g.insert_node("object", "odd", {"sim_object_model": "dodecahedron"})
        g.rt.insert_or_assign("root", odd, [0, 0, 100], [0, 0, 0])
        good = g.insert_node("cube", "good")
        g.rt.insert_or_assign("root", good, [0, 200, 20], [0, 0, 0])
        for _ in range(3):
            h.tick()
    assert "floating_free" in caplog.text and "has no RT path" in caplog.text
    assert "dodecahedron" in caplog.text
    assert good in h.bodies and len(h.bodies) == 2  # the table and the good cube
    with pytest.raises(DSRError):
        SimulationHandler(g, tick_s=0)


def test_models_come_from_data_and_are_validated(tmp_path) -> None:  # type: ignore[no-untyped-def]
    models = load_models()
    assert models["cube"].size == (0.04, 0.04, 0.04) and models["cube"].mass == 0.1
    assert models["box"].shape == "open_box"
    bad = tmp_path / "m.json"
    bad.write_text('{"blob": {"shape": "torus"}}')
    with pytest.raises(ModelError, match="torus"):
        load_models(bad)
    bad.write_text('{"c": {"shape": "box", "size": [0.1, 0, 0.1], "mass": 1}}')
    with pytest.raises(ModelError, match="positive"):
        load_models(bad)


def test_inertia_comes_from_the_shape(scene: tuple[Graph, SimulationHandler]) -> None:
    g, h = scene
    cube = g.insert_node("cube", "c")
    g.rt.insert_or_assign("root", cube, [0, 0, 20], [0, 0, 0])
    h.tick()
    info = h.world.p.getDynamicsInfo(h.bodies[cube].body, -1, physicsClientId=h.world.cid)
    mass, inertia = info[0], info[2]
    assert mass == pytest.approx(0.1)
    assert inertia[0] == pytest.approx(0.1 * (0.04**2 + 0.04**2) / 12, rel=1e-3)


def test_fingertips_pinching_a_cube_grasp_it_carry_it_and_release_it(
    scene: tuple[Graph, SimulationHandler],
) -> None:
    g, h = scene
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
    hand = g.insert_node("hand", "right_hand")
    g.rt.insert_or_assign("root", hand, [100, 0, 20], [0, 0, 0])
    thumb, index = g.insert_node("fingertip", "thumb_tip"), g.insert_node("fingertip", "index_tip")

    def fingers(gap: float, lift: float) -> None:
        g.rt.insert_or_assign(hand, thumb, [-gap, 0, lift], [0, 0, 0])
        g.rt.insert_or_assign(hand, index, [gap, 0, lift], [0, 0, 0])

    fingers(60, 0)  # open: no contact
    for _ in range(5):
        h.tick()
    assert g.find_edge(hand, cube, "grasping") is None
    fingers(30, 0)  # pads 10 mm outside the faces, 15 mm spheres: a pinch
    h.tick()
    assert g.find_edge(hand, cube, "grasping") is not None
    for k in range(1, 11):  # lift 100 mm
        fingers(30, 10 * k)
        h.tick()
    for _ in range(5):  # hold still: the carried pose is smoothed, so it catches up
        h.tick()
    assert _virtual_z(g, "cube_0") == pytest.approx(120, abs=2)  # carried, no gravity
    fingers(80, 100)  # open the hand in the air
    for _ in range(4):
        h.tick()
    assert g.find_edge(hand, cube, "grasping") is not None  # not yet: 5 ticks of no contact
    h.tick()
    assert g.find_edge(hand, cube, "grasping") is None
    for _ in range(20):
        h.tick()
    assert _virtual_z(g, "cube_0") == pytest.approx(20, abs=1)  # dynamic again: on the table


class _Pinch:
    """A cube at (100, 0) on the table and a hand of two fingertips whose readings come as
    the hand detector makes them: noisy (``sigma`` mm per axis), smoothed by its EMA."""

    def __init__(self, sigma: float, seed: int, stated_sigma: float | None = None) -> None:
        self.g = g = Graph(1, "w")
        load_world(g, packaged_worlds()["kinova_table"])
        stated = sigma if stated_sigma is None else stated_sigma
        self.h = SimulationHandler(g, fingertip_sigma_mm=stated, fingertip_ema=0.6)
        self.cube = g.insert_node("cube", "cube_0")
        g.rt.insert_or_assign("root", self.cube, [100, 0, 20], [0, 0, 0])
        self.hand = g.insert_node("hand", "right_hand")
        g.rt.insert_or_assign("root", self.hand, [100, 0, 20], [0, 0, 0])
        self.tips = [g.insert_node("fingertip", n) for n in ("thumb_tip", "index_tip")]
        self.sigma, self.rng = sigma, np.random.default_rng(seed)
        self.ema = [np.array([-60.0, 0, 0]), np.array([60.0, 0, 0])]

    def read(self, gap: float, side: float = 0.0, up: float = 0.0, stray: float = 0.0) -> None:
        """One tick: the tips ``gap`` mm either side of the cube's centre along x, ``side``
        along y, ``up`` above; the first tip's reading ``stray`` mm further along x."""
        for i, sign in enumerate((-1.0, 1.0)):
            raw = np.array([sign * gap + (stray if i == 0 else 0.0), side, up])
            raw += self.rng.normal(0, self.sigma, 3)
            self.ema[i] = 0.6 * raw + 0.4 * self.ema[i]
            self.g.rt.insert_or_assign(self.hand, self.tips[i], self.ema[i].tolist(), [0, 0, 0])
        self.h.tick()

    def held(self) -> bool:
        return self.g.find_edge(self.hand, self.cube, "grasping") is not None

    def placed(self) -> Array:
        """Where the cube is on the table, once let go and settled (mm)."""
        for _ in range(10):
            self.h.tick()
        return np.asarray(self.h.body_pose(self.cube)[:2, 3])


def test_a_released_cube_is_left_where_the_fingers_last_held_it() -> None:
    """The fingers open and leave sideways: what they read once they no longer touch the
    cube is no evidence of where it is, so it is put down where they last held it (where
    their midpoint rested: one stray reading does not move it)."""
    p = _Pinch(4.0, seed=5)
    try:
        for gap in (60, 45, 30, 30, 30, 30, 30):
            p.read(gap)
        assert p.held()
        for _ in range(20):
            p.read(30)
        held = p.h.body_pose(p.cube)[:2, 3].copy()
        for _ in range(8):  # open, and away to one side
            p.read(90, side=40.0)
        assert not p.held()
        placed = p.placed()
        assert float(np.linalg.norm(placed - held)) < 2.0, (placed, held)
        assert float(np.linalg.norm(placed - [100.0, 0.0])) < 4.0
    finally:
        p.h.close()
    with pytest.raises(DSRError, match="fingertip_ema"):
        SimulationHandler(p.g, fingertip_ema=0.0)


def _put_down_after_strays(seed: int) -> float | None:
    """A pinch of a cube at rest (8 mm of noise per fingertip, the detector's EMA), four
    readings of one fingertip 16 mm off along the pinch, the fingers opening around it and
    rising: how far from where it rested the cube is put down (None: no grasp)."""
    p = _Pinch(8.0, seed, stated_sigma=ema_noise(8.0, 0.6))
    try:
        for gap in (60, 45, 30, 30, 30, 30, 30):
            p.read(gap)
        if not p.held():
            return None
        for _ in range(20):
            p.read(30)
        for _ in range(4):
            p.read(30, stray=-16.0)
        for gap in (30, 32, 37, 45, 52, 58, 60):
            p.read(gap)
        for k in range(1, 11):
            p.read(60, up=10.0 * k)
        assert not p.held()
        return float(np.linalg.norm(p.placed() - [100.0, 0.0]))
    finally:
        p.h.close()


def test_a_cube_is_put_down_where_it_rested_not_where_a_run_of_strays_pulled_it() -> None:
    """Four stray readings in a row along one axis are noise, not a move: the cube is put
    down where its readings rested, within 3.5 mm in every one of 30 trials (about 1 mm of
    the mean's own noise per axis; 100 trials: max 3.0 mm, where the track's resting model
    put 7 of 100 over 3.5 mm, up to 4.5)."""
    errors = [e for e in map(_put_down_after_strays, range(30)) if e is not None]
    assert len(errors) >= 28
    assert max(errors) < 3.5, sorted(errors)[-3:]


def test_the_hand_nodes_stated_noise_is_used_and_a_bad_one_ignored() -> None:
    """A hand node that states its fingertips' noise and EMA (the hand detector's) sets the
    filters; a value out of range (another process wrote it) is ignored, with a warning."""
    g = Graph(1, "w")
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g, fingertip_sigma_mm=5.0, fingertip_ema=0.6)
    try:
        hand = g.insert_node("hand", "right_hand")
        assert h._tip_noise(hand) == (5.0, 0.6)
        g.update_node(hand, {"noise_sigma_mm": 3.0, "smoothing_ema": 0.5})
        assert h._tip_noise(hand) == (3.0, 0.5)
        g.update_node(hand, {"noise_sigma_mm": -1.0, "smoothing_ema": 1.5})
        assert h._tip_noise(hand) == (5.0, 0.6)
        assert {k for n, k in h.warnings if n == hand} == {"noise", "ema"}
    finally:
        h.close()


def test_a_single_touch_is_no_grasp(scene: tuple[Graph, SimulationHandler]) -> None:
    g, h = scene
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
    hand = g.insert_node("hand", "right_hand")
    g.rt.insert_or_assign("root", hand, [100, 0, 20], [0, 0, 0])
    for name, x in (("thumb_tip", -30), ("index_tip", 80)):
        tip = g.insert_node("fingertip", name)
        g.rt.insert_or_assign(hand, tip, [x, 0, 0], [0, 0, 0])
    for _ in range(5):
        h.tick()
    assert g.find_edge(hand, cube, "grasping") is None


@pytest.mark.parametrize(("window", "grasped"), [(1, False), (3, True)])
def test_a_pinch_is_every_fingertip_touching_within_the_onset_window(
    window: int, grasped: bool
) -> None:
    """Noisy fingertips flicker: thumb and index touching on alternate ticks is a pinch when
    the window spans them, never with a window of one tick; one finger alone never is."""
    g = Graph(1, "w")
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g, onset_window=window)
    try:
        cube = g.insert_node("cube", "cube_0")
        g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
        hand = g.insert_node("hand", "right_hand")
        g.rt.insert_or_assign("root", hand, [100, 0, 20], [0, 0, 0])
        thumb = g.insert_node("fingertip", "thumb_tip")
        index = g.insert_node("fingertip", "index_tip")
        for k in range(6):
            near, far = (thumb, index) if k % 2 else (index, thumb)
            sign = -1 if near == thumb else 1
            g.rt.insert_or_assign(hand, near, [sign * 30, 0, 0], [0, 0, 0])
            g.rt.insert_or_assign(hand, far, [-sign * 60, 0, 0], [0, 0, 0])
            h.tick()
        assert (g.find_edge(hand, cube, "grasping") is not None) == grasped
    finally:
        h.close()
    with pytest.raises(DSRError, match="onset_window"):
        SimulationHandler(g, onset_window=0)


def _slide(
    g: Graph, h: SimulationHandler, node: str, x0: float, x1: float, z: float, speed: float
) -> None:
    """A hand slides a box along x at ``speed`` mm/s (its perceived pose, tick by tick)."""
    steps = max(1, round(abs(x1 - x0) / (speed * h.tick_s)))
    for k in range(1, steps + 1):
        g.rt.insert_or_assign("root", node, [x0 + (x1 - x0) * k / steps, 0, z], [0, 0, 0])
        h.tick()


def test_a_hidden_cube_stays_in_the_simulation_and_moves_with_its_box(
    scene: tuple[Graph, SimulationHandler],
) -> None:
    g, h = scene
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [300, 0, 20], [0, 0, 0])
    box = g.insert_node("box", "box_a")
    g.rt.insert_or_assign("root", box, [300, 0, 72], [0, 0, 0])  # 145 mm box over the cube
    for _ in range(10):
        h.tick()
    g.delete_edge(g.rt.parent_of(cube) or 0, cube, "RT")  # perception lost the cube
    h.tick()
    assert cube in h.bodies  # object permanence: the node stands, so does its body
    _slide(g, h, "box_a", 300, 500, 72, 150.0)  # slide 20 cm at 0.15 m/s
    for _ in range(10):
        h.tick()
    pose = h.body_pose(cube)
    assert abs(pose[0, 3] - 500) < 70 and abs(pose[2, 3] - 20) < 2  # still inside the box
    assert g.get_edge("root", cube, "virtual_RT")["rt_translation"][0] > 400


def test_a_box_pushed_over_the_edge_drops_the_hidden_cube(
    scene: tuple[Graph, SimulationHandler],
) -> None:
    g, h = scene
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [550, 0, 20], [0, 0, 0])
    box = g.insert_node("box", "box_a")
    g.rt.insert_or_assign("root", box, [550, 0, 72], [0, 0, 0])
    for _ in range(10):
        h.tick()
    g.delete_edge(g.rt.parent_of(cube) or 0, cube, "RT")
    _slide(g, h, "box_a", 550, 850, 72, 150.0)  # the table edge is at x = 700 mm
    for _ in range(10):  # the box stays held in the air; the cube has nothing below it
        h.tick()
    assert g.get_edge("root", cube, "virtual_RT")["rt_translation"][2] < -50
    assert h.body_pose(box)[2, 3] > 60  # held by the hand: no gravity on the box


def test_a_held_body_moves_smoothly_towards_each_new_target_and_never_sleeps(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A hand moves continuously: the held target sweeps over the tick's sub-steps instead of
    jumping once per tick, and a held body at rest still follows a new target."""
    from sim.bullet import BulletWorld
    from sim.models import load_models

    w = BulletWorld()
    try:
        box = load_models()["cup"]
        start = make_rt([0.0, 0.0, 200.0], [0, 0, 0])
        body = w.add(box, start)
        con = w.hold(body, start)
        w.advance(3.0)  # long enough for a free body to fall asleep
        target = make_rt([15.0, 0.0, 200.0], [0, 0, 0])  # 15 mm in one 50 ms tick
        w.move_held(con, target)
        xs: list[float] = []
        step = w.p.stepSimulation

        def recording_step(**kw: int) -> None:
            step(**kw)
            xs.append(float(w.pose(body)[0, 3]))

        monkeypatch.setattr(w.p, "stepSimulation", recording_step)
        w.advance(0.05)  # one tick: 12 sub-steps
        monkeypatch.undo()
        assert len(xs) == 12
        steps = np.diff([0.0, *xs])
        assert float(steps.max()) < 2.0  # no jump: about 1.25 mm per sub-step
        assert xs[-1] > 8.0  # it woke up and follows (a constraint lags a little)
        w.advance(0.05)
        assert float(w.pose(body)[0, 3]) == pytest.approx(15.0, abs=1.0)
    finally:
        w.close()


@pytest.mark.parametrize("sigma", [0.0, 1.0, 2.0, 5.0])
def test_a_cube_seen_again_is_fused_by_the_stated_noise_and_a_real_move_is_followed(
    sigma: float,
) -> None:
    """A reading 4 mm off moves the belief by the Kalman gain of the stated noise (none for
    exact readings, less the noisier they are); a 60 mm jump is a real move, taken whole."""
    g = Graph(1, "w")
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g, perception_sigma_mm=sigma)
    try:
        cube = g.insert_node("cube", "cube_0")
        g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
        for _ in range(10):
            h.tick()
        g.rt.insert_or_assign("root", cube, [104, 0, 20], [0, 0, 0])
        expected = 100 + 4 * Fusion(sigma).gain(4.0, h.time)
        h.tick()
        assert _virtual_x(g, "cube_0") == pytest.approx(expected, abs=0.3)
        if sigma == 0:
            assert expected == 104
        else:
            assert 100 < expected < 104
        g.rt.insert_or_assign("root", cube, [160, 0, 20], [0, 0, 0])  # 60 mm: it moved
        h.tick()
        assert _virtual_x(g, "cube_0") == pytest.approx(160, abs=0.3)
    finally:
        h.close()
    with pytest.raises(DSRError, match="perception_sigma_mm"):
        SimulationHandler(g, perception_sigma_mm=-1.0)


def test_noise_never_fuses_a_cube_into_a_wall() -> None:
    """A cube against a box's wall, seen with noise on the wall's side: the fused pose would
    overlap the wall, so the belief stays where physics has it."""
    g = Graph(1, "w")
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g, perception_sigma_mm=5.0)
    try:
        box = g.insert_node("cup", "cup_0")  # walls 5 mm, 70 mm wide: inner half 30 mm
        g.rt.insert_or_assign("root", box, [100, 0, 31], [0, 0, 0])
        cube = g.insert_node("cube", "cube_0")
        g.rt.insert_or_assign("root", cube, [109, 0, 20], [0, 0, 0])  # 1 mm from the wall
        for _ in range(10):
            h.tick()
        x0 = _virtual_x(g, "cube_0")
        g.rt.insert_or_assign("root", cube, [118, 0, 20], [0, 0, 0])  # deep in the wall
        h.tick()
        assert _virtual_x(g, "cube_0") == pytest.approx(x0, abs=0.5)
        assert h.world.min_distance_mm(h.bodies[cube].body, h.bodies[box].body, 5.0) > -1.0
    finally:
        h.close()


def _virtual_x(g: Graph, name: str) -> float:
    return float(g.get_edge("root", name, VIRTUAL_RT)["rt_translation"][0])


def test_a_tower_seen_interpenetrating_is_stacked_not_thrown_apart() -> None:
    """A tower as E1 perceived it (seed 1000, two cubes): the lower cube seen hovering 30 mm
    and tilted 14 deg, the upper one 6 mm low - 36 mm deep in each other. The solver alone
    throws them apart sideways; the handler lifts the upper one to rest on the lower, and the
    tower settles standing."""
    g = Graph(1, "w")
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g)
    try:
        for name, xyz, rot in (
            ("cube_0", [100.0, 3.0, 49.9], [-0.085, -0.243, -1.101]),
            ("cube_1", [103.3, 2.8, 53.9], [-0.023, -0.062, -1.067]),
        ):
            g.rt.insert_or_assign("root", g.insert_node("cube", name), xyz, rot)
        for _ in range(40):
            h.tick()
        lower = g.get_edge("root", "cube_0", VIRTUAL_RT)["rt_translation"]
        upper = g.get_edge("root", "cube_1", VIRTUAL_RT)["rt_translation"]
        assert lower[2] == pytest.approx(20, abs=1) and upper[2] == pytest.approx(60, abs=1)
        assert abs(upper[0] - lower[0]) < 5 and abs(upper[1] - lower[1]) < 5
    finally:
        h.close()


@pytest.mark.parametrize(
    ("thumb_x", "index_x", "grasped"),
    [
        (-25.0, 37.0, True),  # the index reads 2 mm off the face, the thumb 10 mm inside
        (-25.0, 50.0, False),  # the index 15 mm off: the pair spans more than the cube
        (-25.0, -40.0, False),  # both on one side: pressing, not squeezing
    ],
)
def test_two_fingertips_squeezing_a_cube_between_them_grasp_it(
    thumb_x: float, index_x: float, grasped: bool
) -> None:
    """A pinch's evidence is the pair's: with noisy fingertips (5 mm), a tip that reads a
    little off the face while the other reads as far inside squeezes the cube (the sum of
    their signed distances <= 0, on two readings in a row), though that tip never reads in
    contact."""
    g = Graph(1)
    load_world(g, packaged_worlds()["kinova_table"])
    h = SimulationHandler(g, fingertip_sigma_mm=5.0)
    cube = g.insert_node("cube", "cube_0")
    g.rt.insert_or_assign("root", cube, [100, 0, 20], [0, 0, 0])
    hand = g.insert_node("hand", "right_hand")
    g.rt.insert_or_assign("root", hand, [100, 0, 20], [0, 0, 0])
    thumb, index = g.insert_node("fingertip", "thumb_tip"), g.insert_node("fingertip", "index_tip")
    g.rt.insert_or_assign(hand, thumb, [thumb_x, 0, 0], [0, 0, 0])
    g.rt.insert_or_assign(hand, index, [index_x, 0, 0], [0, 0, 0])
    try:
        h.tick()
        assert g.find_edge(hand, cube, "grasping") is None  # (one reading is not enough)
        for _ in range(3):
            h.tick()
        assert (g.find_edge(hand, cube, "grasping") is not None) == grasped
    finally:
        h.close()


def test_the_moved_test_and_bullets_pose_reading_agree_with_scipy_rotations() -> None:
    """``_changed`` (compared as cosines) and ``matrix_from_bullet`` (Bullet's conversion)
    give what the rotation angle and scipy's quaternion conversion give."""
    rng = np.random.default_rng(11)
    for _ in range(2000):
        a, b = np.eye(4), np.eye(4)
        q = Rotation.random(random_state=int(rng.integers(1 << 31)))
        a[:3, :3] = q.as_matrix()
        turn = Rotation.from_rotvec(rng.normal(size=3) * rng.choice([1e-4, 1e-3, 3e-3, 0.1]))
        b[:3, :3] = (turn * q).as_matrix()
        b[:3, 3] = rng.normal(size=3) * rng.choice([0.1, 0.5, 1.0])
        angle = turn.magnitude()
        for mm, rad in ((0.5, 0.002), (float("inf"), np.radians(5.0)), (0.05, 0.0005)):
            moved = float(np.linalg.norm(b[:3, 3])) > mm or angle > rad
            if abs(angle - rad) > 1e-9:  # (at the boundary either answer is right)
                assert _changed(a, b, mm, rad) == moved
        m = matrix_from_bullet([0.1, -0.2, 0.3], q.as_quat().tolist())
        assert np.allclose(m[:3, :3], q.as_matrix(), atol=1e-9)
        assert np.allclose(m[:3, 3], [100.0, -200.0, 300.0])
