"""Experiment outputs: one JSONL line per trial, a summary, a table and PNG plots."""

from __future__ import annotations

import json
import platform
import sys
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["versions", "write_jsonl", "write_summary"]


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
