"""The consistency benchmark end to end: replica processes, real faults, the checker's verdict.

Loopback runs everywhere; the namespace runs need root, iproute2 and nftables (CI has them)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.consistency.hosts import NetnsHosts, leftovers, netns_available
from agents.consistency.procs import MARK, reap_orphans
from agents.consistency.run import BenchConfig, run
from dsr.zenoh.testing import wait_until
from tests.integration.procs import ROOT, reap

pytestmark = pytest.mark.slow

needs_netns = pytest.mark.skipif(
    netns_available() is not None and not os.environ.get("CI"),
    reason=f"namespace hosts: {netns_available()}",
)


def _replica_processes() -> list[int]:
    out = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"agents.consistency.replica" in cmd:
                out.append(int(pid))
    return out


def _quick(hosts: str, tmp_path: Path) -> dict[str, object]:
    cfg = BenchConfig(
        replicas=3, duration=6.0, rate=120.0, faults="quick", hosts=hosts, run_dir=tmp_path
    )
    return run(cfg).to_json()


def _assert_consistent(result: dict[str, object]) -> None:
    v = result["verdict"]
    assert isinstance(v, dict)
    assert result["consistent"], (v["counts"], v["lost"][:3], v["divergent"], v["violations"])
    f = result["figures"]
    assert isinstance(f, dict)
    assert f["acknowledged_writes"] > 1000
    assert f["lost"] == 0 and f["divergent_replicas"] == 0
    assert f["dangling_or_tree_violations"] == 0
    assert f["latency_ms"]["n"] > 0 and f["latency_ms"]["p50"] > 0
    assert f["heal_convergence_ms"], "the quick schedule heals"
    assert v["counts"]["stable"] > 0 and v["counts"]["superseded"] > 0
    assert result["history"] and result["timeline"]


def test_quick_run_on_loopback_is_consistent_and_says_what_it_skipped(tmp_path: Path) -> None:
    out = tmp_path / "c.json"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    p = subprocess.run(
        [sys.executable, "-m", "agents.cli", "bench", "consistency", "--quick", "--hosts",
         "loopback", "--json", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
        env={**os.environ, "TMPDIR": str(tmp)},
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert list(tmp.iterdir()) == []  # the replicas' records went with the run
    assert json.loads(p.stdout)["consistent"]
    result = json.loads(out.read_text())
    assert {x.name for x in tmp_path.glob("c_*.png")} == {
        "c_lag.png",
        "c_latency_cdf.png",
        "c_rss.png",
        "c_wire.png",
    }
    _assert_consistent(result)
    faults = {f["kind"]: f for f in result["faults"]}
    assert faults["partition"]["skipped"] and faults["loss"]["skipped"]
    for kind in ("kill", "stop", "skew"):
        assert faults[kind]["skipped"] is None and faults[kind]["start_ns"]


@needs_netns
def test_quick_run_on_namespace_hosts_is_consistent(tmp_path: Path) -> None:
    result = _quick("netns", tmp_path)
    assert result["hosts"] == "netns"
    _assert_consistent(result)
    assert all(f["skipped"] is None for f in result["faults"])  # type: ignore[attr-defined]
    (resync,) = result["figures"]["resync"]  # type: ignore[index]
    assert resync["registers_changed"] > 0 and resync["delta_bytes_per_write"] > 0
    assert not [ns for ns in leftovers() if ns.startswith(f"cxb{os.getpid()}")]


@pytest.mark.parametrize(
    ("bug", "mix", "key"),
    [("drop-edge-attrs", "structure", "B"), ("reverse-stamps", "hot", "A")],
)
def test_a_planted_bug_is_caught_with_the_lost_writes_named(
    bug: str, mix: str, key: str, tmp_path: Path
) -> None:
    cfg = BenchConfig(
        replicas=3,
        duration=3.0,
        rate=150.0,
        mix=mix,
        hosts="loopback",
        plant={2: bug},
        settle_timeout=3.0,
        run_dir=tmp_path,
    )
    result = run(cfg).to_json()
    assert not result["consistent"]
    v = result["verdict"]
    assert v["counts"]["lost"] > 0
    assert 2 in v["divergent"]
    for lost in v["lost"]:
        assert lost["lost_at"] == [2]
        assert any(k[0] == key for k in lost["keys"])


@needs_netns
def test_sigint_leaves_no_namespace_link_process_or_file(tmp_path: Path) -> None:
    tmp = tmp_path / "tmp"  # the run's own records go here, and must go with it
    tmp.mkdir()
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "agents.cli",
            "bench",
            "consistency",
            "--hosts",
            "netns",
            "--replicas",
            "3",
            "--duration",
            "60",
            "--faults",
            "partition-one",
            "--out",
            str(tmp_path / "c.json"),
            "--no-plots",
        ],
        cwd=ROOT,
        env={**os.environ, "TMPDIR": str(tmp)},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    mine = f"cxb{p.pid}"
    err = ""
    try:
        assert p.stdout is not None and p.stderr is not None
        line = p.stdout.readline()  # the first progress line: the workload is running
        assert line.startswith("["), line + p.stderr.read()
        assert len(_replica_processes()) == 3
        assert [ns for ns in leftovers() if ns.startswith(mine)]
        p.send_signal(signal.SIGINT)
        time.sleep(0.2)  # (a user's second Ctrl-C, while the first one's cleanup runs)
        p.send_signal(signal.SIGINT)
        p.wait(timeout=60)
        err = p.stderr.read()
    finally:
        reap(p, kill=True)
    assert p.returncode == 130, err
    assert "interrupted" in err
    assert not [ns for ns in leftovers() if ns.startswith(mine)]
    assert _replica_processes() == []
    assert list(tmp.iterdir()) == []
    # and a second run right after works
    again = _quick("netns", tmp_path / "again")
    assert again["consistent"]
    json.dumps(again["figures"])


def test_a_reference_scenario_runs_flat_out_and_agrees(tmp_path: Path) -> None:
    cfg = BenchConfig(replicas=2, scenario="hammer-one-node", duration=120.0, hosts="loopback",
                      run_dir=tmp_path)  # fmt: skip
    result = run(cfg).to_json()
    _assert_consistent_without_faults(result)
    sc = result["figures"]["scenario"]
    assert sc["agreement"] == 1.0 and sc["wall_s"] > 0
    ops = [r for r in result["history"] if r[3] == "hot" and r[6]]
    assert len(ops) == 2 * 10_000


@needs_netns
def test_through_a_router_that_is_killed_and_restarted(tmp_path: Path) -> None:
    cfg = BenchConfig(replicas=3, duration=6.0, rate=100.0, hosts="netns", topology="router",
                      faults="at 2 router for 1", run_dir=tmp_path)  # fmt: skip
    result = run(cfg).to_json()
    assert result["consistent"], result["verdict"]
    (f,) = result["faults"]
    assert f["kind"] == "router" and f["skipped"] is None and f["end_ns"]


def _assert_consistent_without_faults(result: dict[str, object]) -> None:
    v = result["verdict"]
    assert isinstance(v, dict)
    assert result["consistent"], (v["counts"], v["lost"][:3], v["divergent"])
    assert v["counts"].get("lost", 0) == 0 and not v["divergent"]


def test_a_later_run_reaps_the_children_of_a_killed_run() -> None:
    gone = subprocess.Popen(["true"])
    gone.wait()  # a controller that is no more: its pid is free
    env = {**os.environ, MARK: str(gone.pid)}
    child = subprocess.Popen(["sleep", "60"], env=env)
    try:
        cmdline = Path(f"/proc/{child.pid}/cmdline")
        wait_until(lambda: cmdline.read_bytes().startswith(b"sleep"), 10, "the exec")
        child.send_signal(signal.SIGSTOP)  # a hung replica, which no pipe would ever end
        assert child.pid in reap_orphans()
        assert child.wait(timeout=10) == -signal.SIGKILL
    finally:
        reap(child)


def test_through_pydsr_copy_edit_writeback_with_a_restart(tmp_path: Path) -> None:
    cfg = BenchConfig(replicas=3, duration=4.0, rate=120.0, api="pydsr", hosts="loopback",
                      faults="at 1 kill 3 for 0.5", run_dir=tmp_path)  # fmt: skip
    result = run(cfg).to_json()
    _assert_consistent_without_faults(result)
    f = result["figures"]
    assert isinstance(f, dict)
    assert f["acknowledged_writes"] > 500
    (restart,) = f["restarts"]
    assert restart["replica"] == 3 and restart["restart_to_ready_ms"] > 0
    assert restart["new_writes_visible_ms"]["n"] > 0


def test_over_udp_links_nothing_is_lost(tmp_path: Path) -> None:
    """Best-effort links: what Zenoh drops, anti-entropy repairs; the checker says so."""
    cfg = BenchConfig(replicas=2, duration=3.0, rate=100.0, hosts="loopback", link="udp",
                      run_dir=tmp_path)  # fmt: skip
    result = run(cfg).to_json()
    _assert_consistent_without_faults(result)


@needs_netns
def test_the_link_loss_script_measures_both_links_on_namespace_hosts(tmp_path: Path) -> None:
    """benchmarks/bench_link_loss.py --quick: a Zenoh link of each kind through 5 % loss, the
    hosts it made gone after it."""
    out = tmp_path / "r.json"
    res = subprocess.run(
        [sys.executable, "benchmarks/bench_link_loss.py", "--quick", "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    figures = {f["figure"]: f["value"] for f in json.loads(out.read_text())["figures"]}
    for link in ("tcp", "udp"):
        assert figures[f"{link}, 5 % loss: delivered before it"] > 0.9  # (the link carried)
        # a lossy network loses some: both links carry the rest (a drop in the sender's own
        # stack, which tells it, made Zenoh close its UDP link and carry nothing)
        assert 0.5 < figures[f"{link}, 5 % loss: delivered during it"] <= 1
        assert figures[f"{link}, 5 % loss: longest outage"] > 0
    assert leftovers() == []


@needs_netns
def test_a_loss_is_a_rule_nftables_takes_from_a_hundredth_of_a_percent_to_all() -> None:
    """`loss R P%` takes P in (0, 100]: every packet (nft's draw has no "< all") and shares
    finer than a percent are rules the switch's nftables accepts, on the host's port both
    ways (not in the host, whose sender would be told), and 0 removes them."""
    hosts = NetnsHosts(1)
    try:

        def rules() -> list[str]:
            out = subprocess.run(
                ["ip", "netns", "exec", hosts.switch, "nft", "list", "chain", "bridge", "cxloss",
                 "p1"],
                capture_output=True, text=True, check=True, timeout=20,
            )  # fmt: skip
            return [ln.strip() for ln in out.stdout.splitlines() if ln.strip().endswith("drop")]

        hosts.loss(1, 0.5)
        assert len(rules()) == 2 and all("mod 10000 < 50 drop" in r for r in rules())
        assert {r.split()[0] for r in rules()} == {"iifname", "oifname"}
        host_tables = subprocess.run(
            ["ip", "netns", "exec", hosts.ns(1), "nft", "list", "tables"],
            capture_output=True, text=True, check=True, timeout=20,
        ).stdout  # fmt: skip
        assert "cxloss" not in host_tables
        hosts.loss(1, 100)
        assert len(rules()) == 2 and not any("numgen" in r for r in rules())
        hosts.loss(1, 0)
        assert rules() == []
    finally:
        hosts.close()
    assert leftovers() == []
