"""A long run's progress: in place on a terminal, a line per tenth in a log."""

from __future__ import annotations

import io
import itertools

from agents.experiments.report import Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_in_a_log_progress_is_a_line_for_the_first_step_and_each_tenth() -> None:
    out = io.StringIO()
    p = Progress(120, out)
    for i in range(1, 121):
        p.step(i, f"seed {i}")
    p.end("120 trials in 1.0 s")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[0] == "[1/120] seed 1" and lines[1] == "[12/120] seed 12"
    assert lines[-2] == "[120/120] seed 120" and lines[-1] == "120 trials in 1.0 s"
    assert len(lines) == 12  # the first, ten tenths, the end


def test_on_a_terminal_progress_is_rewritten_in_place() -> None:
    out = _Terminal()
    p = Progress(3, out)
    for i in range(1, 4):
        p.step(i, "a longer label" if i == 1 else "short")
    p.end("done")
    text = out.getvalue()
    assert text.count("\n") == 1 and text.endswith("\n")
    steps = text.rstrip("\n").split("\r")[1:]
    assert steps[0] == "[1/3] a longer label"
    # each covers what the one before left on the line
    assert all(len(b) >= len(a.rstrip()) for a, b in itertools.pairwise(steps))
    assert steps[-1].rstrip() == "done"
