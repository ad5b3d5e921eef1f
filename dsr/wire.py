"""The replication wire format: msgpack messages carrying operations (deltas) and digests.

A message is ``[VERSION, kind, sender, codebook, body]``. Operations travel in a compact form:
attribute names from the packaged codebook as small integers (others as strings), float32
values as 4 raw bytes, vectors as raw little-endian bytes, and attribute writes that share a
stamp grouped under one element. Decoding validates every field; anything malformed raises
:class:`MalformedMessage` and nothing of the message is applied.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from enum import IntEnum
from typing import Any, NamedTuple

import msgpack
import numpy as np

from dsr._admit import cut
from dsr._digest import N_BUCKETS
from dsr._fields import agent_field, name_field, u64_field, wire_attribute
from dsr._ops import (
    KIND_A,
    KIND_B,
    KIND_E,
    KIND_G,
    KIND_N,
    EdgeAttrOp,
    EdgeOp,
    GraveOp,
    NodeAttrOp,
    NodeOp,
    Op,
    new_op,
)
from dsr._snapshot import decode_columns
from dsr.errors import MalformedMessage
from dsr.model import Attribute
from dsr.registry import Registry
from dsr.values import to_wire

__all__ = [
    "VERSION",
    "Ask",
    "Message",
    "MsgKind",
    "Scope",
    "decode",
    "encode",
    "encode_ask",
    "encode_deltas",
    "encode_digest",
    "encode_ops",
    "encode_replay",
    "pack_bits",
    "pack_hashes",
    "unpack_bits",
    "unpack_hashes",
    "wire_attribute",
]

VERSION = 1
MAX_MESSAGE_BYTES = 256 * 1024 * 1024


class MsgKind(IntEnum):
    DELTA = 0
    DIGEST = 1
    SYNC = 2
    SNAPSHOT = 3
    DELTAS = 4  # several deltas of one sender, coalesced: one update each, in order
    HELLO = 5  # "does what I publish reach you?" (body: a nonce), broadcast like a delta
    HELLO_ACK = 6  # "it does": the HELLO's nonce, sent back to its sender alone
    SUMMARY = 7  # anti-entropy: the hashes of one's entries in the buckets that differ
    GRAVES = 8  # the grave epochs one holds alike (dsr._graves), broadcast each tick
    LEAVE = 9  # "I close, and hold nothing any more" (no body): no longer a member
    REPLAY = 10  # one's own writes of a silence, again, to a peer heard again: [ops, last]


MAX_REPORT_EPOCHS = 100_000
MAX_SUMMARY_HASHES = 1 << 22
"""At most this many entry hashes in one SUMMARY (32 MiB of them)."""


Scope = tuple[bool, list[int]] | None
"""Which node groups of a bucket a summary covers: None, all of them; ``(False, groups)``,
those; ``(True, groups)``, all but those."""


class Ask(NamedTuple):
    """A summary's question: the hashes of the sender's entries in the ``scopes`` (None: all
    whole) of ``buckets``; answered by the entries the receiver holds beyond them and a bitmap
    of which of them it holds, under ``nonce``. ``mark``: the digest it answers (its sender's
    mark, echoed), on the first summary of an exchange."""

    nonce: int
    mark: int | None
    buckets: list[int]
    hashes: list[int]
    scopes: list[Scope] | None


class Message:
    """A decoded message: ``ops`` for DELTA, REPLAY, SYNC and SUMMARY, ``digest`` for DIGEST,
    ``nonce`` for HELLO and HELLO_ACK (and the sender's mark for DIGEST, and ``offered``,
    the scopes it offers, if any); for SUMMARY, ``ask`` (an :class:`Ask`, or None) and
    ``answer`` (None, or the nonce of the ask it answers and a bitmap over its hashes: which
    of them the sender holds); for REPLAY, ``last`` (the replay ends with it)."""

    __slots__ = (
        "answer",
        "ask",
        "columns",
        "digest",
        "groups",
        "kind",
        "last",
        "nonce",
        "offered",
        "ops",
        "report",
        "sender",
    )

    def __init__(
        self,
        kind: MsgKind,
        sender: int,
        ops: list[Op] | None = None,
        digest: list[int] | None = None,
    ) -> None:
        self.kind = kind
        self.sender = sender
        self.ops = ops or []
        self.digest = digest
        self.ask: Ask | None = None  # SUMMARY
        self.answer: tuple[int, bytes] | None = None  # SUMMARY
        self.report: tuple[int, dict[int, tuple[int, int, bool]]] | None = None  # GRAVES
        self.columns: dict[str, list[Any]] | None = None
        self.groups: list[list[Op]] | None = None  # DELTAS: the ops of each update
        # DIGEST: per bucket, the groups its sender changed since it last agreed on it with
        # the receiver (None: it sums up the whole bucket); buckets absent: not offered
        self.offered: dict[int, list[int] | None] | None = None
        self.nonce = 0
        self.last = False  # REPLAY: the replay ends with this message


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
    o: Any  # (by its kind, the fields are unpacked by position: the writer's hot path)
    for o in ops:
        kind = o[0]
        if kind in (KIND_A, KIND_B):
            _, elem, name, a = o
            sig = (kind, elem, a.hlc, a.agent_id)
            if sig == last_sig and last_group is not None:
                last_group.extend(_attr_quad(name, a, reg))
                continue
            quads = _attr_quad(name, a, reg)
            entry: list[Any]
            if kind == KIND_A:
                entry = [KIND_A, elem, a.hlc, a.agent_id, quads]
            else:
                fr, to, ty = elem
                entry = [KIND_B, fr, to, ty, a.hlc, a.agent_id, quads]
            out.append(entry)
            last_group, last_sig = quads, sig
            continue
        last_group = last_sig = None
        if kind in (KIND_N, KIND_G):
            out.append(list(o))
        elif kind == KIND_E:
            _, (fr, to, ty), alive, hlc, agent = o
            out.append([KIND_E, fr, to, ty, alive, hlc, agent])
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


def encode_replay(ops: list[Op], last: bool, sender: int, reg: Registry) -> bytes:
    """A REPLAY: ``ops``, the sender's own writes of a silence, sent again to one peer (one
    update; checked as a delta is); ``last``: the replay ends here (it may carry no ops)."""
    return encode(MsgKind.REPLAY, sender, reg, [encode_ops(ops, reg), last])


# --- decoding --------------------------------------------------------------------------------


_KINDS = {int(k): k for k in MsgKind}


def _attrs(
    quads: Any, hlc: int, agent: int, reg: Registry, kind: int, elem: Any, out: list[Op]
) -> None:
    cls: type[NodeAttrOp | EdgeAttrOp] = NodeAttrOp if kind == KIND_A else EdgeAttrOp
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
            name = name_field(attr, "attribute name")
        out.append(new_op(cls, (kind, elem, name, wire_attribute(tag, raw, ts, hlc, agent, name))))


def _edge_key(raw: list[Any]) -> tuple[int, int, str]:
    return (
        u64_field(raw[1], "edge from"),
        u64_field(raw[2], "edge to"),
        name_field(raw[3], "edge type"),
    )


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
            nid = u64_field(raw[1], "node id")
            hlc = u64_field(raw[2], "hlc")
            _attrs(raw[4], hlc, agent_field(raw[3]), reg, KIND_A, nid, out)
        elif kind == KIND_B and n == 7:
            key = _edge_key(raw)
            hlc = u64_field(raw[4], "hlc")
            _attrs(raw[6], hlc, agent_field(raw[5]), reg, KIND_B, key, out)
        elif kind == KIND_N and n == 7:
            out.append(
                new_op(
                    NodeOp,
                    (
                        KIND_N,
                        u64_field(raw[1], "node id"),
                        name_field(raw[2], "node name"),
                        name_field(raw[3], "node type"),
                        agent_field(raw[4]),
                        u64_field(raw[5], "hlc"),
                        agent_field(raw[6]),
                    ),
                )
            )
        elif kind == KIND_G and n == 4:
            out.append(
                new_op(
                    GraveOp,
                    (
                        KIND_G,
                        u64_field(raw[1], "node id"),
                        u64_field(raw[2], "hlc"),
                        agent_field(raw[3]),
                    ),
                )
            )
        elif kind == KIND_E and n == 7:
            key = _edge_key(raw)
            if type(raw[4]) is not bool:
                raise MalformedMessage("edge liveness must be a bool")
            out.append(
                new_op(EdgeOp, (KIND_E, key, raw[4], u64_field(raw[5], "hlc"), agent_field(raw[6])))
            )
        else:
            raise MalformedMessage(f"unknown operation kind {cut(kind)} with {n} fields")
    return out


def _unpack(payload: bytes) -> Any:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MalformedMessage(f"a message is bytes, got {type(payload).__name__}")
    if len(payload) > MAX_MESSAGE_BYTES:
        raise MalformedMessage(f"message of {len(payload)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        return msgpack.unpackb(payload, raw=False, use_list=True, strict_map_key=True)
    except msgpack.StackError:
        raise MalformedMessage("not a message: nested too deeply") from None
    except UnicodeDecodeError:
        raise MalformedMessage("not a message: a string that is not UTF-8") from None
    except Exception as exc:  # noqa: BLE001 - msgpack raises several unrelated types
        raise MalformedMessage(
            f"not msgpack: {type(exc).__name__}: {str(exc)[:200] or 'no detail'}"
        ) from None


def decode(payload: bytes, reg: Registry) -> Message:
    """Decode and validate a message; raises MalformedMessage."""
    top = _unpack(payload)
    if type(top) is not list or len(top) != 5:
        raise MalformedMessage("a message is a 5-element list")
    version, kind, sender, codebook, body = top
    if version != VERSION:
        raise MalformedMessage(f"wire version {cut(version)}, this replica speaks {VERSION}")
    sender = agent_field(sender)
    if codebook != reg.codebook_id:
        raise MalformedMessage(
            f"agent {sender} uses another attribute codebook ({cut(codebook)}); "
            "all agents of a graph must run the same dsr data files"
        )
    mk = _KINDS.get(kind) if type(kind) is int else None
    if mk is None:
        raise MalformedMessage(f"unknown message kind {cut(kind)}")
    return _BODIES[mk](mk, sender, body, reg)


def _delta(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    return Message(mk, sender, ops=_ops(body, reg))


def _replay(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or len(body) != 2 or type(body[1]) is not bool:
        raise MalformedMessage("a replay body is [ops, last]")
    msg = Message(mk, sender, ops=_ops(body[0], reg))
    msg.last = body[1]
    return msg


def _deltas(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or not body:
        raise MalformedMessage("coalesced deltas must be a non-empty list")
    msg = Message(mk, sender)
    msg.groups = [_ops(b, reg) for b in body]
    return msg


def _digest(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or len(body) not in (2, 3):
        raise MalformedMessage("a digest body is [buckets, mark] or [buckets, mark, offered]")
    blob, mark = body[0], body[1]
    if type(blob) is not bytes or len(blob) != 8 * N_BUCKETS:
        raise MalformedMessage(f"a digest is {8 * N_BUCKETS} bytes")
    digest = [int.from_bytes(blob[i : i + 8], "little") for i in range(0, len(blob), 8)]
    msg = Message(mk, sender, digest=digest)
    msg.nonce = u64_field(mark, "digest mark")
    if len(body) == 3:
        msg.offered = _offered(body[2])
    return msg


def _offered(rows: Any) -> dict[int, list[int] | None]:
    """A digest's offered scopes: [[bucket, groups or None], ...], buckets ascending."""
    if type(rows) is not list or len(rows) > N_BUCKETS:
        raise MalformedMessage("a digest's offered scopes are a list of [bucket, groups]")
    out: dict[int, list[int] | None] = {}
    last, total = -1, 0
    for row in rows:
        if type(row) is not list or len(row) != 2:
            raise MalformedMessage("an offered scope is [bucket, groups or None]")
        b, groups = row
        if type(b) is not int or not last < b < N_BUCKETS:
            raise MalformedMessage("offered scopes name ascending bucket numbers")
        last = b
        if groups is None:
            out[b] = None
            continue
        if type(groups) is not list:
            raise MalformedMessage("an offered scope's groups are a list of node ids")
        total += len(groups)
        if total > MAX_SUMMARY_HASHES:
            raise MalformedMessage(f"a digest offers at most {MAX_SUMMARY_HASHES} groups")
        out[b] = [u64_field(g, "node id") for g in groups]
    return out


