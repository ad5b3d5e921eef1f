"""The 14 CORTEX attribute value types: their tags, Python forms, coercion and encodings.

Python forms (what a read returns):

=====  ===============  =========================================
tag    CORTEX type      Python value
=====  ===============  =========================================
0      string           ``str``
1      int32            ``int`` in [-2**31, 2**31)
2      float            ``float`` rounded to float32 precision
3      float vector     read-only ``numpy.ndarray`` float32, 1-D
4      bool             ``bool``
5      bytes            ``bytes``
6      uint32           ``int`` in [0, 2**32)
7      uint64           ``int`` in [0, 2**64)
8      double           ``float``
9      uint64 vector    read-only ``numpy.ndarray`` uint64, 1-D
10-13  vec2/3/4/6       read-only ``numpy.ndarray`` float32 of length 2/3/4/6
=====  ===============  =========================================

Coercion is explicit: ``coerce(tag, value)`` accepts the obvious widening conversions (an int
into a float attribute, a list into a vector) and refuses anything that would change the kind of
value (a bool into a float, a string into an int), raising :class:`AttributeTypeError`.
"""

from __future__ import annotations

import struct
from enum import IntEnum
from typing import Any

import numpy as np

from dsr.errors import AttributeTypeError

__all__ = [
    "ValueType",
    "coerce",
    "from_json",
    "from_wire",
    "infer_type",
    "to_json",
    "to_wire",
    "values_equal",
]


class ValueType(IntEnum):
    """CORTEX's attribute type tags (the integers are part of the file and wire formats)."""

    STRING = 0
    INT = 1
    FLOAT = 2
    FLOAT_VEC = 3
    BOOL = 4
    BYTES = 5
    UINT = 6
    UINT64 = 7
    DOUBLE = 8
    UINT64_VEC = 9
    VEC2 = 10
    VEC3 = 11
    VEC4 = 12
    VEC6 = 13


_BY_TAG = list(ValueType)
_FIXED_LEN = {ValueType.VEC2: 2, ValueType.VEC3: 3, ValueType.VEC4: 4, ValueType.VEC6: 6}
_F32_ARRAYS = frozenset({ValueType.FLOAT_VEC, *_FIXED_LEN})
_INT_RANGES = {
    ValueType.INT: (-(2**31), 2**31),
    ValueType.UINT: (0, 2**32),
    ValueType.UINT64: (0, 2**64),
}
_F32 = struct.Struct("<f")


def _f32(x: float) -> float:
    return float(np.float32(x))


