"""The fault schedule of a consistency run: what goes wrong, to whom, when, for how long.

A schedule is text, one fault per line (or ``;``-separated), times in seconds from the start
of the workload (a unit ``ms``, ``s`` or ``min`` may follow a number)::

    at 2 partition 1 for 3        # replica 1 cut off from the others
    at 2 split 1,2|3,4 for 3      # two sides that do not see each other
    at 1 loss 2 30% for 4         # 30 % of replica 2's packets dropped, both ways
    at 1 bandwidth 3 256kbit for 4
    at 3 kill 2 for 1             # kill -9, restarted with the same agent id 1 s later
    at 3 stop 3 for 2             # SIGSTOP, SIGCONT 2 s later (a hung agent)
    at 4 late 4                   # replica 4 starts only at 4 s
    at 0 skew 1 +10min            # replica 1's wall clock 10 min ahead (for the whole run)
    at 5 router for 1             # the Zenoh router killed -9, restarted 1 s later

or a TOML file with ``[[fault]]`` tables of the same fields (``at``, ``kind``, ``replicas``,
``for``, ``value``), or the name of a preset (:data:`PRESETS`), which fits itself to the
number of replicas and the run's duration.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "KINDS",
    "NEEDS_NAMESPACES",
    "PRESETS",
    "Fault",
    "FaultRecord",
    "Schedule",
    "parse_schedule",
    "preset",
]

KINDS = ("partition", "split", "loss", "bandwidth", "kill", "stop", "late", "skew", "router")
NEEDS_NAMESPACES = frozenset({"partition", "split", "loss", "bandwidth"})


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` applied at ``at`` s to ``groups`` of replicas (one group but for
    ``split``) for ``duration`` s (None: to the end of the run); ``value`` is the loss in %,
    the rate (``256kbit``) or the clock skew in ns."""

    at: float
    kind: str
    groups: tuple[frozenset[int], ...]
    duration: float | None = None
    value: float | str | None = None

    @property
    def replicas(self) -> frozenset[int]:
        return frozenset().union(*self.groups) if self.groups else frozenset()

    @property
    def end(self) -> float | None:
        return None if self.duration is None else self.at + self.duration

    def describe(self) -> str:
        if self.kind == "router":
            return f"router for {self.duration:g}s"
        who = "|".join(",".join(map(str, sorted(g))) for g in self.groups)
        v = "" if self.value is None else f" {self.value}"
        d = "" if self.duration is None else f" for {self.duration:g}s"
        return f"{self.kind} {who}{v}{d}"

    def check(self, n: int) -> None:
        bad = sorted(r for r in self.replicas if not 1 <= r <= n)
        if bad:
            raise ValueError(f"fault {self.describe()!r} names replicas {bad}, not in 1..{n}")
        if self.kind == "split" and len(self.groups) < 2:
            raise ValueError(f"a split needs two sides or more: {self.describe()!r}")
        if self.kind in ("kill", "stop", "partition", "split", "loss", "bandwidth", "router") and (
            self.duration is None or self.duration <= 0
        ):
            raise ValueError(f"fault {self.describe()!r} needs 'for DURATION'")
        if self.kind == "late" and 1 in self.replicas:
            raise ValueError("replica 1 seeds the graph: it cannot join late")


@dataclass
class FaultRecord:
    """What a run did with one fault: when it began and ended (monotonic ns), or why it was
    skipped."""

    fault: str
    kind: str
    start_ns: int | None = None
    end_ns: int | None = None
    skipped: str | None = None


@dataclass
class Schedule:
    faults: list[Fault] = field(default_factory=list)

    def check(self, n: int) -> Schedule:
        for f in self.faults:
            f.check(n)
        return self


_UNITS = {"ms": 1e-3, "s": 1.0, "": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}


def _seconds(text: str) -> float:
    m = re.fullmatch(r"([+-]?\d+(?:\.\d*)?)(ms|s|min|m|h)?", text.strip())
    if not m:
        raise ValueError(f"not a duration: {text!r} (e.g. 2, 1.5s, 300ms, 10min)")
    return float(m.group(1)) * _UNITS[m.group(2) or ""]


