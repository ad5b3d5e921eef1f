"""Launch files: the examples check, each broken file names what is wrong (and where), and a
host's command lines and systemd units say what the launch file says."""

from __future__ import annotations

import shlex
import shutil
from pathlib import Path

import pytest

from agents.cli import build_parser, main
from agents.config import load_config
from agents.launch import LaunchError, load_launch
from agents.launch.plan import agent_argv, host_children, router_argv
from agents.launch.systemd import quote, unit_files, write_units
from dsr.zenoh.session import ZenohSettings

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "deploy" / "launch"

GOOD = """\
graph = "lab"

[hosts.robot]
addresses = ["10.0.0.1"]
router = { listen = ["tcp/0.0.0.0:7447"] }

[hosts.ws]
addresses = ["10.0.0.2"]
connect = ["tcp/10.0.0.1:7447"]

[[agents]]
host = "robot"
kind = "heartbeat"
id = 1
name = "beat"
params = { node = "pulse" }

[[agents]]
host = "ws"
kind = "idle"
id = 2
seed_world = "kinova_table"
"""


def _write(tmp_path: Path, text: str, name: str = "lab.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _problems(path: Path, **kw: object) -> list[str]:
    with pytest.raises(LaunchError) as info:
        load_launch(path, **kw)  # type: ignore[arg-type]
    return [str(p) for p in info.value.problems]


def test_a_good_file_loads(tmp_path: Path) -> None:
    launch = load_launch(_write(tmp_path, GOOD))
    assert launch.graph == "lab"
    assert [a.name for a in launch.on("robot")] == ["beat"]
    assert [a.name for a in launch.on("ws")] == ["idle"]


# (what to change in GOOD, the words the problem says, the line it names)
# fmt: off
BROKEN = [
    ('graph = "lab"', 'graph = "lab"\ncolour = "red"', "the top: unknown key 'colour'", 2),
    ('kind = "idle"', 'kind = "idel"', "unknown agent kind 'idel'", 20),
    ('host = "ws"', 'host = "wss"', "host 'wss' is not declared; hosts: robot, ws", 19),
    ("id = 2", "id = 1", "duplicate agent id 1 (also 'beat')", 21),
    ("id = 2", 'id = "two"', "id must be an int", 21),
    ('name = "beat"', 'name = "beat"\nrate = 3', "agent 'beat': unknown key 'rate'", 16),
    ('seed_world = "kinova_table"', 'seed_world = "x"\nname = "beat"', "duplicate agent name", 18),
    ("tcp/10.0.0.1:7447", "tcp/10.0.0.9:7447", "no host listens on tcp/10.0.0.9:7447", 9),
    ("tcp/10.0.0.1:7447", "udp/10.0.0.1:7447", "protocol mismatch (robot listens on tcp/", 9),
    ('addresses = ["10.0.0.2"]', 'adresses = ["10.0.0.2"]', "host 'ws': unknown key 'adresses'", 8),
    (
        'params = { node = "pulse" }',
        "params = { nod = 1 }",
        "heartbeat has no parameter 'nod'; its parameters: max_beats, node",
        11,
    ),
    ('params = { node = "pulse" }', "rate_hz = -1", "rate_hz must be a positive number", 11),
    ("[hosts.ws]", '[hosts.ws]\nmode = "relay"', "mode must be 'peer' or 'client'", 8),
    (
        'router = { listen = ["tcp/0.0.0.0:7447"] }',
        "router = { listen = [] }",
        "a router listens on at least one endpoint",
        5,
    ),
    (
        'router = { listen = ["tcp/0.0.0.0:7447"] }',
        'router = { listen = ["tcp/0.0.0.0:7447"], audit = "yes" }',
        "host 'robot': router.audit must be true or false",
        5,
    ),
    ('graph = "lab"', 'graph = "lab"\n[supervise]\ngive_up_after = 0', "give_up_after", 3),
    ('graph = "lab"', 'graph = "lab"\n[tls]\ndir = "certs"', "is not a TLS endpoint", 5),
    ('connect = ["tcp/10.0.0.1:7447"]', 'connect = "tcp/10.0.0.1:7447"', "must be a list", 9),
    ('graph = "lab"', 'graph = "lab/*"', "graph must be a name", 1),
    ("[hosts.ws]", 'restart = "often"\n[hosts.ws]', "host 'robot': unknown key 'restart'", 7),
]
# fmt: on


@pytest.mark.parametrize(("old", "new", "says", "line"), BROKEN)
def test_a_broken_file_names_what_is_wrong_and_where(
    tmp_path: Path, old: str, new: str, says: str, line: int
) -> None:
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    problems = _problems(path)
    hits = [p for p in problems if says in p]
    assert hits, problems
    assert hits[0].startswith(f"{path}:{line}: "), hits[0]


def test_toml_syntax_errors_give_the_librarys_line(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD.replace("id = 2", "id = = 2"))
    (problem,) = _problems(path)
    assert problem.startswith(f"{path}:21: not TOML")


def test_every_problem_is_named_not_only_the_first(tmp_path: Path) -> None:
    text = GOOD.replace('kind = "idle"', 'kind = "nope"').replace("tcp/10.0.0.1:7447", "tcp/x:1")
    problems = _problems(_write(tmp_path, text))
    assert any("unknown agent kind 'nope'" in p for p in problems)
    assert any("no host listens on tcp/x:1" in p for p in problems)


def test_missing_files_are_named_for_the_host_asked(tmp_path: Path) -> None:
    text = GOOD.replace('params = { node = "pulse" }', 'config = "beat.toml"')
    path = _write(tmp_path, text)
    assert any("beat.toml does not exist" in p for p in _problems(path))
    assert any("beat.toml does not exist" in p for p in _problems(path, host="robot"))
    load_launch(path, host="ws")  # (the robot's file is the robot's business)
    assert any("--host 'moon' is not a host" in p for p in _problems(path, host="moon"))


def test_an_agent_config_may_not_say_what_the_launch_file_says(tmp_path: Path) -> None:
    (tmp_path / "beat.toml").write_text('[agent]\nid = 9\n[zenoh]\nmode = "peer"\n')
    text = GOOD.replace('params = { node = "pulse" }', 'config = "beat.toml"')
    problems = _problems(_write(tmp_path, text))
    assert any("sets 'zenoh'; the launch file says how" in p for p in problems)
    assert any("says agent.id = 9, the launch file 1" in p for p in problems)


def test_the_examples_check(tmp_path: Path) -> None:
    """Each example in deploy/launch validates; the TLS ones once `cortex certs` made the
    certificates they name (and, before, name each missing one)."""
    pytest.importorskip("cryptography")
    examples = sorted(EXAMPLES.glob("*.toml"))
    assert {p.name for p in examples} >= {"one-machine.toml", "paper-lab.toml", "two-routers.toml"}
    for ex in examples:
        shutil.copy(ex, tmp_path / ex.name)
    assert main(["launch", str(tmp_path / "one-machine.toml"), "--check"]) == 0
    lab = tmp_path / "paper-lab.toml"
    assert any("no certificate for arm-controller" in p for p in _problems(lab))
    ca = tmp_path / "ca"
    assert main(["certs", "init", str(ca)]) == 0
    names = ["robot-pc", "lab-server", "arm-controller", "keeper", "scene-estimator"]
    names += ["simulation-handler", "mission-manager"]
    for n in names:
        assert main(["certs", "issue", str(ca), n]) == 0
    (tmp_path / "tls").mkdir()
    for f in ca.iterdir():
        if f.name != "ca.key":
            shutil.copy(f, tmp_path / "tls" / f.name)
    for ex in examples:
        assert main(["launch", str(tmp_path / ex.name), "--check"]) == 0, ex.name


def test_an_agents_command_line_is_what_the_launch_file_says(tmp_path: Path) -> None:
    launch = load_launch(_write(tmp_path, GOOD))
    beat = launch.on("robot")[0]
    argv = agent_argv(launch, beat)
    args = build_parser().parse_args(argv[3:])  # (after python -m agents.cli)
    assert (args.name, args.id) == ("heartbeat", 1)
    cfg = load_config(args.config, args.set, env={})
    assert cfg["graph"] == "lab"
    assert cfg["agent"]["name"] == "beat"
    assert cfg["params"] == {"node": "pulse"}
    assert cfg["alone"] == "wait"  # (not the keeper: it waits for the graph)
    z = ZenohSettings.from_mapping(cfg["zenoh"])
    # the robot's own agents are its router's clients, at the host's address
    assert (z.mode, z.connect, z.rendezvous) == ("client", ("tcp/10.0.0.1:7447",), None)
    keeper = launch.on("ws")[0]
    cfg = load_config(None, build_parser().parse_args(agent_argv(launch, keeper)[3:]).set, env={})
    assert cfg["alone"] == "create"  # the one that seeds the world starts the graph
    z = ZenohSettings.from_mapping(cfg["zenoh"])
    assert (z.mode, z.connect, z.listen) == ("peer", ("tcp/10.0.0.1:7447",), ())
    assert router_argv(launch, "robot")[3:] == ["router", "--listen", "tcp/0.0.0.0:7447"]
    assert [c.name for c in host_children(launch, "robot")] == ["robot-router", "beat"]


def test_tls_material_goes_to_every_process(tmp_path: Path) -> None:
    text = GOOD.replace("tcp/", "tls/").replace('graph = "lab"', 'graph = "lab"\n[tls]\ndir="t"')
    launch = load_launch(_write(tmp_path, text), files=False)
    r = router_argv(launch, "robot")
    t = tmp_path / "t"
    assert r[r.index("--tls-cert") + 1] == str(t / "robot.crt")
    cfg = launch.agent_config(launch.on("robot")[0])
    tls = ZenohSettings.from_mapping(cfg["zenoh"]).tls
    assert tls is not None
    assert (tls.ca, tls.cert, tls.key) == (
        str(t / "ca.crt"),
        str(t / "beat.crt"),
        str(t / "beat.key"),
    )


def test_systemd_units_run_the_same_command_lines(tmp_path: Path) -> None:
    launch = load_launch(_write(tmp_path, GOOD))
    units = unit_files(launch, "robot")
    assert set(units) == {
        "cortex-lab-robot.target",
        "cortex-lab-robot-router.service",
        "cortex-lab-beat.service",
    }
    beat = units["cortex-lab-beat.service"]
    exec_line = next(ln for ln in beat.splitlines() if ln.startswith("ExecStart="))
    assert shlex.split(exec_line.removeprefix("ExecStart=")) == agent_argv(
        launch, launch.on("robot")[0]
    )
    assert "Restart=on-failure" in beat
    assert "After=network-online.target cortex-lab-robot-router.service" in beat
    assert "WantedBy=cortex-lab-robot.target" in beat
    assert "StartLimitBurst=5" in beat
    assert "Restart=on-failure" in units["cortex-lab-robot-router.service"]
    written = write_units(launch, "robot", tmp_path / "units")
    assert sorted(p.name for p in written) == sorted(units)
    assert quote('a"b$c%d\\') == '"a\\"b$$c%%d\\\\"'


def test_the_cli_says_what_is_wrong_and_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, GOOD.replace('kind = "idle"', 'kind = "idel"'))
    assert main(["launch", str(path), "--check"]) == 1
    err = capsys.readouterr().err
    assert f"{path}:20: agent 'idel': unknown agent kind 'idel'" in err
    assert "1 problem in" in err
    with pytest.raises(SystemExit, match="give --host"):
        main(["launch", str(path)])


