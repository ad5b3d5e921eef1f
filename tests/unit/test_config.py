from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.config import ConfigError, load_config, parse_set
from dsr.zenoh.session import ZenohSettings, ZenohSetupError, check_settings, open_session


def test_layers_defaults_file_env_flags(tmp_path: Path) -> None:
    f = tmp_path / "agent.toml"
    f.write_text(
        'graph = "from_file"\nrate_hz = 5\n[agent]\nid = 3\n[zenoh]\nmode = "peer"\n'
        'connect = ["tcp/10.0.0.1:7447"]\n'
    )
    assert load_config(env={})["graph"] == "world"
    cfg = load_config(f, env={})
    assert (cfg["graph"], cfg["rate_hz"], cfg["agent"]["id"]) == ("from_file", 5, 3)
    env = {
        "CORTEX_GRAPH": "from_env",
        "CORTEX_AGENT_ID": "4",
        "CORTEX_ZENOH_CONNECT": "tcp/10.0.0.2:7447,tcp/10.0.0.3:7447",
    }
    cfg = load_config(f, env=env)
    assert cfg["graph"] == "from_env" and cfg["agent"]["id"] == 4
    assert ZenohSettings.from_mapping(cfg["zenoh"]).connect == (
        "tcp/10.0.0.2:7447",
        "tcp/10.0.0.3:7447",
    )
    cfg = load_config(
        f,
        ["graph=flag", "agent.id=5", 'zenoh.connect=["tcp/10.0.0.9:1"]', "params.node=cube"],
        env=env,
    )
    assert cfg["graph"] == "flag" and cfg["agent"]["id"] == 5 and cfg["params"]["node"] == "cube"
    assert ZenohSettings.from_mapping(cfg["zenoh"]).connect == ("tcp/10.0.0.9:1",)


def test_parse_set() -> None:
    assert parse_set("a.b=3") == (["a", "b"], 3)
    assert parse_set("name=hello world") == (["name"], "hello world")
    assert parse_set('x=["a", 1]') == (["x"], ["a", 1])


