"""Sweep specifications: every axis a grid of values the experiment's own options take."""

from __future__ import annotations

import argparse

import pytest

from agents.experiments.sweep import Axis, SweepError, parse_axis


def _options() -> dict[str, argparse.Action]:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sigma", type=float, default=8.0)
    ap.add_argument("--swaps", type=int, default=1)
    ap.add_argument("--box", choices=["box", "cup"], default="box")
    return {a.dest: a for a in ap._actions if a.dest != "help"}


def test_ranges_and_lists_take_the_options_types() -> None:
    o = _options()
    assert parse_axis("sigma=4:16:4", o) == Axis("sigma", (4.0, 8.0, 12.0, 16.0))
    assert parse_axis("--swaps=1:3:3", o) == Axis("swaps", (1, 2, 3))
    assert parse_axis("swaps=1,3", o) == Axis("swaps", (1, 3))
    assert parse_axis("box=cup,box", o) == Axis("box", ("cup", "box"))
    assert parse_axis("sigma=5:5:1", o) == Axis("sigma", (5.0,))


@pytest.mark.parametrize(
    ("spec", "error"),
    [
        ("speed=1:2:3", "no parameter 'speed'; this experiment has box, sigma, swaps"),
        ("sigma", "write PARAM=a:b:n"),
        ("sigma=1:2", "a range is a:b:n"),
        ("sigma=1:2:1", "n must be >= 2"),
        ("sigma=a,b", "'a' is not a float"),
        ("swaps=1:2:3", "swaps takes whole numbers"),
        ("box=cup,mug", "['mug'] not in ['box', 'cup']"),
        ("box=0:1:2", "a range a:b:n needs a number"),
        ("sigma=2,2", "a value appears twice"),
    ],
)
def test_a_bad_sweep_says_what_is_wrong(spec: str, error: str) -> None:
    with pytest.raises(SweepError, match=error.replace("(", r"\(").replace("[", r"\[")):
        parse_axis(spec, _options())
