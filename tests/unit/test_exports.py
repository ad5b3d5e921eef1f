"""Every public module's names, pinned: a change to the public API is a change to this file.

A public module is one whose dotted path has no part starting with ``_``; each declares
``__all__``, and every name in it exists.
"""

from __future__ import annotations

import importlib
import pkgutil

import pytest

PACKAGES = ("dsr", "hw", "sim", "agents", "pydsr")

EXPORTS: dict[str, list[str]] = {
    "agents": [],
    "agents.arm_controller": ["ArmControllerAgent", "ArmParams", "DRIVERS"],
    "agents.builtin": ["AGENTS", "HeartbeatAgent", "IdleAgent"],
    "agents.cli": ["main"],
    "agents.config": ["ConfigError", "load_config", "parse_set"],
    "agents.cpu_latency": [
        "CpuLatencyRequest",
        "DEVICE",
        "current_cpu_latency_us",
        "request_cpu_latency",
    ],
    "agents.demo": ["DemoResult", "run_demo"],
    "agents.experiments": [],
    "agents.experiments.calibration": [
        "CalibrationParams",
        "CalibrationTrial",
        "calibration_views",
        "cost",
        "run_trial",
        "summarize",
    ],
    "agents.experiments.cli": ["add_parser"],
    "agents.experiments.grasp": ["GraspParams", "KINDS", "run_trial", "summarize"],
    "agents.experiments.imaging": ["RESOLUTIONS", "look_at", "observe"],
    "agents.experiments.occlusion": ["OcclusionParams", "run_trial", "summarize"],
    "agents.experiments.params": ["GraspParams", "KINDS", "PerceptionParams", "SCENES"],
    "agents.experiments.perception": ["PerceptionParams", "SCENES", "run_trial", "summarize"],
    "agents.experiments.plots": [
        "calibration_plots",
        "grasp_plots",
        "occlusion_plots",
        "perception_plots",
    ],
    "agents.experiments.report": ["versions", "write_jsonl", "write_summary"],
    "agents.experiments.runner": ["Experiment", "Trial", "run_experiment"],
    "agents.hand_detector": ["HandDetectorAgent"],
    "agents.inspect": ["agents_table", "inspector"],
    "agents.live_demo": ["LiveResult", "run_live_demo"],
    "agents.mission_manager": ["INTENTION", "MissionManager", "MissionManagerAgent"],
    "agents.params": ["NoParams", "parse_params"],
    "agents.perception": [],
    "agents.perception.hands": [
        "FingertipWriter",
        "LANDMARKS",
        "MediaPipeHands",
        "ScriptedPinch",
        "TIPS",
    ],
    "agents.perception.scene": [
        "SceneEstimator",
        "camera_intrinsics",
        "depth_metres",
        "parse_objects",
    ],
    "agents.perception.tags": ["CubeTagEstimator", "TagObservation"],
    "agents.runtime": ["Agent"],
    "agents.scene_estimator": ["SceneEstimatorAgent"],
    "agents.simulation": ["SimulationAgent"],
    "agents.treeview": ["graph_summary", "render_tree"],
    "dsr": [
        "Attribute",
        "AttributeTypeError",
        "ChangeEvent",
        "DSRError",
        "DuplicateName",
        "Edge",
        "EdgeKey",
        "EdgeNotFound",
        "EventKind",
        "Faults",
        "Graph",
        "Hub",
        "HubTransport",
        "JoinTimeout",
        "MalformedMessage",
        "MalformedWorld",
        "Node",
        "NodeNotFound",
        "RT",
        "RTAPI",
        "RTCycle",
        "Registry",
        "RenameRefused",
        "Subscription",
        "Transport",
        "UnknownType",
        "VIRTUAL_RT",
        "ValueType",
        "default_registry",
    ],
    "dsr.clock": ["ClockError", "HybridClock", "Stamp", "make_node_id", "node_id_agent"],
    "dsr.errors": [
        "AttributeTypeError",
        "ClockError",
        "DSRError",
        "DuplicateName",
        "EdgeNotFound",
        "JoinTimeout",
        "MalformedMessage",
        "MalformedWorld",
        "NodeNotFound",
        "RTCycle",
        "RenameRefused",
        "UnknownType",
    ],
    "dsr.graph": ["Graph", "NodeRef", "Subscription"],
    "dsr.invariants": ["violations"],
    "dsr.model": [
        "Attribute",
        "ChangeEvent",
        "Edge",
        "EdgeKey",
        "EventKind",
        "Node",
        "NodeRef",
        "RT",
        "VIRTUAL_RT",
    ],
    "dsr.owner": ["OwnerLoop"],
    "dsr.presence": ["Presence", "agent_node_name"],
    "dsr.registry": ["Registry", "default_registry"],
    "dsr.rt": ["RTAPI", "RTHost"],
    "dsr.rtmath": [
        "Array",
        "euler_from_matrix",
        "invert",
        "make_rt",
        "pose_from_matrix",
        "rotation_from_euler",
    ],
    "dsr.sync": [
        "ASK_WINDOW_S",
        "ByteBudget",
        "HELLO_EVERY_S",
        "JOIN_FIRST_TRY_S",
        "MAX_HELD_OPS",
        "Sync",
    ],
    "dsr.testing": [
        "FakeClock",
        "FakeMonotonic",
        "Faults",
        "Hub",
        "HubTransport",
        "ScheduledHubTransport",
        "converge",
    ],
    "dsr.testing.clock": ["FakeClock", "FakeMonotonic"],
    "dsr.testing.conformance": ["CASES", "Case", "HubNetwork", "Network", "same"],
    "dsr.testing.hub": ["Faults", "Hub", "HubTransport", "ScheduledHubTransport"],
    "dsr.testing.sync": ["converge"],
    "dsr.transport": [
        "BatchDelivery",
        "BatchHandler",
        "Capabilities",
        "Handler",
        "LazyPublish",
        "Producer",
        "Scheduler",
        "SnapshotExchange",
        "Transport",
    ],
    "dsr.values": [
        "ValueType",
        "coerce",
        "from_json",
        "from_wire",
        "infer_type",
        "to_json",
        "to_wire",
        "values_equal",
    ],
    "dsr.wire": [
        "Message",
        "MsgKind",
        "VERSION",
        "decode",
        "encode",
        "encode_deltas",
        "encode_ops",
        "wire_attribute",
    ],
    "dsr.world": ["dump_world", "load_world", "packaged_worlds", "parse_world", "save_world"],
    "dsr.zenoh": [
        "GraphKeys",
        "ZenohSettings",
        "ZenohSetupError",
        "ZenohTransport",
        "check_graph_name",
        "open_session",
    ],
    "dsr.zenoh.framing": ["BATCH", "FrameRejected", "SINGLE", "frame", "message_sender", "unframe"],
    "dsr.zenoh.keys": ["DEFAULT_PREFIX", "GraphKeys", "check_graph_name", "last_agent"],
    "dsr.zenoh.sender": ["INLINE_BURST", "INLINE_RATE_HZ", "MAX_BATCH_BYTES", "Producer", "Sender"],
    "dsr.zenoh.session": [
        "DEFAULT_RENDEZVOUS",
        "ENV_VARIABLES",
        "ZenohSettings",
        "ZenohSetupError",
        "close_before_exit",
        "env_layer",
        "open_session",
    ],
    "dsr.zenoh.streams": ["Frame", "StreamReader", "StreamWriter", "stream_key"],
    "dsr.zenoh.testing": ["ZenohNetwork", "free_port", "loopback_settings", "wait_until"],
    "dsr.zenoh.transport": ["MAX_PAYLOAD_BYTES", "ZenohTransport"],
    "hw": ["HardwareUnavailable"],
    "hw.camera": ["D415_1280", "D415_640", "Intrinsics", "deproject"],
    "hw.interfaces": ["ArmDriver", "RGBDSource"],
    "hw.kinova": ["KinovaArm", "feedback_angles", "tool_pose_from_feedback"],
    "hw.markers": ["FAMILIES", "opencv", "tag_dictionary"],
    "hw.realsense": ["RealSenseCamera"],
    "pydsr": ["Attribute", "DSRGraph", "Edge", "Node", "inner_api", "rt_api", "signals"],
    "pydsr.signals": [
        "DELETE_EDGE",
        "DELETE_NODE",
        "SignalSource",
        "UPDATE_EDGE",
        "UPDATE_EDGE_ATTR",
        "UPDATE_NODE",
        "UPDATE_NODE_ATTR",
        "connect",
    ],
    "sim": [],
    "sim.arm": ["SimulatedGen3"],
    "sim.bullet": ["BulletWorld", "matrix_from_bullet", "matrix_to_bullet", "pybullet_module"],
    "sim.camera": ["RGBD", "gl_projection", "linear_depth", "render", "view_matrix"],
    "sim.handler": ["Body", "SimulationHandler"],
    "sim.kinova": ["KinovaGen3", "dh_forward", "gen3_urdf", "load_kinematics"],
    "sim.layouts": ["HAND_EYE", "TOP_TOOL", "random_layout", "scene_centre"],
    "sim.models": ["Model", "ModelError", "load_models"],
    "sim.sensor_noise": ["D415Noise"],
    "sim.tags": ["cache_dir", "tag_face_image", "tagged_box_obj", "tagged_cube_obj"],
    "sim.truth": ["TruthWorld"],
    "sim.wrist_camera": ["SimulatedWristCamera"],
}


def _public_modules() -> list[str]:
    out = []
    for pkg in PACKAGES:
        out.append(pkg)
        for info in pkgutil.walk_packages(importlib.import_module(pkg).__path__, pkg + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                out.append(info.name)
    return sorted(out)


def test_the_pinned_modules_are_the_public_modules() -> None:
    assert sorted(EXPORTS) == _public_modules()


@pytest.mark.parametrize("name", sorted(EXPORTS))
def test_a_public_module_exports_exactly_its_pinned_names(name: str) -> None:
    module = importlib.import_module(name)
    assert sorted(module.__all__) == EXPORTS[name]
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
