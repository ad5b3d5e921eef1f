"""E1 (physics-corrected perception): the CI-sized subset passes the protocol's thresholds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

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
    with pytest.raises(ValueError, match="n_cubes"):
        PerceptionParams(n_cubes=7)
    with pytest.raises(ValueError, match="camera_height"):
        PerceptionParams(camera_height=950)
    with pytest.raises(ValueError, match="pair"):
        run_trial("tower", 0, PerceptionParams(n_cubes=1, noise="parametric"))


@pytest.mark.parametrize(
    ("name", "value"),
    [("pos_sigma", 0.3), ("tilt_sigma_deg", 0.3), ("yaw_sigma_deg", 0.3), ("outlier_rate", 1.0)],
)
def test_noise_model_b_options_are_refused_with_the_image_pipeline(name: str, value: float) -> None:
    """They are noise model (b)'s: accepted with the image pipeline they would do nothing."""
    given: dict[str, Any] = {name: value}
    with pytest.raises(ValueError, match=f"{name}: noise model \\(b\\)'s"):
        PerceptionParams(**given)
    a = run_trial("spread", 1, PerceptionParams(noise="parametric"))
    b = run_trial("spread", 1, PerceptionParams(noise="parametric", **given))
    assert a.poses["perceived"] != b.poses["perceived"]  # and with (b) they act


def test_the_number_of_cubes_and_the_camera_height_act() -> None:
    p = PerceptionParams(noise="parametric", n_cubes=6)
    for scene in SCENES:
        t = run_trial(scene, 2, p)
        assert len(t.cubes) == 6 and len(t.poses["truth"]) == 6
        s = summarize([t])
        assert all(s["pass"].values()), (scene, s)
    seen = {}
    for height in (500.0, 800.0):  # the image pipeline, looking from there
        t = run_trial("spread", 4, PerceptionParams(camera_height=height))
        s = summarize([t])
        assert s["missed"] == 0 and all(s["pass"].values()), s
        seen[height] = t.poses["perceived"]
    assert seen[500.0] != seen[800.0]


def test_a_cube_perceived_hovering_high_falls_and_is_no_explosion() -> None:
    """Explosions are measured against the settled truth: a cube seen 45 mm up drops 45 mm."""
    p = PerceptionParams(noise="parametric", hover_min=45.0, hover_max=45.0)
    t = run_trial("spread", 5, p)
    assert not t.exploded and all(c.before["dz_mm"] > 40 for c in t.cubes)
    assert all(c.after["dz_mm"] <= 1.0 for c in t.cubes)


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
