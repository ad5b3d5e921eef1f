from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dsr import AttributeTypeError, Graph, Hub, ValueType
from dsr.values import coerce, from_json, from_wire, to_json, to_wire, values_equal

SAMPLES = {
    ValueType.STRING: "héllo",
    ValueType.INT: -(2**31),
    ValueType.FLOAT: 0.1,
    ValueType.FLOAT_VEC: [1.5, -2.25, 3.0],
    ValueType.BOOL: True,
    ValueType.BYTES: b"\x00\xff\x10",
    ValueType.UINT: 2**32 - 1,
    ValueType.UINT64: 2**64 - 1,
    ValueType.DOUBLE: 0.1,
    ValueType.UINT64_VEC: [0, 2**64 - 1, 7],
    ValueType.VEC2: [1, 2],
    ValueType.VEC3: [1, 2, 3],
    ValueType.VEC4: [1, 2, 3, 4],
    ValueType.VEC6: [1, 2, 3, 4, 5, 6],
}


def test_tags_are_cortex_tags() -> None:
    assert [t.value for t in ValueType] == list(range(14))
    assert int(ValueType.UINT64) == 7 and int(ValueType.VEC6) == 13


@pytest.mark.parametrize("tag", list(ValueType))
def test_every_type_round_trips_exactly_through_wire_and_json(tag: ValueType) -> None:
    v = coerce(tag, SAMPLES[tag])
    assert values_equal(from_wire(tag, to_wire(tag, v)), v)
    assert values_equal(from_json(tag, to_json(tag, v), "x"), v)


@pytest.mark.parametrize("tag", list(ValueType))
def test_every_type_round_trips_through_a_replica(tag: ValueType) -> None:
    hub = Hub()
    a, b = Graph(1, transport=hub.transport()), Graph(2, transport=hub.transport())
    a.insert_node("object", "o")
    a.set_attr("o", f"attr_{tag.name.lower()}", SAMPLES[tag], type=tag)
    hub.run_until_quiet()
    got = b.get_node("o").attrs[f"attr_{tag.name.lower()}"]
    assert got.type == tag
    assert values_equal(got.value, coerce(tag, SAMPLES[tag]))


def test_python_forms() -> None:
    assert type(coerce(ValueType.INT, 3)) is int
    assert type(coerce(ValueType.UINT64, np.uint64(3))) is int
    assert type(coerce(ValueType.BYTES, bytearray(b"a"))) is bytes
    vec = coerce(ValueType.FLOAT_VEC, [1, 2])
    assert vec.dtype == np.float32 and not vec.flags.writeable
    assert coerce(ValueType.FLOAT, 0.1) == float(np.float32(0.1))
    assert coerce(ValueType.DOUBLE, 0.1) == 0.1


@pytest.mark.parametrize(
    ("tag", "bad"),
    [
        (ValueType.FLOAT, True),
        (ValueType.FLOAT, "1.0"),
        (ValueType.INT, 2**31),
        (ValueType.INT, 1.5),
        (ValueType.UINT64, -1),
        (ValueType.UINT64, 2**64),
        (ValueType.BOOL, 1),
        (ValueType.STRING, b"x"),
        (ValueType.VEC3, [1, 2]),
        (ValueType.FLOAT_VEC, [[1, 2]]),
        (ValueType.UINT64_VEC, [-1]),
        (ValueType.BYTES, "text"),
    ],
)
def test_type_changing_values_are_refused(tag: ValueType, bad: object) -> None:
    with pytest.raises(AttributeTypeError):
        coerce(tag, bad)


@given(st.lists(st.floats(width=32, allow_nan=False), max_size=20))
def test_float_vectors_round_trip(xs: list[float]) -> None:
    v = coerce(ValueType.FLOAT_VEC, xs)
    assert values_equal(from_wire(3, to_wire(ValueType.FLOAT_VEC, v)), v)
    assert values_equal(from_json(ValueType.FLOAT_VEC, to_json(ValueType.FLOAT_VEC, v), "x"), v)


@given(st.integers(0, 2**64 - 1))
def test_uint64_json_is_a_string(x: int) -> None:
    assert to_json(ValueType.UINT64, x) == str(x)
    assert from_json(ValueType.UINT64, str(x), "x") == x
