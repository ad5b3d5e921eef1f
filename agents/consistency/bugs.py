"""Bugs planted in one replica, to prove that the checker catches them.

A planted bug changes how one replica process merges remote entries; it is applied by the
replica's process at start (``--plant``) and never exists outside this benchmark:

* ``drop-edge-attrs``: remote edge attributes are ignored (a replica that loses a class of
  updates);
* ``reverse-stamps``: of two values of a node attribute, the one with the *smaller* stamp is
  kept (a replica that inverts the documented order).
"""

from __future__ import annotations

from typing import Any

from dsr._core import Core
from dsr._ops import KIND_B
from dsr.model import Attribute

__all__ = ["BUGS", "plant"]

BUGS = ("drop-edge-attrs", "reverse-stamps")


def plant(bug: str) -> None:
    """Apply ``bug`` (one of :data:`BUGS`) to every replica of this process."""
    if bug == "drop-edge-attrs":
        merge = Core.merge

        def dropping(self: Core, op: Any, local: bool = False) -> None:
            if not local and op[0] == KIND_B:
                return
            merge(self, op, local)

        Core.merge = dropping  # type: ignore[method-assign]
    elif bug == "reverse-stamps":
        merge_nattr = Core._merge_nattr  # noqa: SLF001 - the bug lives in the merge

        def reversed_order(self: Core, nid: int, name: str, a: Attribute, op: Any) -> None:
            old = self.nattrs.get(nid, {}).get(name)
            if not self._origin_local and old is not None:
                if (old.hlc, old.agent_id) < (a.hlc, a.agent_id):
                    return  # the newer value loses
                del self.nattrs[nid][name]
            merge_nattr(self, nid, name, a, op)

        Core._merge_nattr = reversed_order  # type: ignore[method-assign]  # noqa: SLF001
    else:
        raise ValueError(f"unknown planted bug {bug!r}; known: {', '.join(BUGS)}")
