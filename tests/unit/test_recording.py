"""Recordings (:mod:`dsr.recording`): what a replica received, read back at any instant.

A writer replica and a recording one meet on the in-memory hub; the recorder's transport is
tapped, so every message delivered to it is logged with a receive time from a fake clock
that the test steps, and a keyframe is taken now and then. Reading the file back must give,
at each instant, exactly the graph the recording replica held then (digests equal), and a
file cut short or damaged in the middle is read up to the damage, never raising past it.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dsr import Graph
from dsr.foxglove import rt_frames
from dsr.recording import MESSAGES, SCENE, SNAPSHOTS, TF, Recorder, Recording, RecordingError
from dsr.rtmath import rotation_from_euler
from tests.recordings import middle_of_a_chunk_of
from tests.recordings import scripted as _record

pytest.importorskip("mcap")
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms


def test_the_graph_at_every_instant_is_the_recording_replicas(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path)
    with Recording(path) as rec:
        assert rec.damaged is None and rec.graph == "rec"
        assert len(rec.keyframes) == 1 + 60 // 15
        for t, digest in digests.items():
            assert rec.graph_at(t).state_digest() == digest, t
        assert rec.graph_at().state_digest() == list(digests.values())[-1]
        assert rec.start_ns == rec.keyframes[0]
        with pytest.raises(RecordingError, match="before the recording's first snapshot"):
            rec.graph_at(rec.start_ns - 1)


def test_changes_between_two_instants_are_the_events_of_those_messages(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path)
    times = sorted(digests)
    with Recording(path) as rec:
        t0, t1 = times[10], times[30]
        g = rec.graph_at(t0)
        events = list(rec.changes(t0, t1))
        assert events and all(t0 < t <= t1 for t, _ev in events)
        assert sorted({t for t, _ in events}) == [t for t in times if t0 < t <= t1]
        for _t, data in rec.messages(t0, t1):
            g.receive(data)
        assert g.state_digest() == digests[t1]


def test_a_recording_opens_with_the_mcap_reader_of_any_tool(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "g.mcap"
    _record(path, steps=10)
    with open(path, "rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        assert topics == {MESSAGES, SNAPSHOTS, TF, SCENE}
        assert reader.get_header().profile == "cortex"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["cortex"]["graph"] == "rec"


def _decoded(path: Path) -> list[tuple[str, str, int, Any]]:
    """(topic, schema name, log time, message) of every Foxglove message, read as a tool
    outside the project reads them (the mcap reader with the protobuf decoder)."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        topics = [c.topic for c in summary.channels.values() if c.message_encoding == "protobuf"]
        return [
            (channel.topic, schema.name, message.log_time, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics)
            if schema is not None
        ]


def test_the_foxglove_transforms_are_the_rt_tree_as_the_graph_had_it(tmp_path: Path) -> None:
    """Each ``/tf`` message holds, at its log time, the poses the recorded graph then had
    (metres and a unit quaternion for the graph's millimetres and XYZ Euler angles); each
    ``/scene`` names the frames of the tree."""
    path = tmp_path / "g.mcap"
    _record(path, steps=40, keyframe_every=10)
    msgs = _decoded(path)
    schemas = {(topic, name) for topic, name, _t, _m in msgs}
    assert schemas == {(TF, "foxglove.FrameTransforms"), (SCENE, "foxglove.SceneUpdate")}
    with Recording(path) as rec:
        checked = 0
        for topic, _name, t, m in msgs:
            g = rec.graph_at(t)
            frames = {(p, c): (tr, r) for p, c, tr, r in rt_frames(g).values()}
            if topic == SCENE:
                names = {e.id for e in m.entities}
                assert not m.entities or names == {n for pc in frames for n in pc}
                continue
            assert m.transforms
            # (the package's own class reads it alike: the schema in the file is its own)
            own = FrameTransforms.FromString(m.SerializeToString())
            assert [(f.parent_frame_id, f.child_frame_id) for f in own.transforms] == [
                (f.parent_frame_id, f.child_frame_id) for f in m.transforms
            ]
            for f in m.transforms:
                assert f.timestamp.seconds * 10**9 + f.timestamp.nanos == t
                tr, r = frames[(f.parent_frame_id, f.child_frame_id)]
                got = [f.translation.x, f.translation.y, f.translation.z]
                assert np.allclose(got, np.asarray(tr) / 1000.0, atol=1e-9)
                q = f.rotation
                rot = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
                assert np.allclose(rot, rotation_from_euler(r), atol=1e-6)
                checked += 1
        assert checked > 40