def test_write_rights_name_each_certificate_and_what_it_may_put(tmp_path: Path) -> None:
    from agents.launch.access import access_control

    text = GOOD.replace("tcp/", "tls/").replace(
        'graph = "lab"',
        'graph = "lab"\n[tls]\ndir = "t"\nreaders = ["viewer"]\nwriters = { operator = 90 }',
    )
    launch = load_launch(_write(tmp_path, text), files=False)
    assert launch.write_rights
    r = router_argv(launch, "robot")
    assert r[r.index("--access-from") + 1] == str(tmp_path / "lab.toml")
    assert "--no-audit" not in r  # (each refusal logged: the default)
    quiet = load_launch(
        _write(tmp_path, text.replace("router = { ", "router = { audit = false, ")), files=False
    )
    assert router_argv(quiet, "robot")[-1] == "--no-audit"
    acl = access_control(launch)
    assert acl["default_permission"] == "deny"
    rules = {x["id"]: x for x in acl["rules"]}
    assert rules["agent-1-put"]["key_exprs"] == [
        "cortex/lab/all/1",
        "cortex/lab/to/*/1",
        "cortex/lab/stream/**",
    ]
    assert rules["agent-2-token"]["key_exprs"] == ["cortex/lab/alive/2"]
    assert rules["agent-90-snapshot"]["messages"] == ["declare_queryable", "reply"]
    policies = {p["subjects"][0]: p["rules"] for p in acl["policies"]}
    assert policies["cert-beat"] == ["read", "deliver", "agent-1-put", "agent-1-token",
                                     "agent-1-snapshot"]  # fmt: skip
    assert policies["cert-viewer"] == ["read", "deliver"]  # nothing but reads
    assert policies["routers"] == ["read", "deliver", "relay"]
    subjects = {x["id"]: x["cert_common_names"] for x in acl["subjects"]}
    assert subjects["cert-operator"] == ["operator"] and subjects["routers"] == ["robot"]
    off = text.replace('readers = ["viewer"]', "write_rights = false")
    assert not load_launch(_write(tmp_path, off, "off.toml"), files=False).write_rights


