"""E2 (self-calibration): the CI-sized subset passes the protocol's thresholds on fixed seeds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cv2")

from agents.experiments.calibration import (
    X_TRUE,
    CalibrationParams,
    cost,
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