def _groups(text: str) -> tuple[frozenset[int], ...]:
    if not text:
        return ()
    try:
        return tuple(frozenset(int(r) for r in side.split(",")) for side in text.split("|"))
    except ValueError:
        raise ValueError(f"replicas are numbers like 1 or 1,2 or 1,2|3,4: {text!r}") from None


def _fault(at: float, kind: str, who: str, rest: list[str], duration: float | None) -> Fault:
    if kind not in KINDS:
        raise ValueError(f"unknown fault {kind!r}; known: {', '.join(KINDS)}")
    value: float | str | None = None
    if kind == "loss":
        if not rest:
            raise ValueError("loss needs a percentage: loss R 30%")
        try:
            value = float(rest[0].rstrip("%"))
        except ValueError:
            raise ValueError(f"a loss is a percentage like 30%, got {rest[0]!r}") from None
        if not 0 < value <= 100:
            raise ValueError(f"a loss is in (0, 100] %, got {rest[0]!r}")
    elif kind == "bandwidth":
        if not rest or not re.fullmatch(r"\d+(\.\d+)?[kmg]?bit", rest[0]):
            raise ValueError("bandwidth needs a rate: bandwidth R 256kbit (kbit, mbit, gbit)")
        value = rest[0]
    elif kind == "skew":
        if not rest:
            raise ValueError("skew needs an offset: skew R +10min")
        value = _seconds(rest[0]) * 1e9
    elif rest:
        raise ValueError(f"{kind} takes no value, got {' '.join(rest)!r}")
    groups = _groups(who)
    if not groups and kind != "router":
        raise ValueError(f"{kind} names replicas: at T {kind} 1 (or 1,2)")
    return Fault(at, kind, groups, duration, value)


def parse_line(line: str) -> Fault:
    words = line.split()
    if len(words) >= 3 and words[0] == "at" and words[2] == "router":
        words.insert(3, "")  # the router fault names no replica
    if len(words) < 4 or words[0] != "at":
        raise ValueError(f"a fault reads 'at T KIND REPLICAS [VALUE] [for D]', got {line!r}")
    duration = None
    if len(words) >= 2 and words[-2] == "for":
        duration = _seconds(words[-1])
        words = words[:-2]
    return _fault(_seconds(words[1]), words[2], words[3], words[4:], duration)


def parse_schedule(text: str, n: int, duration: float) -> Schedule:
    """A schedule from a preset name, a TOML file's path or schedule text (see the module)."""
    text = text.strip()
    if text in PRESETS:
        return preset(text, n, duration)
    if text.endswith(".toml"):
        return _toml(Path(text)).check(n)
    lines = [ln.split("#")[0].strip() for ln in re.split(r"[;\n]", text)]
    return Schedule([parse_line(ln) for ln in lines if ln]).check(n)


def _toml(path: Path) -> Schedule:
    data = tomllib.loads(path.read_text())
    faults = []
    for t in data.get("fault", []):
        unknown = set(t) - {"at", "kind", "replicas", "for", "value"}
        if unknown:
            raise ValueError(f"{path}: unknown fault fields {sorted(unknown)}")
        who = t.get("replicas", "")
        who = who if isinstance(who, str) else ",".join(map(str, who))
        rest = [] if t.get("value") is None else [str(t["value"])]
        d = t.get("for")
        faults.append(_fault(float(t["at"]), t["kind"], who, rest, None if d is None else float(d)))
    return Schedule(faults)


# --- presets --------------------------------------------------------------------------------


def _every(n: int, duration: float, make: Callable[[int, float, float], list[Fault]]) -> Schedule:
    """Faults from ``make(k, at, length)`` at a steady pace over the middle of the run."""
    length = max(1.0, min(10.0, duration / 4))
    faults: list[Fault] = []
    t, k = 1.0, 0
    while t + length + 1.0 <= duration:
        faults += make(k, t, length)
        t += length + max(2.0, length / 2)
        k += 1
    return Schedule(faults)


