"""G (grasp detection by fingertip spheres): the CI subset passes the protocol's thresholds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.experiments.grasp import GraspParams, run_trial, summarize

ROOT = Path(__file__).resolve().parents[2]


def test_ci_subset_passes_the_thresholds_at_8mm_noise() -> None:
    p = GraspParams(sigma=8.0, radius=15.0, miss=25.0)
    trials = (
        [run_trial("grasp", s, p) for s in range(20)]
        + [run_trial("near_miss", s, p) for s in range(20)]
        + [run_trial("touch_and_go", s, p) for s in range(5)]
    )
    s = summarize(trials, p)
    assert all(s["pass"].values()), s
    assert s["losses"] == 0 and s["false_grasps"] == 0.0


def test_the_placed_cube_is_gated_in_every_trial_not_on_the_median() -> None:
    p = GraspParams()
    trials = [run_trial("grasp", s, p) for s in range(3)]
    assert summarize(trials, p)["pass"]["placed within 5 mm (every trial)"]
    trials[0].placed_error_mm = 5.5  # one trial off: the median is still fine
    s = summarize(trials, p)
    assert s["placed_error_median_mm"] <= 5 and s["placed_over_5mm"] == 1
    assert not s["pass"]["placed within 5 mm (every trial)"]


def test_a_near_miss_closer_than_the_sphere_is_a_grasp() -> None:
    p = GraspParams(miss=5.0, sigma=0.0)  # pads 5 mm off the faces: 15 mm spheres touch
    assert run_trial("near_miss", 0, p).grasped_ever


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="radius > 0"):
        GraspParams(radius=0)
    with pytest.raises(ValueError, match="unknown trajectory"):
        run_trial("juggle", 0)


def test_the_command_writes_results(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "grasp",
            "--trials",
            "2",
            "--out",
            str(tmp_path),
            "--radius",
            "16",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode in (0, 1), res.stderr  # 1: a threshold failed on 2 trials
    first = json.loads((tmp_path / "grasp.jsonl").read_text().splitlines()[0])
    assert first["params"]["radius"] == 16 and first["kind"] == "grasp"
    assert (tmp_path / "grasp.png").stat().st_size > 1000
    assert "false_grasps" in json.loads((tmp_path / "summary.json").read_text())["summary"]