def test_camera_frames_are_foxglove_images(tmp_path: Path) -> None:
    path = tmp_path / "img.mcap"
    rec = Recorder(path, "img")
    g = Graph(1)
    g.insert_node("root", "world")
    rec.keyframe(g.snapshot())
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    depth = np.arange(24, dtype=np.uint16).reshape(4, 6) * 100
    rec.frame("camera", {"rgb": rgb, "depth": depth, "k": np.eye(3)}, 123_000_000_007)
    rec.close()
    rec.frame("camera2", {"rgb": rgb}, 1)  # (a frame still in flight once closed: dropped)
    got = {topic: m for topic, _name, _t, m in _decoded(path)}
    assert set(got) == {"/camera/rgb", "/camera/depth"}  # (the 3x3 float matrix is no image)
    im = got["/camera/rgb"]
    assert (im.encoding, im.width, im.height, im.step, im.frame_id) == ("rgb8", 6, 4, 18, "camera")
    assert im.data == rgb.tobytes() and im.timestamp.nanos == 7 and im.timestamp.seconds == 123
    d = got["/camera/depth"]
    assert (d.encoding, d.step) == ("16UC1", 12)
    assert np.array_equal(np.frombuffer(d.data, "<u2").reshape(4, 6), depth)


def test_a_recording_cut_short_is_read_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path, steps=200, keyframe_every=50, chunk_bytes=4096)  # (many chunks)
    whole = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) * 2 // 3])  # (a crash: no summary, a chunk cut)
    with Recording(cut) as rec:
        assert rec.damaged is not None
        end = rec.end_ns
        assert min(digests) <= end < max(digests)
        # what it holds up to the cut is the replica's state then
        held = [t for t in digests if t <= end]
        assert rec.graph_at(held[-1]).state_digest() == digests[held[-1]]


def test_random_bytes_in_the_middle_are_a_warning_not_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "g.mcap"
    digests = _record(path, steps=200, keyframe_every=50, chunk_bytes=4096)
    data = bytearray(path.read_bytes())
    mid = middle_of_a_chunk_of(path, MESSAGES)
    data[mid : mid + 64] = random.Random(1).randbytes(64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with Recording(path) as whole:
        n = len(list(whole.messages()))
    with Recording(bad) as rec:
        got = list(rec.messages())  # (through every chunk: the damaged one stops it)
        assert rec.damaged is not None and len(got) < n
        assert got == [m for m in got if m[0] <= got[-1][0]]
        assert rec.graph_at(rec.end_ns).state_digest() in digests.values()


def test_what_is_not_a_recording_is_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="no recording"):
        Recording(tmp_path / "none.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match="not a readable MCAP recording"):
        Recording(junk)


def test_a_full_disk_ends_the_recording_with_a_reason_not_a_crash() -> None:
    """Writing fails (``/dev/full``: every write is ENOSPC): the recorder stops writing, says
    why and calls its ``on_fail``; nothing raises into the transport that hands it messages."""
    failed: list[bool] = []
    rec = Recorder(Path("/dev/full"), "full", chunk_bytes=4096, on_fail=lambda: failed.append(True))
    for i in range(2000):
        rec.message(random.Random(i).randbytes(64))
    rec.close()
    rec.close()
    assert failed == [True] and rec.failed is not None and "No space left" in rec.failed
    assert rec.messages < 2000
