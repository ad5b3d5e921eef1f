"""The command line as a user runs it: a separate process, real exit codes and output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SHARED_WORLD
from tests.integration.procs import cortex

ROOT = Path(__file__).resolve().parents[2]


def test_demo_converges() -> None:
    res = cortex("demo", "--json", "--steps", "300", "--seed", "3", "--part", "memory")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)["memory"]
    assert out["converged"] and out["violations"] == []
    assert out["dropped"] > 0  # the network really lost messages
    assert abs(out["camera_in_world_mm"][2] - 650) < 1


def test_demo_prints_the_tree() -> None:
    res = cortex("demo", "--steps", "100", "--part", "memory")
    assert res.returncode == 0, res.stderr
    assert "cube_0 (cube" in res.stdout and "converged: True" in res.stdout


def test_live_demo_settles_cubes_and_survives_a_kill() -> None:
    res = cortex("demo", "--json", "--part", "live")
    assert res.returncode == 0, res.stderr
    live = json.loads(res.stdout)["live"]
    assert live["ok"] and live["problems"] == [] and live["restarted_rejoined"]
    assert all(abs(c["sim_z"] - 20) <= 1 for c in live["cubes"].values())
    # perceived from rendered tags, floating (the injected failure); the belief near the truth
    assert all(c["perceived_z"] > 35 and c["sim_error_mm"] <= 5 for c in live["cubes"].values())
    assert live["kill_noticed_s"] is not None


def test_mission_demo_carries_a_place_out_and_refuses_an_unstable_one() -> None:
    res = cortex("demo", "--json", "--part", "mission", timeout=300)
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)["mission"]
    assert m["ok"] and m["problems"] == [], m
    done, refused = m["statuses"]
    assert done.startswith("done: place cube_2 on cube_0")
    assert refused.startswith("failed: place cube_1 on cube_2 at 30 0: refused:")
    assert m["set_to_moving_s"] is not None


def test_bad_arguments_give_clear_errors(tmp_path: Path) -> None:
    res = cortex("demo", "--drop", "1.5")
    assert res.returncode != 0 and "--drop" in res.stderr
    bad = tmp_path / "w.json"
    bad.write_text("[]")
    res = cortex("world", "show", str(bad))
    assert res.returncode == 2 and "DSRModel" in res.stderr


def test_world_commands() -> None:
    res = cortex("world", "list")
    assert "kinova_table" in res.stdout
    res = cortex("world", "check", "kinova_table", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["violations"] == []


@pytest.mark.skipif(not SHARED_WORLD.exists(), reason="../shared/worlds is not beside the clone")
def test_world_show_on_the_cortex_world() -> None:
    res = cortex("world", "show", str(SHARED_WORLD))
    assert res.returncode == 0
    assert res.stdout.startswith("root (root, 1)") and "symbolic edges:" in res.stdout


def test_sim_benchmark_script_runs(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    res = subprocess.run(
        [sys.executable, "benchmarks/bench_sim.py", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    figures = {f["figure"]: f for f in json.loads(out.read_text())["figures"]}
    assert figures["sync cycle with 10 objects at rest"]["value"] > 0


def test_the_place_predictions_agree_with_what_happens(tmp_path: Path) -> None:
    """``bench_mission.py --only predict --quick``: 20 placements at a tower's or the table's
    edge, predicted in the belief and played out in a truth world of its own friction."""
    out = tmp_path / "m.json"
    res = subprocess.run(
        [sys.executable, "benchmarks/bench_mission.py", "--only", "predict", "--quick"]
        + ["--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    figures = {f["figure"]: f for f in json.loads(out.read_text())["figures"]}
    agree = figures["prediction agreement (stable / falls), edge and tower"]
    outcomes = {(p["predicted"], p["observed"]) for p in agree["placements"]}
    assert agree["n"] == 20 and agree["value"] >= 90.0
    assert ("stable", "stable") in outcomes and ("falls", "falls") in outcomes


def test_benchmark_script_runs(tmp_path: Path) -> None:
    out = tmp_path / "b.json"
    res = subprocess.run(
        [sys.executable, "benchmarks/bench_dsr_core.py", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    figures = {f["figure"]: f for f in json.loads(out.read_text())["figures"]}
    assert figures["bytes per delta: one float attribute"]["value"] > 0
    assert figures["pycrdt (Yrs): local attribute writes/s"]["value"] > 0
    assert figures["pycrdt (Yrs): bytes per delta, one float attribute"]["value"] > 0


@pytest.mark.parametrize(
    ("script", "figure"),
    [
        ("bench_vision.py", "640x480/top: detection rate (20 cubes)"),
        ("bench_calibration.py", "E2 four/paper: trials under 10 mm and 1 deg"),
        ("bench_zenoh.py --only throughput", "sustained updates/s, 1 writer -> 3 readers (median)"),
        (
            "bench_zenoh.py --only stages",
            "1 kHz write at the reader: arrival -> change event (p50)",
        ),
        ("bench_zenoh.py --only stages", "1 kHz write: the call's start -> its put (p50)"),
        (
            "bench_zenoh.py --only latency",
            "run 1: floor (msgpack delta, ring channel) p50 / p99 / p99.9",
        ),
        (
            "bench_pydsr.py --only signals",
            "distinct values a pydsr handler reads, 5,000 flat-out writes",
        ),
        (
            "bench_pydsr.py --only restart",
            "restarted pydsr writer (file, 1 kHz): its first new write seen after (max)",
        ),
        ("bench_pydsr.py --only rss", "idle RSS: idle"),
        ("bench_heal.py", "heal: CPU of the four replicas"),
        ("bench_audit.py", "refusal lines for 20000 forged puts (1: repeats are counted)"),
        ("bench_envelope.py --only grasp", "g-radius-noise: points where every threshold holds"),
        (
            "bench_transform_at.py",
            "transform_at over a 6-edge chain (interpolated, random instants)",
        ),
    ],
)
def test_vision_calibration_and_throughput_benchmark_scripts_run(
    tmp_path: Path, script: str, figure: str
) -> None:
    out = tmp_path / "r.json"
    name, *extra = script.split()
    res = subprocess.run(
        [sys.executable, f"benchmarks/{name}", *extra, "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    figures = {f["figure"]: f for f in json.loads(out.read_text())["figures"]}
    value = figures[figure]["value"]
    assert value
    if figures[figure]["unit"] == "us":  # a span inside the run: the hooks timed something
        assert 0 < value < 60e6
