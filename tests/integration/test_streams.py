from __future__ import annotations

import numpy as np
import pytest

from dsr import DSRError, Graph
from dsr.zenoh.session import open_session
from dsr.zenoh.streams import StreamReader, StreamWriter, decode_frame, encode_frame
from dsr.zenoh.testing import free_port, loopback_settings, wait_until
from dsr.zenoh.transport import ZenohTransport


def test_frame_round_trip_is_exact_and_zero_copy() -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    depth = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64)
    raw = encode_frame(7, 123, {"rgb": rgb, "depth": depth})
    f = decode_frame(raw)
    assert f.seq == 7 and f.timestamp_ns == 123
    assert np.array_equal(f["rgb"], rgb) and np.array_equal(f["depth"], depth)
    assert f["depth"].base is not None and not f["depth"].flags.writeable
    with pytest.raises(DSRError):
        decode_frame(raw[:-10])
    with pytest.raises(DSRError):
        decode_frame(b"\xff\xff\xff\xff")


def test_a_hostile_frame_header_is_refused_as_malformed() -> None:
    """A frame comes from another process: its header is checked before numpy reads it."""
    import msgpack

    from dsr.zenoh.streams import _HDR

    bad = {
        "not a plain number": [["a", "|O8", [1]]],  # numpy cannot build objects from bytes
        "plain number": [["a", "<U4", [1]]],
        "unknown dtype": [["a", "nonsense", [1]]],
        "bad shape": [["a", "<f4", [-1]]],  # -1 would read the whole buffer
        "is not [name, dtype, shape]": [[1, "<f4", [1]]],
        "more than 64": [["a", "<f4", [1]]] * 65,
    }
    for why, meta in bad.items():
        header = msgpack.packb([1, 2, meta])
        with pytest.raises(DSRError, match=why.replace("[", r"\[").replace("]", r"\]")):
            decode_frame(_HDR.pack(len(header)) + header + bytes(64))
    header = msgpack.packb(["1", 2, []])
    with pytest.raises(DSRError, match="seq, timestamp, arrays"):
        decode_frame(_HDR.pack(len(header)) + header)


def test_rgbd_stream_between_two_sessions_with_metadata_in_the_graph() -> None:
    port = free_port()
    sa, sb = open_session(loopback_settings(port)), open_session(loopback_settings(port))
    try:
        ga = Graph(1, "cam", transport=ZenohTransport(sa, "cam"))
        gb = Graph(2, "cam", transport=ZenohTransport(sb, "cam"))
        cam = ga.insert_node("rgbd", "camera")
        w = StreamWriter(
            sa,
            ga,
            cam,
            "rgbd",
            meta={"stream_width": 640, "stream_height": 480, "stream_fx": 615.0},
            meta_every=0.0,
        )
        wait_until(
            lambda: (n := gb.find_node("camera")) is not None and n.get("stream_key") == w.key,
            10,
            "metadata",
        )
        r = StreamReader.of_node(sb, gb, "camera")
        rgb = np.full((480, 640, 3), 7, dtype=np.uint8)
        depth = np.full((480, 640), 650, dtype=np.uint16)

        def got() -> bool:
            w.publish({"rgb": rgb, "depth": depth})
            f = r.latest()
            return f is not None and bool(f["depth"][0, 0] == 650)

        wait_until(got, 10, "a frame at the reader")
        f = r.latest()
        assert f is not None and f["rgb"].shape == (480, 640, 3) and int(f["rgb"][1, 2, 0]) == 7
        wait_until(lambda: gb.get_attr("camera", "stream_frame_count", 0) >= 1, 10, "count")
        for _ in range(20):  # latest-only: a reader that does not read loses old frames
            last = w.publish({"rgb": rgb, "depth": depth})
        wait_until(lambda: (x := r.latest()) is not None and x.seq == last, 10, "the last frame")
        assert "stream_frame" not in str(gb.get_node("camera").attrs.get("cam_rgb"))
        with pytest.raises(DSRError, match="no stream_key"):
            StreamReader.of_node(sb, gb, gb.insert_node("rgbd", "other_cam"))
        r.close()
        w.close()
        ga.close()
        gb.close()
    finally:
        sa.close()
        sb.close()


def test_a_replica_far_behind_does_not_stall_its_session_and_catches_up() -> None:
    """A dispatcher that falls more than its channel behind loses the oldest deltas instead of
    blocking Zenoh's network thread: frames still arrive, and anti-entropy repairs the loss."""
    import threading

    port = free_port()
    sa, sb = open_session(loopback_settings(port)), open_session(loopback_settings(port))
    release = threading.Event()
    try:
        ta = ZenohTransport(sa, "busy")
        ga = Graph(1, "busy", transport=ta)
        tb = ZenohTransport(sb, "busy", inbox_size=20)
        gb = Graph(2, "busy", transport=tb)
        gb.start_anti_entropy(0.2)
        ga.insert_node("object", "o")
        wait_until(lambda: gb.has_node("o"), 10, "o at b")

        def busy() -> None:
            release.wait(20)

        tb.call_soon(busy)  # b's replica is busy from now on
        for i in range(200):  # far more messages than b's channel holds
            ga.set_attr("o", "pos_x", float(i))
            if i % 10 == 0:
                wait_until(lambda: not ta.sending, 5, "a's sender")
        cam = ga.insert_node("rgbd", "camera")
        w = StreamWriter(sa, ga, cam, "rgbd", meta={"stream_width": 4, "stream_height": 2})
        r = StreamReader(sb, w.key)
        frame = {"depth": np.full((2, 4), 650, dtype=np.uint16)}

        def got() -> bool:
            w.publish(frame)
            return r.latest() is not None

        wait_until(got, 10, "a frame while the replica is busy")
        release.set()
        wait_until(lambda: gb.get_attr("o", "pos_x", None) == 199.0, 15, "b caught up")
        wait_until(lambda: ga.state_digest() == gb.state_digest(), 15, "converged")
        w.close()
        r.close()
    finally:
        release.set()
        for s in (sa, sb):
            s.close()
