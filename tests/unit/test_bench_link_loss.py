"""bench_link_loss's figures from when each sample was put and arrived (pure)."""

from __future__ import annotations

from benchmarks.bench_link_loss import judge

MS = 1_000_000


def test_a_link_that_stops_for_the_loss_and_after_it_is_judged_so() -> None:
    sent = [i * 4 * MS for i in range(100)]  # 250 Hz for 0.4 s
    start, end = 100 * MS, 200 * MS
    # each sample arrives 1 ms after it was put, but none put during the loss nor in the
    # 48 ms after it
    arrived = {q: t + MS for q, t in enumerate(sent) if t < start or t >= end + 48 * MS}
    r = judge(sent, arrived, 0, start, end)
    assert r["delivered_before"] == 1.0 and r["delivered_during"] == 0.0
    assert r["resumed_after_ms"] == 49.0  # (put at 248 ms, arrived at 249)
    assert r["longest_outage_ms"] == 149.0  # (from the loss's start at 100 ms)


def test_a_link_that_loses_none_is_judged_whole_and_one_that_never_comes_back_so() -> None:
    sent = [i * 4 * MS for i in range(100)]
    start, end = 100 * MS, 200 * MS
    every = {q: t + MS for q, t in enumerate(sent)}
    r = judge(sent, every, 0, start, end)
    assert r["delivered_during"] == 1.0 and r["resumed_after_ms"] == 1.0
    assert r["longest_outage_ms"] == 4.0
    gone = {q: t for q, t in every.items() if sent[q] < start}
    r = judge(sent, gone, 0, start, end)
    assert r["resumed_after_ms"] is None
    assert r["longest_outage_ms"] == (sent[-1] - start) / MS  # (to the last put)