def _hello(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not int or not 0 <= body < 2**63:
        raise MalformedMessage(f"a {mk.name} carries a nonce in [0, 2^63)")
    msg = Message(mk, sender)
    msg.nonce = body
    return msg


def _snapshot(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    msg = Message(mk, sender)
    msg.columns = decode_columns(body, reg)
    return msg


def _sync(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or len(body) != 2 or body[1] is not None:
        raise MalformedMessage("a sync body is [ops, None]")
    return Message(mk, sender, ops=_ops(body[0], reg))


def _summary(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or len(body) != 3:
        raise MalformedMessage("a summary body is [ask, answer, ops]")
    ask, answer, ops = body
    msg = Message(mk, sender, ops=_ops(ops, reg))
    if ask is not None:
        msg.ask = _ask(ask)
    if answer is not None:
        if (
            type(answer) is not list
            or len(answer) != 2
            or type(answer[1]) is not bytes
            or len(answer[1]) > MAX_SUMMARY_HASHES // 8 + 1
        ):
            raise MalformedMessage("a summary's answer is [nonce, bitmap]")
        msg.answer = (u64_field(answer[0], "summary nonce"), answer[1])
    return msg


def _ask(ask: Any) -> Ask:
    if type(ask) is not list or len(ask) != 5:
        raise MalformedMessage("a summary's ask is [nonce, digest mark, buckets, hashes, scopes]")
    nonce, mark, buckets, hashes, scopes = ask
    if (
        type(buckets) is not list
        or (not buckets and mark is None)  # (none: "your digest of that mark is mine")
        or any(type(b) is not int or not 0 <= b < N_BUCKETS for b in buckets)
        or any(buckets[i] >= buckets[i + 1] for i in range(len(buckets) - 1))
    ):
        raise MalformedMessage("a summary names an ascending list of bucket numbers")
    if type(hashes) is not bytes or len(hashes) % 8 or len(hashes) > 8 * MAX_SUMMARY_HASHES:
        raise MalformedMessage(
            f"summary hashes are 8 bytes each, at most {MAX_SUMMARY_HASHES} of them"
        )
    out: list[Scope] | None = None
    if scopes is not None:
        if type(scopes) is not list or len(scopes) != len(buckets):
            raise MalformedMessage("a summary has one scope per bucket")
        out = []
        total = 0
        for sc in scopes:
            if sc is None:
                out.append(None)
                continue
            if type(sc) is not list or len(sc) != 2 or type(sc[0]) is not bool:
                raise MalformedMessage("a summary scope is None or [but, groups]")
            groups = sc[1]
            if type(groups) is not list:
                raise MalformedMessage("a summary scope's groups are a list of node ids")
            total += len(groups)
            if total > MAX_SUMMARY_HASHES:
                raise MalformedMessage(f"a summary names at most {MAX_SUMMARY_HASHES} groups")
            out.append((sc[0], [u64_field(g, "node id") for g in groups]))
    return Ask(
        u64_field(nonce, "summary nonce"),
        None if mark is None else u64_field(mark, "digest mark"),
        buckets,
        unpack_hashes(hashes),
        out,
    )


def _graves(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if type(body) is not list or len(body) != 2 or type(body[1]) is not list:
        raise MalformedMessage("a graves report is [hlc, [[epoch, xor, count, done], ...]]")
    hlc, rows = body
    if len(rows) > MAX_REPORT_EPOCHS:
        raise MalformedMessage(f"a graves report names at most {MAX_REPORT_EPOCHS} epochs")
    epochs: dict[int, tuple[int, int, bool]] = {}
    for row in rows:
        if type(row) is not list or len(row) != 4 or type(row[3]) is not bool:
            raise MalformedMessage("a graves report row is [epoch, xor, count, done]")
        e, x, n, done = row
        epochs[u64_field(e, "epoch")] = (u64_field(x, "xor"), u64_field(n, "count"), done)
    msg = Message(mk, sender)
    msg.report = (u64_field(hlc, "hlc"), epochs)
    return msg


def _leave(mk: MsgKind, sender: int, body: Any, reg: Registry) -> Message:
    if body is not None:
        raise MalformedMessage("a LEAVE has no body")
    return Message(mk, sender)


_BODIES: dict[MsgKind, Callable[[MsgKind, int, Any, Registry], Message]] = {
    MsgKind.DELTA: _delta,
    MsgKind.DELTAS: _deltas,
    MsgKind.DIGEST: _digest,
    MsgKind.HELLO: _hello,
    MsgKind.HELLO_ACK: _hello,
    MsgKind.SNAPSHOT: _snapshot,
    MsgKind.SYNC: _sync,
    MsgKind.SUMMARY: _summary,
    MsgKind.GRAVES: _graves,
    MsgKind.LEAVE: _leave,
    MsgKind.REPLAY: _replay,
}


def pack_hashes(hashes: list[int]) -> bytes:
    """64-bit entry hashes, 8 little-endian bytes each."""
    return np.asarray(hashes, dtype="<u8").tobytes()


def unpack_hashes(blob: bytes) -> list[int]:
    return np.frombuffer(blob, dtype="<u8").tolist()  # type: ignore[no-any-return]


def pack_bits(bits: list[bool]) -> bytes:
    """A bitmap, bit i of byte i // 8 (least significant first) for ``bits[i]``."""
    return np.packbits(np.asarray(bits, dtype=bool), bitorder="little").tobytes()


def unpack_bits(blob: bytes, n: int) -> list[bool] | None:
    """The first ``n`` bits of a bitmap; None when it is not ``ceil(n / 8)`` bytes long."""
    if len(blob) != (n + 7) // 8:
        return None
    bits = np.unpackbits(np.frombuffer(blob, dtype=np.uint8), bitorder="little")
    return bits[:n].astype(bool).tolist()  # type: ignore[no-any-return]


def encode_digest(
    buckets: list[int], mark: int, offered: dict[int, list[int] | None] | None = None
) -> list[Any]:
    """A DIGEST body: the buckets, the sender's mark (echoed by the summary answering it) and,
    if ``offered``, the sender's scopes of some buckets (:attr:`Message.offered`)."""
    body: list[Any] = [b"".join(b.to_bytes(8, "little") for b in buckets), mark]
    if offered is not None:
        body.append([[b, offered[b]] for b in sorted(offered)])
    return body


def encode_ask(ask: Ask) -> list[Any]:
    scopes = None if ask.scopes is None else [None if s is None else list(s) for s in ask.scopes]
    return [ask.nonce, ask.mark, ask.buckets, pack_hashes(ask.hashes), scopes]
