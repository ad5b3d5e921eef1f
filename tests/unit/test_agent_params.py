"""Agent parameters are typed: an unknown or mistyped key is an error naming it, at
construction (before any network), from a file, the environment or --set."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.builtin import AGENTS
from agents.config import ConfigError, load_config
from agents.runtime import Agent

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _agent(kind: str, *sets: str) -> Agent:
    return AGENTS[kind](load_config(None, ["agent.id=7", *sets], env={}))


def test_every_agent_kind_declares_frozen_params_with_defaults() -> None:
    for kind, cls in AGENTS.items():
        agent = AGENTS[kind](load_config(None, ["agent.id=7"], env={}))
        params = agent.params
        assert type(params) is cls.Params, kind
        fields = type(params).__dataclass_fields__
        if fields:
            with pytest.raises(AttributeError):
                setattr(params, next(iter(fields)), None)  # frozen


def test_an_unknown_key_names_itself_and_the_known_ones() -> None:
    with pytest.raises(ConfigError) as err:
        _agent("arm-controller", "params.cubez=4")
    msg = str(err.value)
    assert "'cubez'" in msg and "cubes" in msg and "max_speed_mm_s" in msg
    with pytest.raises(ConfigError, match="idle has no parameter 'x'; its parameters: none"):
        _agent("idle", "params.x=1")


def test_a_mistyped_value_names_the_key_and_the_type() -> None:
    with pytest.raises(ConfigError, match=r"arm-controller: params.cubes must be int, got 'four'"):
        _agent("arm-controller", "params.cubes=four")
    with pytest.raises(ConfigError, match=r"params.max_speed_mm_s must be float"):
        _agent("arm-controller", "params.max_speed_mm_s=true")
    with pytest.raises(ConfigError, match=r"driver must be one of \['kinova', 'sim'\]"):
        _agent("arm-controller", "params.driver=ur5")
    with pytest.raises(ConfigError, match=r"source must be 'mediapipe' or 'scripted'"):
        _agent("hand-detector", "params.source=leap")
    with pytest.raises(ConfigError, match=r"params.objects must be a table"):
        _agent("scene-estimator", "params.objects=3")


def test_values_convert_where_the_meaning_is_plain() -> None:
    a = _agent("arm-controller", "params.max_speed_mm_s=50", "params.truth_out=/tmp/t.json")
    assert a.params.max_speed_mm_s == 50.0 and isinstance(a.params.max_speed_mm_s, float)
    h = _agent("heartbeat", "params.node=7")
    assert h.params.node == "7" and h.params.max_beats is None
    a = _agent("arm-controller", 'params.truth_script=["approach cube_1 move 60 0"]')
    assert a.params.truth_script == ("approach cube_1 move 60 0",)  # a list: a tuple
    p = _agent("planner", "params.home=[300, 0, 450, 0, 3.14159, 0]")
    assert p.params.home == (300.0, 0.0, 450.0, 0.0, 3.14159, 0.0)
    with pytest.raises(ConfigError, match="truth_script line 'jump cube_1'"):
        _agent("arm-controller", 'params.truth_script=["jump cube_1"]')
    with pytest.raises(ConfigError, match=r"params.home must be a list"):
        _agent("planner", "params.home=3")
    with pytest.raises(ConfigError, match=r"home is a tool pose"):
        _agent("planner", "params.home=[1, 2]")


def test_a_file_with_an_unknown_key_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "arm.toml"
    f.write_text("[agent]\nid = 2\n[params]\ncamera_evry = 3\n")
    with pytest.raises(ConfigError, match=r"'camera_evry'.*camera_every"):
        AGENTS["arm-controller"](load_config(f, env={}))


def test_the_shipped_pipeline_configs_give_valid_params() -> None:
    kinds = {"keeper": "idle"}  # (deploy/README.md: the command of each file)
    for path in sorted((DEPLOY / "pipeline").glob("*.toml")):
        cfg = load_config(path, env={})
        agent = AGENTS[kinds.get(path.stem, path.stem)](cfg)
        assert agent.params is not None, path
    arm = AGENTS["arm-controller"](load_config(DEPLOY / "pipeline" / "arm-controller.toml", env={}))
    p = arm.params
    assert (p.driver, p.wrist_camera, p.camera, p.camera_every) == (
        "kinova",
        "realsense",
        "camera",
        3,
    )


def test_unknown_agent_keys_and_environment_variables_are_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown key agent.nme; known: agent.id, agent.name"):
        load_config(None, ["agent.nme=arm"], env={})
    with pytest.raises(ConfigError, match=r"CORTEX_AGENT_NMAE; known: .*CORTEX_AGENT_NAME"):
        load_config(None, env={"CORTEX_AGENT_NMAE": "arm"})
    with pytest.raises(ConfigError, match=r"unknown configuration keys \['cpu_latency'\]"):
        load_config(None, ["cpu_latency=0"], env={})
    cfg = load_config(None, env={"CORTEX_ZENOH_HANDSHAKE_TIMEOUT_MS": "500", "HOME": "/root"})
    assert cfg["zenoh"]["handshake_timeout_ms"] == "500"


def test_the_simulation_handler_is_told_the_noise_perception_states() -> None:
    a = _agent("simulation-handler", "params.perception_sigma_mm=4", "params.fingertip_sigma_mm=7")
    assert a.params.perception_sigma_mm == 4.0 and a.params.fingertip_sigma_mm == 7.0
    with pytest.raises(ConfigError, match="perception_sigma_mm"):
        _agent("simulation-handler", "params.perception_sigma_mm=-1")
