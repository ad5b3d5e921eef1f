"""Experiment outputs: one JSONL line per trial, a summary, a table and PNG plots."""

from __future__ import annotations

import json
import platform
import sys
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any, TextIO

__all__ = ["Progress", "versions", "write_jsonl", "write_summary"]


class Progress:
    """A long run's progress on ``stream`` (stderr): rewritten in place on a terminal;
    elsewhere (a log file, a pipe, CI) a line for the first step and at each tenth of the
    work, so the log stays readable."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total = max(1, total)
        self.stream = stream if stream is not None else sys.stderr
        isatty = getattr(self.stream, "isatty", None)
        self.tty = bool(isatty()) if callable(isatty) else False
        self._tenths = 0
        self._width = 0

    def step(self, done: int, what: str) -> None:
        """``done`` of the total are done; ``what``: the last one."""
        text = f"[{done}/{self.total}] {what}"
        if self.tty:
            self._show("\r" + text, end="")
            return
        tenths = done * 10 // self.total
        if done == 1 or tenths > self._tenths:
            self._tenths = tenths
            self._show(text)

    def end(self, text: str) -> None:
        """The run is over: ``text`` ends the progress."""
        self._show("\r" + text if self.tty else text)

    def _show(self, text: str, end: str = "\n") -> None:
        pad = " " * max(0, self._width - len(text)) if self.tty else ""
        self._width = len(text) if end == "" else 0
        print(text + pad, end=end, file=self.stream, flush=True)


def versions() -> dict[str, Any]:
    out: dict[str, Any] = {"python": sys.version.split()[0], "machine": platform.machine()}
    for pkg in ("pybullet", "numpy", "scipy", "cortex-dsr"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def write_jsonl(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    with path.open("w", encoding="utf-8") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def print_table(title: str, cells: dict[str, dict[str, Any]], keys: list[str]) -> None:
    print(f"\n{title}")
    widths = [max(len(k) + 2, 10) for k in keys]
    print(
        f"{'cell':<12}"
        + "".join(f"{k:>{w}}" for k, w in zip(keys, widths, strict=True))
        + "   pass"
    )
    for cell, s in cells.items():
        vals = "".join(
            f"{s[k]:>{w}.3f}" if isinstance(s[k], float) else f"{s[k]!s:>{w}}"
            for k, w in zip(keys, widths, strict=True)
        )
        ok = all(s["pass"].values())
        failed = [k for k, v in s["pass"].items() if not v]
        print(f"{cell:<12}{vals}   {'yes' if ok else 'NO: ' + ', '.join(failed)}")
