"""The ideal observer's bound for protocol G (benchmarks/bench_grasp_bound.py) is what a
likelihood-ratio test on simulated fingertip readings achieves: the EMA and the dropped
frames of the real pipeline taken into account, not assumed away."""

from __future__ import annotations

import numpy as np

from agents.experiments.grasp import trajectory
from agents.experiments.params import GraspParams
from benchmarks.bench_grasp_bound import d_prime, needed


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