@pytest.mark.parametrize(
    ("sets", "match"),
    [
        (["nonsense=1"], "unknown configuration keys"),
        (["rate_hz=0"], "rate_hz"),
        (["alone=maybe"], "alone"),
        (["agent.id=-1"], "agent.id"),
        (["graph.x=1"], "not a section"),
        (["novalue"], "key=value"),
        (["cpu_latency_us=-1"], "cpu_latency_us"),
        (["cpu_latency_us=fast"], "cpu_latency_us"),
        (["gc_freeze_s=-1"], "gc_freeze_s"),
        (["gc_freeze_s=often"], "gc_freeze_s"),
        (["pose_history_s=-1"], "pose_history_s"),
        (["pose_history_s=long"], "pose_history_s"),
    ],
)
def test_bad_settings_are_named(sets: list[str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config(None, sets, env={})


def test_bad_files_and_env(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml", env={})
    bad = tmp_path / "bad.toml"
    bad.write_text("graph = [unclosed")
    with pytest.raises(ConfigError, match=r"bad\.toml"):
        load_config(bad, env={})
    with pytest.raises(ConfigError, match="CORTEX_AGENT_ID"):
        load_config(None, env={"CORTEX_AGENT_ID": "x"})
    with pytest.raises(ConfigError, match="CORTEX_CPU_LATENCY_US"):
        load_config(None, env={"CORTEX_CPU_LATENCY_US": "x"})
    assert load_config(None, env={})["cpu_latency_us"] is None
    assert load_config(None, env={"CORTEX_CPU_LATENCY_US": "0"})["cpu_latency_us"] == 0


def test_zenoh_settings_are_validated() -> None:
    with pytest.raises(ZenohSetupError, match="mode"):
        ZenohSettings(mode="mesh")
    with pytest.raises(ZenohSetupError, match="endpoint"):
        ZenohSettings(connect=("localhost",))
    with pytest.raises(ZenohSetupError, match="unknown zenoh settings"):
        ZenohSettings.from_mapping({"mod": "peer"})
    s = ZenohSettings().with_env(
        {
            "CORTEX_ZENOH_RENDEZVOUS": "",
            "CORTEX_ZENOH_MODE": "client",
            "CORTEX_ZENOH_MULTICAST": "off",
        }
    )
    assert s.rendezvous is None and s.mode == "client" and s.multicast is False


def test_a_zenoh_setting_that_zenoh_refuses_is_named_before_any_session_opens() -> None:
    """Extra Zenoh keys (a config file's ``[zenoh.extra]``, the benchmark's ``--zenoh``) are
    checked against Zenoh's own config: the bad key and why, without Zenoh's source path, and
    the way out for a section Zenoh takes whole."""
    check_settings(ZenohSettings(extra={"transport/link/tx/lease": 3000}))
    with pytest.raises(ZenohSetupError, match=r"connect/retry/period_init_ms=50: unknown key") as e:
        check_settings(ZenohSettings(extra={"connect/retry/period_init_ms": 50}))
    assert 'connect/retry={"period_init_ms": ...}' in str(e.value)
    assert ".rs:" not in str(e.value)
    check_settings(ZenohSettings(extra={"connect/retry": {"period_init_ms": 50}}))
    with pytest.raises(ZenohSetupError, match=r"transport/link/tx/lease=\"soon\""):
        check_settings(ZenohSettings(extra={"transport/link/tx/lease": "soon"}))


def test_zenoh_keys_set_one_by_one_in_a_config_file_reach_zenohs_config(tmp_path: Path) -> None:
    """``[zenoh.extra]``: Zenoh config keys in the agent's TOML file, checked and set."""
    from dsr.zenoh.session import _config

    f = tmp_path / "agent.toml"
    f.write_text('[zenoh.extra]\n"transport/link/tx/lease" = 30000\n')
    s = ZenohSettings.from_mapping(load_config(f, env={})["zenoh"])
    assert s.extra == {"transport/link/tx/lease": 30000}
    check_settings(s)
    assert _config(s, (), ()).get_json("transport/link/tx/lease") == "30000"
    f.write_text('[zenoh.extra]\n"transport/link/tx/leas" = 30000\n')
    with pytest.raises(ZenohSetupError, match=r"transport/link/tx/leas=30000: unknown key"):
        check_settings(ZenohSettings.from_mapping(load_config(f, env={})["zenoh"]))
    with pytest.raises(ZenohSetupError, match="table of Zenoh config keys"):
        ZenohSettings.from_mapping({"extra": 3})


def test_zenoh_tls_settings_are_checked_and_reach_zenohs_config(tmp_path: Path) -> None:
    with pytest.raises(ZenohSetupError, match=r"unknown key zenoh\.tls\.crt"):
        ZenohSettings.from_mapping({"tls": {"ca": "a", "cert": "b", "key": "c", "crt": "d"}})
    with pytest.raises(ZenohSetupError, match="key missing"):
        ZenohSettings.from_mapping({"tls": {"ca": "a", "cert": "b"}})
    files = {"ca": str(tmp_path / "ca.crt"), "cert": str(tmp_path / "me.crt")}
    files["key"] = str(tmp_path / "me.key")
    s = ZenohSettings.from_mapping({"tls": files, "rendezvous": ""})
    with pytest.raises(ZenohSetupError, match=r"no such file: ca .*ca\.crt; cert .*me\.crt"):
        open_session(s)
    for f in files.values():
        Path(f).write_text("-")
    from dsr.zenoh.session import _config

    tls = json.loads(_config(s, [], []).get_json("transport/link/tls"))
    assert tls["enable_mtls"] is True
    assert (tls["root_ca_certificate"], tls["connect_certificate"]) == (files["ca"], files["cert"])
    assert (tls["listen_private_key"], tls["connect_private_key"]) == (files["key"], files["key"])


def test_a_peer_does_not_wait_for_scouting_when_it_opens() -> None:
    """Zenoh's peers wait up to 500 ms for scouting in open() (a third of the restarts of a
    supervised agent took 0.5 s longer for it); a replica waits for its peers itself."""
    from dsr.zenoh.session import _config

    assert _config(ZenohSettings(), [], []).get_json("scouting/delay") == "0"
    s = ZenohSettings.from_mapping({"scouting_delay_ms": "250"})
    assert _config(s, [], []).get_json("scouting/delay") == "250"
    with pytest.raises(ZenohSetupError, match="scouting_delay_ms must be an int >= 0"):
        ZenohSettings(scouting_delay_ms=-1)


def test_the_shipped_deployment_configs_parse() -> None:
    deploy = Path(__file__).resolve().parents[2] / "deploy"
    for name in ("agent.toml", "client.toml"):
        cfg = load_config(deploy / name, env={})
        s = ZenohSettings.from_mapping(cfg["zenoh"])
        assert s.rendezvous is None and s.connect
    for path in sorted((deploy / "pipeline").glob("*.toml")):
        cfg = load_config(path, env={})
        s = ZenohSettings.from_mapping(cfg["zenoh"])
        assert s.rendezvous is None and s.connect and cfg["graph"] == "lab", path
    from agents.perception.scene import parse_objects as _objects

    est = load_config(deploy / "pipeline" / "scene-estimator.toml", env={})
    assert _objects(est["params"]["objects"])[1] == {10: ("box_a", "box")}
    import zenoh

    zenoh.Config.from_file(str(deploy / "zenoh-tls.json5"))  # valid Zenoh JSON5
