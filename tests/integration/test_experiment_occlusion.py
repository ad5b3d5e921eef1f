"""E3 (object permanence under occlusion): the CI subset passes the protocol's thresholds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.experiments.occlusion import OcclusionParams, run_trial, summarize

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("swaps", "speed", "box"),
    [(1, 150.0, "box"), (2, 150.0, "box"), (2, 300.0, "box"), (1, 300.0, "cup")],
)
def test_ci_subset_containment_fall_and_no_false_fall(swaps: int, speed: float, box: str) -> None:
    trials = [
        run_trial(s, OcclusionParams(swaps=swaps, speed=speed, box=box, noise="parametric"))
        for s in range(5)
    ]
    s = summarize(trials)
    assert all(s["pass"].values()), s
    assert s["falls_detected"] == 1.0 and s["fall_latency_ticks_max"] <= 3


@pytest.mark.parametrize("box", ["cup", "box"])
def test_the_hidden_cube_stays_in_its_box_at_the_protocols_5mm_noise(box: str) -> None:
    """The belief fuses the noisy views by their stated noise and never into a wall, so the
    tight cup keeps the hidden cube through two swaps and the push."""
    p = OcclusionParams(box=box, sigma=5.0, swaps=2, noise="parametric")
    s = summarize([run_trial(seed, p) for seed in range(100, 104)])
    assert all(s["pass"].values()), s
    assert s["identity"] == 1.0


def test_sigma_is_refused_with_the_image_pipeline() -> None:
    with pytest.raises(ValueError, match="sigma is the parametric noise"):
        OcclusionParams(sigma=5.0)
    assert OcclusionParams().noise_mm > 0 and OcclusionParams(noise="parametric").noise_mm == 2.0


def test_on_rendered_images_the_hidden_cube_falls_with_its_box() -> None:
    trial = run_trial(0, OcclusionParams(swaps=1, noise="image"))
    s = summarize([trial])
    assert all(s["pass"].values()), s
    assert trial.identity == [True] and trial.truth_fall_tick is not None
    assert abs((trial.belief_fall_tick or 0) - trial.truth_fall_tick) <= 3


def test_on_rendered_images_the_lifted_cup_shows_the_cube_where_predicted() -> None:
    trial = run_trial(1, OcclusionParams(box="cup", swaps=1, ending="lift", noise="image"))
    assert trial.identity == [True] and trial.reappear_error_mm is not None
    assert trial.reappear_error_mm <= 15.0 and not trial.false_fall
    assert not trial.surprise  # (the image noise raises no false surprise on a lift)


def test_the_tight_cup_lifted_shows_the_cube_where_the_belief_predicted_it() -> None:
    p = OcclusionParams(box="cup", swaps=2, ending="lift", noise="parametric")
    trials = [run_trial(s, p) for s in range(5)]
    s = summarize(trials)
    assert all(s["pass"].values()), s
    assert s["reappeared"] == "5/5" and s["reappear_error_median_mm"] <= 15.0
    assert s["falls_detected"] is None and s["false_falls"] == 0  # lifted: nothing falls
    with pytest.raises(ValueError, match="ending"):
        OcclusionParams(ending="drop")
    with pytest.raises(ValueError, match="noise"):
        OcclusionParams(noise="x-ray")


def test_the_secret_removal_raises_a_surprise_and_a_normal_trial_none() -> None:
    """The expectation is checked on every trial: lifting box A off a cube that is there
    raises nothing; off a cube secretly removed, a surprise. (On rendered images, the lifted
    cup's test above checks that no false surprise is raised; a rendered trial costs ~30 s.)"""
    ctl = OcclusionParams(swaps=1, remove_cube=True, ending="lift", noise="parametric")
    lifted = OcclusionParams(swaps=1, ending="lift", noise="parametric")
    trials = [run_trial(s, ctl) for s in range(3)] + [run_trial(s, lifted) for s in range(3)]
    s = summarize(trials)
    assert s["surprise_rate_control"] == 1.0 and s["false_surprises"] == 0, s
    assert s["pass"]["0 false surprises"] and s["pass"]["the control raises a surprise"]


def test_options_a_trial_would_ignore_are_refused() -> None:
    from agents.experiments.calibration import CalibrationParams

    with pytest.raises(ValueError, match="push_past is the push ending's"):
        OcclusionParams(ending="lift", push_past=150.0)
    with pytest.raises(ValueError, match="resolution is the image pipeline's"):
        CalibrationParams(noise="parametric", resolution="1280x720")


def test_the_command_writes_results(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "occlusion",
            "--trials",
            "1",
            "--control",
            "--noise",
            "parametric",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [json.loads(x) for x in (tmp_path / "trials.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[1]["params"]["remove_cube"]
    assert len(rows[0]["track"]["truth"]) > 100
    assert (tmp_path / "occlusion.png").stat().st_size > 1000
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "experiment",
            "occlusion",
            "--speed",
            "-1",
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode != 0 and "speed" in bad.stderr


@pytest.mark.parametrize("box", ["box", "cup"])
def test_box_a_is_put_aside_where_the_camera_still_sees_its_tag(box: str) -> None:
    """Lifted off the cube at the end, box A is put down with its tag inside the image (the
    nearer side in the plane can be out of the narrow side of the frame), clear of box B,
    and the camera sees the cube's place past both boxes."""
    import numpy as np

    from agents.experiments.occlusion import BOX_TAG_FRACTION, _in_view, _off_centre, _script
    from dsr.rtmath import make_rt
    from sim.models import load_models

    size = load_models()[box].size
    half, height = size[0] * 500.0, size[2] * 1000.0
    tag = BOX_TAG_FRACTION * half
    for swaps in (1, 2, 3):
        p = OcclusionParams(box=box, swaps=swaps, ending="lift", noise="parametric")
        for seed in range(40):
            _, script_a, script_b, ends = _script(p, np.random.default_rng([seed, 3]), half, height)
            c, b, was = script_a[-1], script_b[-1], script_a[ends[-1]]
            assert c[2] == was[2] and max(abs(c[:2] - b[:2])) > 2 * half  # down, clear of B
            assert c[0] + half < 700.0  # (on the table)
            boxes = [make_rt(c, [0, 0, 0]), make_rt(b, [0, 0, 0])]
            assert _in_view(np.array([was[0], was[1], 20.0]), boxes, half, height)
            corners = [
                c + np.array([dx, dy, height / 2]) for dx in (-tag, tag) for dy in (-tag, tag)
            ]
            assert _off_centre(corners) < 1.0, (box, swaps, seed, c)