def _frozen(arr: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    arr.setflags(write=False)
    return arr


def infer_type(value: object) -> ValueType:
    """The tag a Python value gets when its attribute name has no registered type.

    As in pydsr: ``int`` -> int32, ``float`` -> float, ``str`` -> string, ``bool`` -> bool,
    ``bytes`` -> bytes, a float sequence or array -> float vector, a uint64 array -> uint64 vector.
    """
    if isinstance(value, bool | np.bool_):
        return ValueType.BOOL
    if isinstance(value, int | np.integer):
        return ValueType.INT
    if isinstance(value, float | np.floating):
        return ValueType.FLOAT
    if isinstance(value, str):
        return ValueType.STRING
    if isinstance(value, bytes | bytearray | memoryview):
        return ValueType.BYTES
    if isinstance(value, np.ndarray) and value.dtype == np.uint64:
        return ValueType.UINT64_VEC
    if isinstance(value, list | tuple | np.ndarray):
        return ValueType.FLOAT_VEC
    raise AttributeTypeError(f"cannot store a {type(value).__name__} as a graph attribute")


def coerce(tag: ValueType, value: object, what: str = "attribute") -> Any:
    """Return ``value`` in the canonical Python form of ``tag``, or raise AttributeTypeError.

    ``what`` names the attribute in the error message (``"node 'cube' attr 'pos_x'"``).
    """
    try:
        return _COERCE[tag](value)
    except AttributeTypeError as exc:
        raise AttributeTypeError(f"{what}: {exc}") from None
    except (TypeError, ValueError, OverflowError) as exc:
        raise AttributeTypeError(
            f"{what}: a {type(value).__name__} does not fit type {tag.name} ({tag.value}): {exc}"
        ) from None


def _c_str(v: object) -> str:
    if not isinstance(v, str):
        raise AttributeTypeError(f"expected a str for STRING, got {type(v).__name__}")
    return v


def _c_bool(v: object) -> bool:
    if not isinstance(v, bool | np.bool_):
        raise AttributeTypeError(f"expected a bool for BOOL, got {type(v).__name__}")
    return bool(v)


def _c_int(tag: ValueType) -> Any:
    lo, hi = _INT_RANGES[tag]

    def conv(v: object) -> int:
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
            raise AttributeTypeError(f"expected an int for {tag.name}, got {type(v).__name__}")
        i = int(v)
        if not lo <= i < hi:
            raise AttributeTypeError(f"{i} is out of range for {tag.name} [{lo}, {hi})")
        return i

    return conv


def _c_float(single: bool) -> Any:
    def conv(v: object) -> float:
        number = isinstance(v, int | float | np.integer | np.floating)
        if isinstance(v, bool | np.bool_) or not number:
            kind = "FLOAT" if single else "DOUBLE"
            raise AttributeTypeError(f"expected a number for {kind}, got {type(v).__name__}")
        f = float(v)  # type: ignore[arg-type]  # checked to be a number just above
        return _f32(f) if single else f

    return conv


def _c_bytes(v: object) -> bytes:
    if isinstance(v, bytes | bytearray | memoryview):
        return bytes(v)
    if isinstance(v, np.ndarray) and v.dtype == np.uint8:
        return v.tobytes()
    if isinstance(v, list | tuple) and all(isinstance(x, int) and 0 <= x < 256 for x in v):
        return bytes(v)
    raise AttributeTypeError(f"expected bytes for BYTES, got {type(v).__name__}")


def _c_f32_array(tag: ValueType) -> Any:
    n = _FIXED_LEN.get(tag)

    def conv(v: object) -> np.ndarray[Any, Any]:
        if isinstance(v, str | bytes | bool) or not isinstance(v, list | tuple | np.ndarray):
            raise AttributeTypeError(f"expected a sequence of numbers for {tag.name}")
        if any(isinstance(x, bool | str) for x in (v if not isinstance(v, np.ndarray) else [])):
            raise AttributeTypeError(f"{tag.name} holds numbers only")
        arr = np.array(v, dtype=np.float32)
        if arr.ndim != 1:
            raise AttributeTypeError(f"{tag.name} must be 1-D, got shape {arr.shape}")
        if n is not None and arr.shape[0] != n:
            raise AttributeTypeError(f"{tag.name} needs exactly {n} values, got {arr.shape[0]}")
        return _frozen(arr)

    return conv


def _c_u64_array(v: object) -> np.ndarray[Any, Any]:
    if isinstance(v, str | bytes) or not isinstance(v, list | tuple | np.ndarray):
        raise AttributeTypeError("expected a sequence of non-negative ints for UINT64_VEC")
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "ui":
            raise AttributeTypeError(f"UINT64_VEC needs integers, got dtype {v.dtype}")
        if v.dtype.kind == "i" and v.size and int(v.min()) < 0:
            raise AttributeTypeError("UINT64_VEC values must be >= 0")
        arr = v.astype(np.uint64)
    else:
        items = [_c_int(ValueType.UINT64)(x) for x in v]
        arr = np.array(items, dtype=np.uint64)
    if arr.ndim != 1:
        raise AttributeTypeError(f"UINT64_VEC must be 1-D, got shape {arr.shape}")
    return _frozen(arr)


_COERCE: dict[ValueType, Any] = {
    ValueType.STRING: _c_str,
    ValueType.INT: _c_int(ValueType.INT),
    ValueType.FLOAT: _c_float(True),
    ValueType.FLOAT_VEC: _c_f32_array(ValueType.FLOAT_VEC),
    ValueType.BOOL: _c_bool,
    ValueType.BYTES: _c_bytes,
    ValueType.UINT: _c_int(ValueType.UINT),
    ValueType.UINT64: _c_int(ValueType.UINT64),
    ValueType.DOUBLE: _c_float(False),
    ValueType.UINT64_VEC: _c_u64_array,
    ValueType.VEC2: _c_f32_array(ValueType.VEC2),
    ValueType.VEC3: _c_f32_array(ValueType.VEC3),
    ValueType.VEC4: _c_f32_array(ValueType.VEC4),
    ValueType.VEC6: _c_f32_array(ValueType.VEC6),
}


def values_equal(a: Any, b: Any) -> bool:
    """Exact equality of two canonical values (arrays compared element-wise and by dtype)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    return type(a) is type(b) and bool(a == b)


# --- wire form (msgpack-friendly, compact) -------------------------------------------------


def to_wire(tag: ValueType, value: Any) -> Any:
    """Compact msgpack-ready form of a canonical value (float32 as 4 raw bytes, arrays raw)."""
    if tag == ValueType.FLOAT:
        return _F32.pack(value)
    if isinstance(value, np.ndarray):
        return value.tobytes()
    return value


def from_wire(tag: int, raw: Any) -> Any:
    """Inverse of :func:`to_wire`, validating shape and range; raises AttributeTypeError."""
    if not isinstance(tag, int) or isinstance(tag, bool) or not 0 <= tag < len(_BY_TAG):
        raise AttributeTypeError(f"unknown value type tag {tag!r}")
    t = _BY_TAG[tag]
    if t == ValueType.FLOAT:
        if not isinstance(raw, bytes) or len(raw) != 4:
            raise AttributeTypeError("FLOAT on the wire must be 4 bytes")
        return _F32.unpack(raw)[0]
    if t in _F32_ARRAYS or t == ValueType.UINT64_VEC:
        if not isinstance(raw, bytes):
            raise AttributeTypeError(f"{t.name} on the wire must be bytes")
        dtype = np.uint64 if t == ValueType.UINT64_VEC else np.float32
        itemsize = np.dtype(dtype).itemsize
        if len(raw) % itemsize:
            raise AttributeTypeError(f"{t.name}: {len(raw)} bytes is not a whole number of items")
        arr = np.frombuffer(raw, dtype=dtype)
        n = _FIXED_LEN.get(t)
        if n is not None and arr.shape[0] != n:
            raise AttributeTypeError(f"{t.name} needs {n} values, got {arr.shape[0]}")
        return arr  # frombuffer over bytes is already read-only
    return coerce(t, raw, "wire value")


# --- CORTEX JSON form -----------------------------------------------------------------------


def to_json(tag: ValueType, value: Any) -> Any:
    """The CORTEX JSON form: uint64 as a decimal string, arrays and bytes as lists."""
    if tag == ValueType.UINT64:
        return str(value)
    if tag == ValueType.UINT64_VEC:
        return [str(int(x)) for x in value]
    if tag == ValueType.BYTES:
        return list(value)
    if isinstance(value, np.ndarray):
        return [float(x) for x in value]
    return value


def from_json(tag: ValueType, raw: Any, what: str) -> Any:
    """Parse a CORTEX JSON value of type ``tag``; raises AttributeTypeError."""
    if tag == ValueType.UINT64 and isinstance(raw, str):
        try:
            raw = int(raw)
        except ValueError:
            raise AttributeTypeError(f"{what}: {raw!r} is not a uint64") from None
    elif tag == ValueType.UINT64_VEC and isinstance(raw, list):
        try:
            raw = [int(x) for x in raw]
        except (TypeError, ValueError):
            raise AttributeTypeError(f"{what}: not a list of uint64") from None
    elif (
        tag in (ValueType.FLOAT, ValueType.DOUBLE)
        and isinstance(raw, int)
        and not isinstance(raw, bool)
    ):
        raw = float(raw)
    elif tag in (ValueType.INT, ValueType.UINT) and isinstance(raw, float) and raw.is_integer():
        raw = int(raw)  # some writers emit 3.0 for ints
    return coerce(tag, raw, what)