@pytest.mark.parametrize(
    ("tls", "says"),
    [
        ('readers = ["beat"]', "'beat' is named twice"),
        ("writers = { operator = 1 }", "operator's agent id 1 is agent 'beat''s"),
        ('writers = { operator = "x" }', "operator's agent id must be an int"),
        ("write_rights = 1", "tls.write_rights must be true or false"),
        ('readers = "viewer"', "tls.readers must be a list"),
    ],
)
def test_bad_write_rights_are_named(tmp_path: Path, tls: str, says: str) -> None:
    text = GOOD.replace("tcp/", "tls/").replace(
        'graph = "lab"', f'graph = "lab"\n[tls]\ndir = "t"\n{tls}'
    )
    problems = _problems(_write(tmp_path, text), files=False)
    assert any(says in p for p in problems), problems


def test_with_write_rights_no_peer_listens(tmp_path: Path) -> None:
    text = GOOD.replace("tcp/", "tls/").replace('graph = "lab"', 'graph = "lab"\n[tls]\ndir="t"')
    text = text.replace('connect = ["tls/10.0.0.1:7447"]', 'connect = ["tls/10.0.0.1:7447"]\n'
                        'listen = ["tls/10.0.0.2:7447"]')  # fmt: skip
    problems = _problems(_write(tmp_path, text), files=False)
    assert any("listens as a peer, but with write rights" in p for p in problems), problems


def test_systemd_accepts_the_units(tmp_path: Path) -> None:
    """`systemd-analyze verify` on every unit of a router host and of a peer host."""
    import subprocess

    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.skip("systemd-analyze is not installed")
    launch = load_launch(_write(tmp_path, GOOD))
    units = [
        *write_units(launch, "robot", tmp_path / "u"),
        *write_units(launch, "ws", tmp_path / "u"),
    ]
    p = subprocess.run(
        [tool, "verify", "--man=no", *map(str, units)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert p.returncode == 0 and not p.stderr.strip(), p.stderr
