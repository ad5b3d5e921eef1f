"""``cortex experiment ... --sweep``: an experiment's thresholds over a grid of its options."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from tests.integration.procs import cortex


def _cortex(*argv: str) -> subprocess.CompletedProcess[str]:
    return cortex(*argv, timeout=600)


def test_a_two_axis_sweep_writes_every_point_the_envelope_and_a_heat_map(tmp_path: Path) -> None:
    res = _cortex(
        "experiment", "grasp", "--trials", "2", "--first-seed", "1000",
        "--sweep", "radius=12,18", "--sweep", "sigma=4:12:2", "--out", str(tmp_path),
    )  # fmt: skip
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["axes"] == {"radius": [12.0, 18.0], "sigma": [4.0, 12.0]}
    points = {(p["params"]["radius"], p["params"]["sigma"]): p for p in doc["points"]}
    assert len(points) == 4 and doc["seeds"] == [1000, 1001]
    for p in points.values():
        assert p["holds"] == all(all(r["pass"].values()) for r in p["rows"].values())
        assert p["rows"]["all"]["trials"] == 6  # 2 trials of each trajectory kind
    # the radius and the noise really reached the trials
    assert points[(12.0, 4.0)]["rows"]["all"] != points[(18.0, 12.0)]["rows"]["all"]
    env = doc["envelope"]
    assert set(env) == {"radius", "sigma", "failing"}
    assert len(env["failing"]) == sum(not p["holds"] for p in points.values())
    assert res.returncode == (0 if not env["failing"] else 1), res.stderr
    assert "every threshold holds for radius in" in res.stdout
    assert (tmp_path / "sweep_radius_sigma.png").stat().st_size > 1000


def test_a_bad_sweep_fails_before_any_trial(tmp_path: Path) -> None:
    res = _cortex("experiment", "occlusion", "--sweep", "colour=1,2", "--out", str(tmp_path))
    assert res.returncode != 0 and "no parameter 'colour'" in res.stderr
    res = _cortex(
        "experiment", "calibration", "--sweep", "camera_height=200,650", "--out", str(tmp_path)
    )
    assert res.returncode != 0 and "camera_height=200" in res.stderr
    assert "camera_height must be 300..850 mm" in res.stderr
    res = _cortex("experiment", "perception", "--sweep", "n_cubes=1:3:3", "--out", str(tmp_path))
    assert res.returncode != 0 and "only --scene spread" in res.stderr
    assert not (tmp_path / "sweep.json").exists()
