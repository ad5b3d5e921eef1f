"""The ideal observer's bound for protocol G (benchmarks/bench_grasp_bound.py) is what a
likelihood-ratio test on simulated fingertip readings achieves: the EMA and the dropped
frames of the real pipeline taken into account, not assumed away."""

from __future__ import annotations

import numpy as np

from agents.experiments.grasp import scene, trajectory
from agents.experiments.params import GraspParams
from benchmarks.bench_grasp_bound import (
    contact_d_prime,
    d_prime,
    ideal_placement,
    needed,
    onset_llr,
    placement_over,
    placement_sigma,
)


def _readings(gaps: np.ndarray, p: GraspParams, rng: np.random.Generator) -> np.ndarray:
    """One tip's EMA-smoothed readings along the pinch axis, frames dropped (as grasp.py)."""
    out = np.empty_like(gaps)
    prev = None
    for t, g in enumerate(gaps):
        if prev is None or rng.random() >= p.dropout:
            obs = g + rng.normal(0, p.sigma)
            prev = obs if prev is None else p.ema * obs + (1 - p.ema) * prev
        out[t] = prev
    return out


def test_the_bound_is_the_likelihood_ratio_test_on_the_pipelines_readings() -> None:
    p = GraspParams(sigma=12.0, dropout=0.0)
    grasp, near = trajectory("grasp", p), trajectory("near_miss", p)
    last = next(i for i, s in enumerate(grasp) if s["hold"] > 0) + 4
    mu_g = np.array([s["gap"] for s in grasp[: last + 1]])
    mu_m = np.array([s["gap"] for s in near[: last + 1]])
    n = len(mu_g)
    # the readings are a linear map of the raw ones: their ratio test's d' is the raw one's
    a = np.zeros((n, n))
    for t in range(n):
        for k in range(t + 1):
            a[t, k] = (p.ema if k else 1.0) * (1 - p.ema) ** (t - k)
    cov = p.sigma**2 * a @ a.T
    w = np.linalg.solve(cov, a @ (mu_g - mu_m))
    rng = np.random.default_rng(3)
    stats = {
        name: np.array([sum(w @ _readings(mu, p, rng) for _ in range(2)) for _ in range(4000)])
        for name, mu in (("grasp", mu_g), ("near", mu_m))
    }
    pooled = np.sqrt((stats["grasp"].var() + stats["near"].var()) / 2)
    measured = (stats["grasp"].mean() - stats["near"].mean()) / pooled
    assert abs(measured - d_prime(12.0, 0.0, p.pad)) < 0.15 * d_prime(12.0, 0.0, p.pad)
    assert d_prime(12.0, 0.0, p.pad) < 5.2  # (sqrt(2 * 1744) / 12 = 4.92)


def test_what_the_two_goals_need_and_where_noise_leaves_no_margin() -> None:
    assert 4.7 < needed() < 4.8
    assert d_prime(8.0, 0.05, 10.0) > needed() + 2  # the protocol cell: ample room
    assert d_prime(16.0, 0.05, 10.0) < needed()  # beyond any detector
    assert d_prime(12.0, 0.15, 10.0) < needed() < d_prime(12.0, 0.05, 10.0) < needed() + 0.1


def test_a_contact_test_for_every_radius_from_12_to_18_mm_is_beyond_the_bound() -> None:
    """One rule on the sphere-to-cube distance for radii 12-18 mm must tell a pinch 2 mm into
    the cube (radius 12) from a near miss 7 mm outside it (radius 18): at 8 mm of noise no
    test can, while the 13.5-16.5 mm the sweep holds for is within reach."""
    assert contact_d_prime(8.0, 0.05, 10.0, (12.0, 18.0)) < needed()
    assert contact_d_prime(8.0, 0.05, 10.0, (13.5, 16.5)) > needed()
    # (one radius: the plain bound)
    assert contact_d_prime(8.0, 0.05, 10.0, (15.0, 15.0)) == d_prime(8.0, 0.05, 10.0)


def test_the_ideal_placement_is_the_mean_of_the_pipelines_readings_at_rest() -> None:
    """Simulated as grasp.py makes them (two tips, frames dropped, each tip's raw reading
    known up to its gap): the mean of the readings of the rest has the stated error, and
    its tail over 5 mm is the stated one."""
    sigma, dropout = 12.0, 0.15
    n, per_axis = placement_sigma(sigma, dropout)
    assert 15 <= n <= 30
    rng = np.random.default_rng(11)
    trials = 20000
    kept = rng.random((trials, 2 * n)) >= dropout  # (the tips' readings that came)
    noise = rng.normal(0.0, sigma, (trials, 2 * n, 2))
    mean = (noise * kept[..., None]).sum(axis=1) / np.maximum(kept.sum(axis=1), 1)[:, None]
    assert abs(float(mean.std()) / per_axis - 1) < 0.05
    over = float(np.mean(np.linalg.norm(mean, axis=1) > 5.0))
    assert abs(over / placement_over(sigma, dropout) - 1) < 0.15
    # at the protocol's noise even the ideal puts some trial of 200 over 5 mm now and then;
    # at 10 mm most runs of 200 have one
    assert 0.02 < 1 - (1 - placement_over(8.0, 0.05)) ** 200 < 0.2
    assert 1 - (1 - placement_over(10.0, 0.05)) ** 200 > 0.5


def test_the_ideal_observers_read_the_trials_own_readings() -> None:
    """A trial's scene is what the hand detector reports: each reading the EMA of the fresh
    noisy ones (dropped frames keep the last). With exact fingertips the ideal placement is
    exact and the onset test is sure either way; with noise it places within a few mm."""
    p = GraspParams(dropout=0.3)
    sc = scene("grasp", 4, p)
    prev = None
    for t in sc.ticks:
        for i, raw in enumerate(t["raw"]):
            if raw is not None and prev is not None:
                assert np.allclose(t["tips"][i], p.ema * raw + (1 - p.ema) * prev[i])
            elif prev is not None:
                assert np.array_equal(t["tips"][i], prev[i])
        prev = t["tips"]
    exact = GraspParams(sigma=1e-9)
    assert ideal_placement(4, exact) < 1e-6
    assert onset_llr("grasp", 4, GraspParams(sigma=1.0)) > 100
    assert onset_llr("near_miss", 4, GraspParams(sigma=1.0)) < -100
    assert ideal_placement(4, GraspParams()) < 5.0
