"""The benchmark's arrival probe: when each remote register value reached a replica.

Change events show only what became visible; a value that arrives already superseded, or an
edge that arrives deleted, fires none. So the replica process records every remote entry
its replica merges (stored, superseded or waiting for its node), with its stamp, as
``[t_ns, key, hlc, agent]`` rows in the register layout of :mod:`dsr.invariants`, and its
own graves and edge records. A benchmark instrument, applied by the replica process only.
"""

from __future__ import annotations

import time
from typing import Any

from dsr._core import Core
from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_N

__all__ = ["record_arrivals"]


def record_arrivals(rows: list[Any]) -> None:
    """Append a row to ``rows`` for every remote entry any replica of this process merges,
    and for its own structure writes (a grave or an edge record of its own supersedes remote
    writes that then never travel; list.append: safe from any thread)."""
    merge = Core.merge
    clock = time.monotonic_ns

    def recording(self: Core, op: Any, local: bool = False) -> None:
        merge(self, op, local)
        k = op[0]
        if local and k in (KIND_A, KIND_B):
            return  # (a replica's own attribute writes: their acknowledgement says when)
        if k == KIND_A:
            a = op[3]
            rows.append([clock(), ["A", op[1], op[2]], a.hlc, a.agent_id])
        elif k == KIND_B:
            a = op[3]
            rows.append([clock(), ["B", *op[1], op[2]], a.hlc, a.agent_id])
        elif k == KIND_E:
            rows.append([clock(), ["E", *op[1]], op[3], op[4]])
        elif k == KIND_N:
            rows.append([clock(), ["N", op[1]], op[5], op[6]])
        else:
            rows.append([clock(), ["G", op[1]], op[2], op[3]])

    Core.merge = recording  # type: ignore[method-assign]
