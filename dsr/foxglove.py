"""The graph as the robotics tools see it: Foxglove's protobuf messages (``foxglove.*``).

A recording (:mod:`dsr.recording`) writes, beside the graph's own channels, what Foxglove or
Lichtblick open without knowing the graph: the RT tree as ``foxglove.FrameTransforms`` (one
transform per RT edge, parent frame the edge's origin, child its destination; metres and a
unit quaternion, converted from the graph's millimetres and intrinsic XYZ Euler angles), the
nodes of the tree as a ``foxglove.SceneUpdate`` (a labelled marker at each node's frame), and
camera streams as ``foxglove.RawImage`` (``rgb8`` colour, ``16UC1`` depth in millimetres).

This module builds the messages and their schemas (a serialized ``FileDescriptorSet``, as the
MCAP protobuf profile wants); it knows nothing of files. The message classes are
``foxglove-schemas-protobuf``'s (the ``record`` extra).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from dsr._posehist import quat_of_euler
from dsr.errors import DSRError
from dsr.graph import Graph
from dsr.model import EdgeKey
from dsr.rtmath import Array

__all__ = [
    "IMAGE",
    "SCENE",
    "SCHEMA_ENCODING",
    "TRANSFORMS",
    "FoxgloveMissing",
    "image",
    "image_array",
    "image_topic",
    "images",
    "rt_frames",
    "scene",
    "schema",
    "transforms",
]

TRANSFORMS = "foxglove.FrameTransforms"
SCENE = "foxglove.SceneUpdate"
IMAGE = "foxglove.RawImage"
SCHEMA_ENCODING = "protobuf"
RT = "RT"
MARKER_M = 0.02  # the marker of a node in the scene: a 2 cm sphere, its name above it
_IMAGE_ENCODINGS = {("uint8", 3): "rgb8", ("uint8", 1): "mono8", ("uint16", 1): "16UC1"}
_IMAGE_KINDS = {enc: kind for kind, enc in _IMAGE_ENCODINGS.items()}  # (read back)


class FoxgloveMissing(DSRError):
    """The Foxglove message packages are not installed."""


def _pb() -> Any:
    try:
        from foxglove_schemas_protobuf import (
            FrameTransforms_pb2,
            RawImage_pb2,
            SceneEntityDeletion_pb2,
            SceneUpdate_pb2,
        )
        from mcap_protobuf.schema import build_file_descriptor_set
    except ImportError:  # pragma: no cover - part of the record extra
        raise FoxgloveMissing(
            "Foxglove channels need foxglove-schemas-protobuf and mcap-protobuf-support: "
            "pip install -e '.[record]'"
        ) from None
    return (
        FrameTransforms_pb2,
        SceneUpdate_pb2,
        RawImage_pb2,
        build_file_descriptor_set,
        SceneEntityDeletion_pb2.SceneEntityDeletion,
    )


def _classes() -> dict[str, Any]:
    tf, sc, im, _b, _d = _pb()
    return {TRANSFORMS: tf.FrameTransforms, SCENE: sc.SceneUpdate, IMAGE: im.RawImage}


def schema(name: str) -> bytes:
    """The schema of message ``name`` (one of TRANSFORMS, SCENE, IMAGE): its serialized
    ``FileDescriptorSet``."""
    build = _pb()[3]
    return bytes(build(_classes()[name]).SerializeToString())


def _stamp(msg: Any, at_ns: int) -> None:
    msg.seconds, msg.nanos = divmod(int(at_ns), 1_000_000_000)


def rt_frames(g: Graph) -> dict[EdgeKey, tuple[str, str, Array, Array]]:
    """Every RT edge of ``g``: (parent name, child name, translation mm, Euler XYZ rad)."""
    out = {}
    for e in g.edges(RT):
        t, r = e.get("rt_translation"), e.get("rt_rotation_euler_xyz")
        if t is None or r is None:
            continue
        out[e.key] = (g.name_of(e.origin) or "", g.name_of(e.destination) or "", t, r)
    return out


def transforms(
    frames: Iterable[tuple[str, str, Array | Any, Array | Any]], at_ns: int
) -> bytes | None:
    """A ``foxglove.FrameTransforms`` of ``(parent, child, translation mm, Euler XYZ rad)``
    poses at ``at_ns`` (None: no pose)."""
    tf_pb = _pb()[0]
    msg = tf_pb.FrameTransforms()
    for parent, child, t, r in frames:
        f = msg.transforms.add()
        _stamp(f.timestamp, at_ns)
        f.parent_frame_id, f.child_frame_id = parent, child
        f.translation.x, f.translation.y, f.translation.z = (float(v) / 1000.0 for v in t)
        w, x, y, z = quat_of_euler(r)
        f.rotation.x, f.rotation.y, f.rotation.z, f.rotation.w = x, y, z, w
    return bytes(msg.SerializeToString()) if msg.transforms else None


def scene(g: Graph, at_ns: int, gone: Iterable[str] = (), *, whole: bool = True) -> bytes:
    """A ``foxglove.SceneUpdate``: with ``whole``, a marker for every node of the RT tree
    (the frames the transforms name), after deleting every entity; and the entities of the
    nodes ``gone`` deleted."""
    pb = _pb()
    sc_pb, deletion = pb[1], pb[4]
    msg = sc_pb.SceneUpdate()
    if whole:
        d = msg.deletions.add()
        _stamp(d.timestamp, at_ns)
        d.type = deletion.ALL
        names = {n for p, c, _t, _r in rt_frames(g).values() for n in (p, c)}
        for name in sorted(names):
            ent = msg.entities.add()
            _stamp(ent.timestamp, at_ns)
            ent.frame_id = ent.id = name
            sphere = ent.spheres.add()
            sphere.size.x = sphere.size.y = sphere.size.z = MARKER_M
            sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = 0.2, 0.6, 1.0, 1.0
            text = ent.texts.add()
            text.pose.position.z = MARKER_M
            text.billboard, text.font_size, text.text = True, 12.0, name
            text.color.r = text.color.g = text.color.b = text.color.a = 1.0
    for name in gone:
        d = msg.deletions.add()
        _stamp(d.timestamp, at_ns)
        d.type, d.id = deletion.MATCHING_ID, name
    return bytes(msg.SerializeToString())


def image_topic(node: str, array: str) -> str:
    return f"/{node}/{array}"


def image(frame_id: str, array: Array, at_ns: int) -> bytes | None:
    """A ``foxglove.RawImage`` of an (h, w[, c]) array (None: not an image Foxglove reads)."""
    im_pb = _pb()[2]
    channels = 1 if array.ndim == 2 else array.shape[2] if array.ndim == 3 else 0
    encoding = _IMAGE_ENCODINGS.get((str(array.dtype), channels))
    if encoding is None:
        return None
    msg = im_pb.RawImage()
    _stamp(msg.timestamp, at_ns)
    msg.frame_id = frame_id
    msg.height, msg.width = int(array.shape[0]), int(array.shape[1])
    msg.encoding = encoding
    msg.step = int(array.shape[1]) * channels * array.dtype.itemsize
    msg.data = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
    return bytes(msg.SerializeToString())


def image_array(data: bytes) -> tuple[int, str, Array]:
    """A serialized ``foxglove.RawImage`` read back: (stamp ns, frame id, the array: (h, w, 3)
    uint8 for rgb8, (h, w) uint8 or uint16 for mono8 and 16UC1). DSRError for another
    encoding, or a size that does not match."""
    im_pb = _pb()[2]
    msg = im_pb.RawImage.FromString(data)
    if msg.encoding not in _IMAGE_KINDS:
        raise DSRError(f"a RawImage in {msg.encoding!r}: this reads {sorted(_IMAGE_KINDS)}")
    dtype, ch = _IMAGE_KINDS[msg.encoding]
    dt = np.dtype(dtype).newbyteorder("<")
    h, w = int(msg.height), int(msg.width)
    if msg.step != w * ch * dt.itemsize or len(msg.data) != h * msg.step:
        raise DSRError(f"a {w}x{h} {msg.encoding} RawImage of {len(msg.data)} bytes")
    a = np.frombuffer(msg.data, dtype=dt).reshape((h, w, ch) if ch > 1 else (h, w))
    return msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos, msg.frame_id, a


def images(node: str, arrays: Mapping[str, Array], at_ns: int) -> list[tuple[str, bytes]]:
    """The ``(topic, RawImage)`` of each array of a stream frame that is an image."""
    out = []
    for name, a in arrays.items():
        data = image(node, a, at_ns)
        if data is not None:
            out.append((image_topic(node, name), data))
    return out
