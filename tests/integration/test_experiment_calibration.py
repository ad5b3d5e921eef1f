"""E2 (self-calibration): the CI-sized subset passes the protocol's thresholds on fixed seeds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cv2")

from agents.experiments.calibration import (
    C0,
    X_TRUE,
    CalibrationParams,
    cost,
    fit,
    run_trial,
    summarize,
)

ROOT = Path(__file__).resolve().parents[2]


def test_four_views_recover_the_hand_eye_transform_from_rendered_images() -> None:
    trials = [
        run_trial(seed, CalibrationParams(views="four", heldout_layouts=1)) for seed in range(10)
    ]
    s = summarize(trials)
    assert all(s["pass"].values()), {k: v for k, v in s.items() if k != "pass"}
    assert trials[0].corruption == pytest.approx([22.9, 72.57, -145.05, -0.053, -0.006, 0.0])
    assert all(t.observations == 16 for t in trials)  # 4 cubes seen from 4 views
    # the optimiser really worked: it started far away
    assert s["cost_start_median"] > 12 and s["error_median_mm"] < 5.0


def test_the_top_view_alone_is_ill_conditioned_and_says_so() -> None:
    trials = [
        run_trial(seed, CalibrationParams(views="top", heldout_layouts=0)) for seed in range(1, 4)
    ]
    for t in trials:
        # the cost ends at or below its value at the true X while the camera is still off
        assert t.cost_end <= t.cost_true * 1.5
        assert t.curve[-1] == pytest.approx(t.cost_end) and t.curve == sorted(t.curve, reverse=True)
    assert "median <= 5 mm and 0.5 deg" not in summarize(trials)["pass"]  # reported, not gated


def test_a_cube_moved_behind_the_beliefs_back_is_a_surprise_not_a_recalibration() -> None:
    trials = [
        run_trial(seed, CalibrationParams(control="unsystematic", heldout_layouts=0))
        for seed in range(3)
    ]
    s = summarize(trials)
    assert all(s["pass"].values()), s
    assert not any(t.triggered for t in trials)


@pytest.mark.parametrize("views", ["top", "four"])
def test_a_wrong_recalibration_is_refused_and_the_graph_keeps_its_transform(views: str) -> None:
    """With 2 cubes, one moved 30 mm starts a recalibration (the cost passes the trigger) and
    the fit lowers the cost by moving the camera; the leave-one-out check refuses it."""
    for seed in range(1000, 1003):
        t = run_trial(
            seed,
            CalibrationParams(n_cubes=2, control="unsystematic", views=views, heldout_layouts=0),
        )
        assert t.triggered and t.cost_end < t.cost_start  # the paper's rule alone would accept
        assert t.check is not None and not t.check["passed"] and t.check["by"] == "cube"
        assert t.check["after_mm"] > t.check["before_mm"]
        assert not t.accepted and t.graph_x == pytest.approx(X_TRUE.tolist(), abs=1e-3)
        assert "cube_0" in t.surprises


def test_an_accepted_recalibration_is_written_to_the_graph() -> None:
    t = run_trial(1, CalibrationParams(heldout_layouts=0))  # C1: a bump
    assert t.triggered and t.accepted and t.check is not None and t.check["passed"]
    assert t.check["by"] == "cube" and t.check["folds"] == 4
    assert t.graph_x == pytest.approx(t.recovered, abs=1e-3)
    # one cube from one view: nothing to leave out, so nothing unchecked is written
    one = run_trial(1, CalibrationParams(n_cubes=1, views="top", heldout_layouts=0))
    assert one.triggered and one.check is not None and one.check["by"] == "none"
    assert not one.accepted and one.graph_x == pytest.approx(one.corruption, abs=1e-3)


def test_powell_returns_the_best_point_it_evaluated() -> None:
    import numpy as np

    from dsr.rtmath import make_rt

    rng = np.random.default_rng(7)
    tools = np.array([make_rt([300, 0, 500], [0, 3.14159, 0])] * 6)
    obs = np.array(
        [make_rt([*rng.uniform(-80, 80, 2), 600], [0, 0, rng.uniform(-1, 1)]) for _ in range(6)]
    )
    belief = tools @ make_rt(X_TRUE[:3], X_TRUE[3:]) @ obs
    for search in ("euler", "pivot"):
        for maxfev in (25, 60, 140):  # stopped by the budget, mid line search
            f = fit(C0, tools, obs, belief, False, maxfev, search)
            assert f.cost == pytest.approx(min(f.curve))
            assert cost(f.x, tools, obs, belief, False) == pytest.approx(f.cost, rel=1e-9)
    with pytest.raises(ValueError, match="search"):
        fit(C0, tools, obs, belief, False, 100, "newton")


def test_the_belief_is_built_from_the_camera_that_looked() -> None:
    """At another camera height the settled belief still matches the true X: the cubes hang
    from the graph's camera where the arm held it, not from the world file's pose."""
    for height in (500.0, 800.0):
        t = run_trial(1, CalibrationParams(camera_height=height, heldout_layouts=0))
        assert t.cost_true < 5.0 and not t.false_trigger, (height, t.cost_true)
        assert t.error_mm < 10.0


def test_a_coordinated_scene_change_recalibrates_wrongly_as_expected() -> None:
    t = run_trial(0, CalibrationParams(control="coordinated", heldout_layouts=0))
    assert t.triggered and t.accepted  # indistinguishable from a camera change
    assert t.error_mm > 20.0


def test_the_cost_is_zero_at_a_perfect_match_and_parameters_are_checked() -> None:
    import numpy as np

    from dsr.rtmath import make_rt

    tools = np.array([make_rt([300, 0, 500], [0, 3.14159, 0])] * 2)
    obs = np.array([make_rt([10, 5, 600], [0, 0, 0.3]), make_rt([-20, 5, 610], [0, 0, 1])])
    belief = tools @ make_rt(X_TRUE[:3], X_TRUE[3:]) @ obs
    assert cost(X_TRUE, tools, obs, belief, False) == pytest.approx(0.0, abs=1e-9)
    shifted = X_TRUE + [5, 0, 0, 0, 0, 0]
    assert cost(shifted, tools, obs, belief, True) == pytest.approx(5.0, abs=1e-6)
    with pytest.raises(ValueError, match="views"):
        CalibrationParams(views="side")
    with pytest.raises(ValueError, match="n_cubes"):
        CalibrationParams(n_cubes=0)
    with pytest.raises(ValueError, match="coordinated"):
        CalibrationParams(n_cubes=1, control="unsystematic")
    with pytest.raises(ValueError, match="camera_height"):
        CalibrationParams(camera_height=1000)


def test_the_command_writes_jsonl_summary_and_plots(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "calibration",
            "--trials",
            "2",
            "--noise",
            "parametric",
            "--cost",
            "both",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode in (0, 1), res.stderr
    assert "top/translation" in res.stdout and "four/paper" in res.stdout
    rows = (tmp_path / "four_paper.jsonl").read_text().splitlines()
    assert len(rows) == 2 and len(json.loads(rows[0])["curve"]) > 10
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["cells"]) == {
        "top/paper",
        "top/translation",
        "four/paper",
        "four/translation",
    }
    for png in ("calibration_cost.png", "calibration_recovered.png"):
        assert (tmp_path / png).stat().st_size > 1000
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "calibration",
            "--n-cubes",
            "0",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert bad.returncode != 0 and "n_cubes" in bad.stderr
