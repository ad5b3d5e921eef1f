"""The replication wire format: msgpack messages carrying operations (deltas) and digests.

A message is ``[VERSION, kind, sender, codebook, body]``. Operations travel in a compact form:
attribute names from the packaged codebook as small integers (others as strings), float32
values as 4 raw bytes, vectors as raw little-endian bytes, and attribute writes that share a
stamp grouped under one element. Decoding validates every field; anything malformed raises
:class:`MalformedMessage` and nothing of the message is applied.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from enum import IntEnum
from typing import Any

import msgpack
import numpy as np

from dsr._admit import cut
from dsr._core import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N, N_BUCKETS, Op, _new_tuple
from dsr.errors import AttributeTypeError, MalformedMessage
from dsr.model import Attribute
from dsr.registry import Registry
from dsr.values import ValueType, from_wire, to_wire

__all__ = [
    "VERSION", "Message", "MsgKind", "decode", "encode", "encode_deltas", "encode_ops",
    "wire_attribute",
]

VERSION = 1
MAX_MESSAGE_BYTES = 256 * 1024 * 1024
_U64 = 1 << 64
_U32 = 1 << 32


class MsgKind(IntEnum):
    DELTA = 0
    DIGEST = 1
    SYNC = 2
    SNAPSHOT = 3
    DELTAS = 4  # several deltas of one sender, coalesced: one update each, in order
    HELLO = 5  # "does what I publish reach you?" (body: a nonce), broadcast like a delta
    HELLO_ACK = 6  # "it does": the HELLO's nonce, sent back to its sender alone


class Message:
    """A decoded message: ``ops`` for DELTA and SYNC, ``digest`` for DIGEST, ``request`` (the
    buckets the sender wants back) for SYNC, ``nonce`` for HELLO and HELLO_ACK."""

    __slots__ = ("columns", "digest", "groups", "kind", "nonce", "ops", "request", "sender")

    def __init__(
        self,
        kind: MsgKind,
        sender: int,
        ops: list[Op] | None = None,
        digest: list[int] | None = None,
        request: list[int] | None = None,
    ) -> None:
        self.kind = kind
        self.sender = sender
        self.ops = ops or []
        self.digest = digest
        self.request = request
        self.columns: dict[str, list[Any]] | None = None
        self.groups: list[list[Op]] | None = None  # DELTAS: the ops of each update
        self.nonce = 0


# --- encoding --------------------------------------------------------------------------------


def _attr_field(name: str, reg: Registry) -> int | str:
    code = reg.attribute_codes.get(name)
    return name if code is None else code


def _attr_quad(name: str, a: Attribute, reg: Registry) -> list[Any]:
    val = None if a.value is None else to_wire(a.type, a.value)
    return [_attr_field(name, reg), int(a.type), val, None if a.timestamp == a.hlc else a.timestamp]


def encode_ops(ops: Iterable[Op], reg: Registry) -> list[Any]:
    """Wire form of parsed ops, grouping consecutive attribute writes with one element+stamp."""
    out: list[Any] = []
    last_group: list[Any] | None = None
    last_sig: tuple[Any, ...] | None = None
    for op in ops:
        kind = op[0]
        if kind in (KIND_A, KIND_B):
            a: Attribute = op[3]
            sig = (kind, op[1], a.hlc, a.agent_id)
            if sig == last_sig and last_group is not None:
                last_group.extend(_attr_quad(op[2], a, reg))
                continue
            quads = _attr_quad(op[2], a, reg)
            if kind == KIND_A:
                entry = [KIND_A, op[1], a.hlc, a.agent_id, quads]
            else:
                fr, to, ty = op[1]
                entry = [KIND_B, fr, to, ty, a.hlc, a.agent_id, quads]
            out.append(entry)
            last_group, last_sig = quads, sig
            continue
        last_group = last_sig = None
        if kind in (KIND_N, KIND_G):
            out.append(list(op))
        elif kind == KIND_E:
            fr, to, ty = op[1]
            out.append([KIND_E, fr, to, ty, op[2], op[3], op[4]])
    return out


_packers = threading.local()


def encode(kind: MsgKind, sender: int, reg: Registry, body: Any) -> bytes:
    # one Packer per thread: packb() makes (and frees) a Packer and its buffer every call
    try:
        packer = _packers.p
    except AttributeError:
        packer = _packers.p = msgpack.Packer(use_bin_type=True)
    out: bytes = packer.pack([VERSION, int(kind), sender, reg.codebook_id, body])
    return out


def encode_deltas(groups: list[list[Op]], sender: int, reg: Registry) -> bytes:
    """One message for several updates (each a list of ops): a DELTA for one, else DELTAS,
    which the receiver applies update by update (one change event each, as if separate)."""
    if len(groups) == 1:
        return encode(MsgKind.DELTA, sender, reg, encode_ops(groups[0], reg))
    return encode(MsgKind.DELTAS, sender, reg, [encode_ops(g, reg) for g in groups])


# --- decoding --------------------------------------------------------------------------------


def _u64(x: Any, what: str) -> int:
    if type(x) is not int or not 0 <= x < _U64:
        raise MalformedMessage(f"{what} must be an unsigned 64-bit int, got {cut(x)}")
    return x


def _agent(x: Any) -> int:
    if type(x) is not int or not 0 <= x < _U32:
        raise MalformedMessage(f"agent id must be an unsigned 32-bit int, got {cut(x)}")
    return x


MAX_NAME = 1024


def _name(x: Any, what: str) -> str:
    if type(x) is not str or not x or len(x) > MAX_NAME:
        raise MalformedMessage(
            f"{what} must be a non-empty string of at most {MAX_NAME} characters, got {cut(x)}")
    return x


_TAGS = list(ValueType)
_KINDS = {int(k): k for k in MsgKind}
_INT_RANGES = {1: (-(2**31), 2**31), 6: (0, 2**32), 7: (0, 2**64)}


def wire_attribute(tag: Any, raw: Any, ts: Any, hlc: int, agent: int, name: str,
                   where: str = "attribute") -> Attribute:
    """One attribute from its wire fields (deltas and snapshots alike); MalformedMessage if
    the tag, value or timestamp is bad (the message names ``where`` and ``name``). RT poses and
    ints, the bulk of traffic, skip the general coercion."""
    if type(tag) is not int or not 0 <= tag <= 13:
        raise MalformedMessage(f"{where} {cut(name)}: bad type tag {cut(tag)}")
    if ts is None:
        ts = hlc
    elif type(ts) is not int or not 0 <= ts < _U64:
        raise MalformedMessage(f"{where} {cut(name)}: bad timestamp {cut(ts)}")
    rt = type(raw)
    if raw is None:
        value = None
    elif tag == 3 and rt is bytes and not len(raw) % 4:
        value = np.frombuffer(raw, dtype=np.float32)
    elif rt is int and tag in _INT_RANGES and _INT_RANGES[tag][0] <= raw < _INT_RANGES[tag][1]:
        value = raw
    else:
        try:
            value = from_wire(tag, raw)
        except AttributeTypeError as exc:
            raise MalformedMessage(f"{where} {cut(name)}: {str(exc)[:200]}") from None
    # skips the NamedTuple's Python-level __new__ (it was a tenth of a reader's time)
    return _new_tuple(Attribute, (value, _TAGS[tag], ts, agent, hlc))


def _attrs(
    quads: Any, hlc: int, agent: int, reg: Registry, kind: int, elem: Any, out: list[Op]
) -> None:
    if type(quads) is not list or not quads or len(quads) % 4:
        raise MalformedMessage("attribute group must be a non-empty list of 4-tuples")
    codes = reg.code_names
    for i in range(0, len(quads), 4):
        attr, tag, raw, ts = quads[i : i + 4]
        if type(attr) is int:
            if not 0 <= attr < len(codes):
                raise MalformedMessage(f"unknown attribute code {attr}")
            name = codes[attr]
        else:
            name = _name(attr, "attribute name")
        out.append((kind, elem, name,
                    wire_attribute(tag, raw, ts, hlc, agent, name)))


def _ops(body: Any, reg: Registry) -> list[Op]:
    if type(body) is not list:
        raise MalformedMessage("operations must be a list")
    out: list[Op] = []
    for raw in body:
        if type(raw) is not list or not raw:
            raise MalformedMessage(f"operation must be a non-empty list, got {type(raw).__name__}")
        kind = raw[0]
        n = len(raw)
        if kind == KIND_A and n == 5:
            nid = _u64(raw[1], "node id")
            hlc = _u64(raw[2], "hlc")
            _attrs(raw[4], hlc, _agent(raw[3]), reg, KIND_A, nid, out)
        elif kind == KIND_B and n == 7:
            key = (_u64(raw[1], "edge from"), _u64(raw[2], "edge to"), _name(raw[3], "edge type"))
            hlc = _u64(raw[4], "hlc")
            _attrs(raw[6], hlc, _agent(raw[5]), reg, KIND_B, key, out)
        elif kind == KIND_N and n == 7:
            out.append(
                (
                    KIND_N,
                    _u64(raw[1], "node id"),
                    _name(raw[2], "node name"),
                    _name(raw[3], "node type"),
                    _agent(raw[4]),
                    _u64(raw[5], "hlc"),
                    _agent(raw[6]),
                )
            )
        elif kind == KIND_G and n == 4:
            out.append((KIND_G, _u64(raw[1], "node id"), _u64(raw[2], "hlc"), _agent(raw[3])))
        elif kind == KIND_E and n == 7:
            key = (_u64(raw[1], "edge from"), _u64(raw[2], "edge to"), _name(raw[3], "edge type"))
            if type(raw[4]) is not bool:
                raise MalformedMessage("edge liveness must be a bool")
            out.append((KIND_E, key, raw[4], _u64(raw[5], "hlc"), _agent(raw[6])))
        else:
            raise MalformedMessage(f"unknown operation kind {cut(kind)} with {n} fields")
    return out


def decode(payload: bytes, reg: Registry) -> Message:
    """Decode and validate a message; raises MalformedMessage."""
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MalformedMessage(f"a message is bytes, got {type(payload).__name__}")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise MalformedMessage(f"message of {len(payload)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        top = msgpack.unpackb(payload, raw=False, use_list=True, strict_map_key=True)
    except msgpack.StackError:
        raise MalformedMessage("not a message: nested too deeply") from None
    except UnicodeDecodeError:
        raise MalformedMessage("not a message: a string that is not UTF-8") from None
    except Exception as exc:  # msgpack raises several unrelated types
        raise MalformedMessage(
            f"not msgpack: {type(exc).__name__}: {str(exc)[:200] or 'no detail'}") from None
    if type(top) is not list or len(top) != 5:
        raise MalformedMessage("a message is a 5-element list")
    version, kind, sender, codebook, body = top
    if version != VERSION:
        raise MalformedMessage(f"wire version {cut(version)}, this replica speaks {VERSION}")
    sender = _agent(sender)
    if codebook != reg.codebook_id:
        raise MalformedMessage(
            f"agent {sender} uses another attribute codebook ({cut(codebook)}); "
            "all agents of a graph must run the same dsr data files"
        )
    mk = _KINDS.get(kind) if type(kind) is int else None
    if mk is None:
        raise MalformedMessage(f"unknown message kind {cut(kind)}")
    if mk == MsgKind.DELTA:
        return Message(mk, sender, ops=_ops(body, reg))
    if mk == MsgKind.DELTAS:
        if type(body) is not list or not body:
            raise MalformedMessage("coalesced deltas must be a non-empty list")
        msg = Message(mk, sender)
        msg.groups = [_ops(b, reg) for b in body]
        return msg
    if mk == MsgKind.DIGEST:
        if type(body) is not bytes or len(body) != 8 * N_BUCKETS:
            raise MalformedMessage(f"a digest is {8 * N_BUCKETS} bytes")
        digest = [int.from_bytes(body[i : i + 8], "little") for i in range(0, len(body), 8)]
        return Message(mk, sender, digest=digest)
    if mk == MsgKind.HELLO or mk == MsgKind.HELLO_ACK:
        if type(body) is not int or not 0 <= body < 2**63:
            raise MalformedMessage(f"a {mk.name} carries a nonce in [0, 2^63)")
        msg = Message(mk, sender)
        msg.nonce = body
        return msg
    if mk == MsgKind.SNAPSHOT:
        from dsr._snapshot import decode_columns

        msg = Message(mk, sender)
        msg.columns = decode_columns(body, reg)
        return msg
    if type(body) is not list or len(body) != 2:
        raise MalformedMessage("a sync body is [ops, request]")
    ops, req = body
    if req is not None and (
        type(req) is not list or any(type(b) is not int or not 0 <= b < N_BUCKETS for b in req)
    ):
        raise MalformedMessage("a sync request is a list of bucket numbers")
    return Message(mk, sender, ops=_ops(ops, reg), request=req)


def encode_digest(buckets: list[int]) -> bytes:
    return b"".join(b.to_bytes(8, "little") for b in buckets)