def _one(kind: str) -> Callable[[int, float], Schedule]:
    def make(n: int, duration: float) -> Schedule:
        def at(k: int, t: float, length: float) -> list[Fault]:
            r = 1 + k % n
            if kind == "partition":
                return [Fault(t, "partition", (frozenset({r}),), length)]
            if kind == "minority":
                m = max(1, (n - 1) // 2)
                side = frozenset(1 + (k + j) % n for j in range(m))
                return [Fault(t, "partition", (side,), length)]
            if kind == "split":
                half = frozenset(range(1, n // 2 + 1))
                return [Fault(t, "split", (half, frozenset(range(n // 2 + 1, n + 1))), length)]
            if kind == "loss":
                return [Fault(t, "loss", (frozenset({r}),), length, 30.0)]
            if kind == "bandwidth":
                return [Fault(t, "bandwidth", (frozenset({r}),), length, "512kbit")]
            if kind == "kill":
                return [Fault(t, "kill", (frozenset({max(2, r)}),), 1.0)]
            return [Fault(t, "stop", (frozenset({r}),), min(length, 3.0))]

        return _every(n, duration, at)

    return make


def _late(n: int, duration: float) -> Schedule:
    return Schedule([Fault(duration / 3, "late", (frozenset({n}),))])


def _skew(n: int, duration: float) -> Schedule:
    return Schedule(
        [
            Fault(0.0, "skew", (frozenset({1}),), None, 600e9),
            Fault(0.0, "skew", (frozenset({min(2, n)}),), None, -600e9),
        ]
    )


def _chaos(n: int, duration: float) -> Schedule:
    """Every kind, one after the other."""
    step = duration / 8
    s = [
        Fault(0.0, "skew", (frozenset({1}),), None, 600e9),
        Fault(step, "partition", (frozenset({1 + 1 % n}),), step),
        Fault(2.5 * step, "kill", (frozenset({n}),), 1.0),
        Fault(4 * step, "loss", (frozenset({1}),), step, 30.0),
        Fault(5.5 * step, "stop", (frozenset({1 + 1 % n}),), min(step, 3.0)),
        Fault(
            7 * step,
            "split",
            (frozenset(range(1, n // 2 + 1)), frozenset(range(n // 2 + 1, n + 1))),
            step * 0.8,
        ),
    ]
    return Schedule(s)


def _router(n: int, duration: float) -> Schedule:
    return _every(n, duration, lambda k, t, length: [Fault(t, "router", (), 1.0)])


def _quick(n: int, duration: float) -> Schedule:
    """The suite's run: one of each fault a short run can hold (loopback: the namespace faults
    are reported skipped)."""
    step = duration / 5
    return Schedule(
        [
            Fault(0.0, "skew", (frozenset({1}),), None, 600e9),
            Fault(0.5 * step, "partition", (frozenset({2}),), step),
            Fault(2 * step, "kill", (frozenset({n}),), 0.5),
            Fault(3 * step, "stop", (frozenset({2}),), min(step, 1.5)),
            Fault(3 * step, "loss", (frozenset({1}),), step, 30.0),
        ]
    )


PRESETS: dict[str, Callable[[int, float], Schedule]] = {
    "none": lambda n, d: Schedule(),
    "partition-one": _one("partition"),
    "partition-minority": _one("minority"),
    "split": _one("split"),
    "loss": _one("loss"),
    "bandwidth": _one("bandwidth"),
    "kill": _one("kill"),
    "stop": _one("stop"),
    "late": _late,
    "skew": _skew,
    "chaos": _chaos,
    "router": _router,
    "quick": _quick,
}


def preset(name: str, n: int, duration: float) -> Schedule:
    if name not in PRESETS:
        raise ValueError(f"unknown fault preset {name!r}; known: {', '.join(PRESETS)}")
    return PRESETS[name](n, duration).check(n)
