"""The fields of entries on the wire, decoded and checked (deltas and snapshots alike;
private). Every check raises MalformedMessage naming the field."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsr._admit import cut
from dsr._ops import new_op
from dsr.errors import AttributeTypeError, MalformedMessage
from dsr.model import Attribute
from dsr.values import ValueType, from_wire

__all__ = ["MAX_NAME", "U32", "U64", "agent_field", "name_field", "u64_field", "wire_attribute"]

U64 = 1 << 64
U32 = 1 << 32
_U64, _U32 = U64, U32


def u64_field(x: Any, what: str) -> int:
    if type(x) is not int or not 0 <= x < _U64:
        raise MalformedMessage(f"{what} must be an unsigned 64-bit int, got {cut(x)}")
    return x


def agent_field(x: Any) -> int:
    if type(x) is not int or not 0 <= x < _U32:
        raise MalformedMessage(f"agent id must be an unsigned 32-bit int, got {cut(x)}")
    return x


MAX_NAME = 1024


def name_field(x: Any, what: str) -> str:
    if type(x) is not str or not x or len(x) > MAX_NAME:
        raise MalformedMessage(
            f"{what} must be a non-empty string of at most {MAX_NAME} characters, got {cut(x)}"
        )
    return x


_TAGS = list(ValueType)
_INT_RANGES = {1: (-(2**31), 2**31), 6: (0, 2**32), 7: (0, 2**64)}


def wire_attribute(
    tag: Any, raw: Any, ts: Any, hlc: int, agent: int, name: str, where: str = "attribute"
) -> Attribute:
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
    return new_op(Attribute, (value, _TAGS[tag], ts, agent, hlc))
