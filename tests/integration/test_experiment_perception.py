"""E1 (physics-corrected perception): the CI-sized subset passes the protocol's thresholds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.experiments.perception import SCENES, PerceptionParams, run_trial, summarize

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("scene", SCENES)
def test_ci_subset_on_rendered_images_passes_the_thresholds(scene: str) -> None:
    trials = [run_trial(scene, seed) for seed in range(10)]
    s = summarize(trials)
    assert all(s["pass"].values()), {k: v for k, v in s.items() if k != "pass"}
    assert s["missed"] == 0 and s["cubes"] == 40  # the estimator saw every cube
    # the systematic failure (the hover) was really there before settling
    assert s["dz_before_median_mm"] > 5


@pytest.mark.parametrize("scene", SCENES)
def test_ci_subset_with_parametric_noise_passes_the_thresholds(scene: str) -> None:
    p = PerceptionParams(noise="parametric")
    s = summarize([run_trial(scene, seed, p) for seed in range(10)])
    assert all(s["pass"].values()), {k: v for k, v in s.items() if k != "pass"}
    assert s["dz_before_median_mm"] > 5 and s["tilt_before_median_deg"] > 1


def test_trials_are_reproducible_from_their_seed() -> None:
    a, b = run_trial("tower", 3), run_trial("tower", 3)
    assert a.to_json() == b.to_json()


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="hover"):
        PerceptionParams(hover_min=10, hover_max=5)
    with pytest.raises(ValueError, match="noise"):
        PerceptionParams(noise="psychic")
    with pytest.raises(ValueError, match="unknown scene"):
        run_trial("pyramid", 0)


def test_the_command_writes_jsonl_summary_and_plots(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "perception",
            "--seeds",
            "2",
            "--out",
            str(tmp_path),
            "--hover-max",
            "20",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    lines = (tmp_path / "touching.jsonl").read_text().splitlines()
    assert len(lines) == 2
    trial = json.loads(lines[0])
    assert trial["params"]["hover_max"] == 20 and trial["versions"]["pybullet"]
    assert len(trial["cubes"]) == 4 and "dz_mm" in trial["cubes"][0]["after"]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["cells"]) == set(SCENES)
    assert (tmp_path / "perception_errors.png").stat().st_size > 1000
    assert (tmp_path / "perception_scenes.png").stat().st_size > 1000
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "perception",
            "--seeds",
            "1",
            "--hover-min",
            "40",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )
    assert bad.returncode != 0 and "hover" in bad.stderr
