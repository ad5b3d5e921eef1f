"""The handler's filters: gains that follow the stated noise (sim/tracking.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.tracking import ContactTest, Fusion, Rest, Track


@given(st.floats(0.5, 12.0), st.floats(0.5, 12.0))
def test_a_noisier_reading_moves_the_belief_less(a: float, b: float) -> None:
    lo, hi = sorted((a, b))
    assert Fusion(hi).gain(3.0, 0.05) <= Fusion(lo).gain(3.0, 0.05)


def test_exact_readings_and_real_moves_are_taken_whole() -> None:
    assert Fusion(0.0).gain(0.4, 0.05) == 1.0
    f = Fusion(2.0)
    assert f.gain(4.0 * math.sqrt(2 * 4.0) + 1.0, 0.0) == 1.0  # past the gate
    assert f.var == 4.0  # and the belief starts again from that reading


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 12.0), st.integers(0, 2**32 - 1))
def test_a_resting_object_seen_again_and_again_is_averaged(sigma: float, seed: int) -> None:
    """Readings of a still object every tick: the belief's error ends under one reading's
    noise (the gain falls as readings accumulate), whatever the noise. How far under depends
    on the noise against physics' drift (2 mm/s): the filter's steady state is 0.76 of a
    reading's noise at 0.5 mm, 0.19 at 12 mm. Over 2,000 seeds each of 0.5-12 mm the error
    of the last 100 ticks reached at most 0.83 of a reading's noise (at 0.5 mm)."""
    rng = np.random.default_rng(seed)
    f, belief, errs = Fusion(sigma), rng.normal(0, sigma), []
    for _ in range(200):
        z = rng.normal(0, sigma)
        belief += f.gain(abs(z - belief), 0.05) * (z - belief)
        errs.append(abs(belief))
    assert float(np.sqrt(np.mean(np.square(errs[100:])))) < 0.9 * sigma


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 12.0), st.integers(0, 2**32 - 1))
def test_a_track_of_a_resting_mover_averages_its_readings(sigma: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = Track(np.zeros(3), sigma, 3000.0)
    errs, rest = [], []
    for _ in range(80):
        t.predict(0.05)
        t.update(rng.normal(0, sigma, 3))
        errs.append(t.position)
        rest.append(t.resting)
    # (one reading's error is sigma; the median trial's ends near 0.25 sigma)
    assert float(np.sqrt(np.mean(np.square(errs[40:])))) < 0.6 * sigma
    assert float(np.mean(rest[40:])) > 0.5


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 12.0), st.floats(100.0, 300.0), st.integers(0, 2**32 - 1))
def test_a_track_of_a_steady_motion_keeps_up(sigma: float, speed: float, seed: int) -> None:
    """Moving at a steady speed: never much worse than one reading; and when each step is
    clearly more than the noise, no lag behind the readings and it knows the mover moves
    (a motion slower than the noise looks like rest, and is averaged as one)."""
    rng = np.random.default_rng(seed)
    t = Track(np.zeros(3), sigma, 3000.0)
    errs, rest = [], []
    for k in range(1, 80):
        t.predict(0.05)
        truth = np.array([speed * 0.05 * k, 0.0, 0.0])
        t.update(truth + rng.normal(0, sigma, 3))
        errs.append(t.position - truth)
        rest.append(t.resting[0])  # (along the motion; it rests across it)
    e = np.array(errs[40:])
    assert float(np.sqrt(np.mean(np.square(e)))) < 1.25 * sigma
    if speed * 0.05 >= 4 * sigma:
        assert abs(float(e[:, 0].mean())) < 0.6 * sigma
        assert float(np.mean(rest[40:])) < 0.5


def test_a_track_of_exact_readings_is_exact() -> None:
    t = Track(np.zeros(3), 0.0, 3000.0)
    for k in range(1, 10):
        t.predict(0.05)
        t.update(np.array([k * 3.0, -k, 2.0]))
        assert t.position == pytest.approx([k * 3.0, -k, 2.0])


@pytest.mark.parametrize("sigma", [0.0, 2.0, 5.2, 7.8])
def test_contact_flips_on_evidence_and_holds_through_flicker(sigma: float) -> None:
    c = ContactTest(sigma)
    assert not c.read(None) and not c.read(sigma * 0.3 + 0.1) and not c.touching
    assert c.read(-1.0) and c.touching  # an overlapping reading: contact
    if sigma:
        c.read(sigma * 0.5)  # one reading just outside: still held (hysteresis)
        assert not c.now and c.touching
    for _ in range(3):
        c.read(3 * sigma + 5)  # clearly apart: let go within a few readings
    assert not c.touching
    c.engage()
    assert c.touching
    with pytest.raises(ValueError, match="sigma_mm"):
        ContactTest(-1.0)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.5, 12.0), st.integers(0, 2**32 - 1))
def test_a_rest_is_the_mean_of_its_readings(sigma: float, seed: int) -> None:
    """Readings of a mover at rest (two axes, together): the rest is the mean of them all."""
    rng = np.random.default_rng(seed)
    r = Rest(np.zeros(2), sigma)
    zs = rng.normal(0, sigma, (60, 2))
    for z in zs:
        r.update(z)
    assert r.since(1) is not None
    assert np.allclose(r.position, zs.mean(axis=0))


def test_strays_along_one_axis_are_noise_where_a_test_of_each_axis_sees_a_move() -> None:
    """A rest of 30 readings, then five in a row 2 deviations off along one axis (noise, as
    a fingertip's readings come now and then), then five more at rest: taken together the
    axes keep the strays in the rest's mean (1.4 % of 500 seeds saw a move); one test per axis
    takes them for a move 15 % of the time."""
    sigma = 5.66
    joint_moves = axis_moves = 0
    for seed in range(500):
        rng = np.random.default_rng(seed)
        joint, axes = Rest(np.zeros(2), sigma), [Rest(np.zeros(1), sigma) for _ in range(2)]
        zs = [rng.normal(0, sigma, 2) for _ in range(30)]
        zs += [np.array([2.0 * sigma, 0.0]) + rng.normal(0, sigma, 2) for _ in range(5)]
        zs += [rng.normal(0, sigma, 2) for _ in range(5)]
        for z in zs:
            joint.update(z)
            for k, a in enumerate(axes):
                a.update(z[k : k + 1])
        joint_moves += joint.since(1) is None
        axis_moves += any(a.since(1) is None for a in axes)
    assert joint_moves <= 15 and axis_moves >= 50, (joint_moves, axis_moves)


@pytest.mark.parametrize("seed", range(10))
def test_a_move_is_taken_at_once(seed: int) -> None:
    """A move of 60 mm (ten deviations) is taken at its first or second reading, and the
    rest before it is not the rest after."""
    sigma = 5.66
    rng = np.random.default_rng(seed)
    r = Rest(np.zeros(2), sigma)
    for _ in range(30):
        r.update(rng.normal(0, sigma, 2))
    before = r.count
    for _ in range(2):
        r.update(np.array([60.0, 0.0]) + rng.normal(0, sigma, 2))
    assert r.since(before) is None
    assert float(np.linalg.norm(r.position - [60.0, 0.0])) < 3 * sigma


def test_a_rest_of_exact_readings_is_the_last_one() -> None:
    r = Rest(np.zeros(2), 0.0)
    assert np.array_equal(r.position, [0.0, 0.0])
    for k in range(1, 5):
        r.update(np.array([k, -k], float))
        assert np.array_equal(r.position, [k, -k])
    with pytest.raises(ValueError, match="sigma_mm"):
        Rest(np.zeros(2), -1.0)
