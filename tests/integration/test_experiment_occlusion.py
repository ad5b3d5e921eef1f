"""E3 (object permanence under occlusion): the CI subset passes the protocol's thresholds."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sim.experiments.occlusion import OcclusionParams, run_trial, summarize

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("swaps", [1, 2])
def test_ci_subset_containment_fall_and_no_false_fall(swaps: int) -> None:
    trials = [run_trial(s, OcclusionParams(swaps=swaps, speed=150.0)) for s in range(3)]
    s = summarize(trials)
    assert all(s["pass"].values()), s


def test_the_secret_removal_raises_a_surprise() -> None:
    p = OcclusionParams(swaps=1, remove_cube=True)
    trials = [run_trial(s, p) for s in range(2)]
    assert summarize(trials)["surprise_rate_control"] == 1.0


def test_the_command_writes_results(tmp_path: Path) -> None:
    res = subprocess.run(
        [sys.executable, "-m", "agents.cli", "experiment", "occlusion", "--trials", "1",
         "--control", "--out", str(tmp_path)],
        cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = [json.loads(x) for x in (tmp_path / "trials.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[1]["params"]["remove_cube"]
    bad = subprocess.run(
        [sys.executable, "-m", "agents.cli", "experiment", "occlusion", "--speed", "-1",
         "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "speed" in bad.stderr
