"""The owner loop's inbox: what a transport's receiving side posts, the owner thread runs."""

from __future__ import annotations

import time
from typing import Any

from hypothesis import given
from hypothesis import strategies as st

from dsr.owner import OwnerLoop


@given(st.lists(st.tuples(st.sampled_from(["msg", "query"]), st.integers(0, 9)), max_size=40))
def test_take_removes_what_it_matches_in_order_and_leaves_the_rest_in_order(
    posted: list[tuple[str, int]],
) -> None:
    loop = OwnerLoop("t", time.monotonic, size=100)
    for kind, n in posted:
        assert loop.post(kind, n)

    def odd_msg(kind: str, n: Any) -> bool:
        return kind == "msg" and n % 2 == 1

    taken = loop.take(odd_msg)
    assert taken == [n for k, n in posted if odd_msg(k, n)]
    rest: list[tuple[str, int]] = []
    loop.drain(lambda kind, n: rest.append((kind, n)))
    assert rest == [(k, n) for k, n in posted if not odd_msg(k, n)]


def test_what_take_frees_makes_room_for_more() -> None:
    loop = OwnerLoop("t", time.monotonic, size=2)
    assert loop.post("msg", 1) and loop.post("msg", 2)
    assert not loop.post("msg", 3) and loop.dropped == 1
    assert loop.take(lambda kind, n: n == 1) == [1]
    assert loop.post("msg", 4)
    seen: list[int] = []
    loop.drain(lambda kind, n: seen.append(n))
    assert seen == [2, 4]
