"""The RT tree as a deterministic function of the replicated state (private).

Every child has at most one RT parent: among the live RT edges into a visible child whose
source is visible, the one from the node named by the child's ``parent`` attribute wins;
failing that, the edge with the largest stamp. Each candidate assignment carries a stamp (the
larger of its edge's and its ``parent`` attribute's). Candidate assignments form a functional
graph; every cycle in it is cut at its assignment with the largest stamp - the same result as
adding assignments in stamp order and ignoring the one that would close a cycle. All replicas
holding the same entries therefore derive the same tree, with no extra messages.

RT edges that are not the tree's edge into their child are hidden. Poses of RT edges are kept in
a bounded local history (each replica records the poses it sees with their writer timestamps).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

import numpy as np

from dsr._posehist import PoseHistory, QuatPose, compose
from dsr.clock import Stamp
from dsr.model import RT, Attribute, EdgeKey, EventKind
from dsr.rtmath import Array, invert, make_rt

__all__ = ["IDENTITY", "BeforeHistory", "EdgeRecord", "RTTree", "TreeView"]


class EdgeRecord(Protocol):
    @property
    def alive(self) -> bool: ...
    @property
    def hlc(self) -> int: ...
    @property
    def agent(self) -> int: ...


class TreeView(Protocol):
    """What the tree reads of the replica's state (the :class:`~dsr._core.Core` is one),
    and the two things it writes: change events and the pose history."""

    @property
    def nattrs(self) -> Mapping[int, Mapping[str, Attribute]]: ...
    @property
    def eattrs(self) -> Mapping[EdgeKey, Mapping[str, Attribute]]: ...
    @property
    def edges(self) -> Mapping[EdgeKey, EdgeRecord]: ...
    @property
    def in_keys(self) -> Mapping[int, set[EdgeKey]]: ...
    @property
    def out_keys(self) -> Mapping[int, set[EdgeKey]]: ...
    @property
    def history(self) -> dict[EdgeKey, PoseHistory]: ...
    @property
    def history_len(self) -> int: ...
    @property
    def history_age_ns(self) -> int: ...

    def visible(self, nid: int) -> bool: ...

    def emit(
        self, kind: EventKind, node: int | None = None, edge: EdgeKey | None = None
    ) -> None: ...


IDENTITY: QuatPose = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


class BeforeHistory(Exception):
    """An RT edge's history begins after the instant asked for (``span``: what it holds)."""

    def __init__(self, key: EdgeKey, span: tuple[int, int] | None) -> None:
        super().__init__(key)
        self.key, self.span = key, span


class RTTree:
    def __init__(self, core: TreeView) -> None:
        self.core = core
        self.cand: dict[int, tuple[int, Stamp]] = {}
        self.broken: set[int] = set()
        self.tree: dict[int, int] = {}
        self.gen = 0
        self._world_cache: dict[int, tuple[int, int, Array]] = {}
        self._last_hlc: dict[EdgeKey, int] = {}

    def parent_of(self, child: int) -> int | None:
        return self.tree.get(child)

    def children_of(self, parent: int) -> list[int]:
        return [c for c in self._rt_targets(parent) if self.tree.get(c) == parent]

    def _rt_targets(self, parent: int) -> list[int]:
        return [k[1] for k in self.core.out_keys.get(parent, ()) if k[2] == RT]

    # --- derivation ---------------------------------------------------------------------------

    def _candidate(self, c: int) -> tuple[int, Stamp] | None:
        core = self.core
        if not core.visible(c):
            return None
        pattr = core.nattrs.get(c, {}).get("parent")
        wanted = pattr.value if pattr is not None else None
        best: tuple[int, Stamp] | None = None
        for k in core.in_keys.get(c, ()):
            if k[2] != RT:
                continue
            rec = core.edges[k]
            if not rec.alive or not core.visible(k[0]):
                continue
            st = (rec.hlc, rec.agent)
            if pattr is not None and wanted == k[0]:
                return (k[0], max(st, pattr.stamp))
            if best is None or st > best[1]:
                best = (k[0], st)
        return best

    def _cycle(self, c: int) -> list[int] | None:
        path = [c]
        seen = {c}
        cur = c
        while True:
            ent = self.cand.get(cur)
            if ent is None:
                return None
            cur = ent[0]
            if cur == c:
                return path
            if cur in seen:
                return None
            seen.add(cur)
            path.append(cur)

    def refresh(self, c: int) -> None:
        """Re-derive ``c``'s RT parent after anything it depends on changed."""
        new = self._candidate(c)
        old = self.cand.get(c)
        if new == old:
            return
        affected = {c}
        cyc = self._cycle(c)
        if cyc:
            self.broken.difference_update(cyc)
            affected.update(cyc)
        if new is None:
            del self.cand[c]
        else:
            self.cand[c] = new
        cyc = self._cycle(c)
        if cyc:
            cut = max(cyc, key=lambda n: (self.cand[n][1], n))
            self.broken.add(cut)
            affected.update(cyc)
        for n in affected:
            self._settle(n)

    def _settle(self, n: int) -> None:
        ent = self.cand.get(n)
        new_p = ent[0] if ent is not None and n not in self.broken else None
        old_p = self.tree.get(n)
        if new_p == old_p:
            return
        self.gen += 1
        if old_p is not None:
            del self.tree[n]
            self.core.emit(EventKind.DELETE_EDGE, edge=(old_p, n, RT))
        if new_p is not None:
            self.tree[n] = new_p
            self.core.emit(EventKind.UPDATE_EDGE, edge=(new_p, n, RT))

    def forget(self, n: int) -> None:
        self.broken.discard(n)
        self._world_cache.pop(n, None)

    # --- poses --------------------------------------------------------------------------------

    def pose_changed(self, key: EdgeKey, attrs: dict[str, Attribute]) -> None:
        self.gen += 1
        t = attrs.get("rt_translation")
        r = attrs.get("rt_rotation_euler_xyz")
        if t is None or r is None or t.value is None or r.value is None:
            return
        hist = self.core.history.get(key)
        if hist is None:
            core = self.core
            hist = core.history[key] = PoseHistory(core.history_len, core.history_age_ns)
        hlc = max(t.hlc, r.hlc)
        # translation and rotation written in one transaction share a stamp: one pose, not two
        same = len(hist) > 0 and self._last_hlc.get(key) == hlc
        hist.add(max(t.timestamp, r.timestamp), t.value, r.value, replace_last=same)
        self._last_hlc[key] = hlc

    def edge_matrix(self, key: EdgeKey, timestamp: int = 0) -> Array:
        """The 4x4 matrix of an RT edge; with a timestamp, the stored pose nearest to it."""
        if timestamp:
            hist = self.core.history.get(key)
            if hist:
                tr, rot = hist.nearest(timestamp)
                return make_rt(tr, rot)
        attrs = self.core.eattrs.get(key, {})
        t = attrs.get("rt_translation")
        r = attrs.get("rt_rotation_euler_xyz")
        tv = t.value if t is not None and t.value is not None else (0.0, 0.0, 0.0)
        rv = r.value if r is not None and r.value is not None else (0.0, 0.0, 0.0)
        return make_rt(tv, rv)

    def chain(self, n: int) -> list[int]:
        """``n`` and its RT ancestors, ending at a tree root."""
        out = [n]
        cur = self.tree.get(n)
        while cur is not None:
            out.append(cur)
            cur = self.tree.get(cur)
        return out

    def world(self, n: int, timestamp: int = 0) -> tuple[int, Array]:
        """(root id, transform root <- n)."""
        if not timestamp:
            hit = self._world_cache.get(n)
            if hit is not None and hit[0] == self.gen:
                return hit[1], hit[2]
        m = np.eye(4)
        cur = n
        p = self.tree.get(cur)
        while p is not None:
            m = self.edge_matrix((p, cur, RT), timestamp) @ m
            cur = p
            p = self.tree.get(cur)
        if not timestamp:
            if len(self._world_cache) > 100_000:
                self._world_cache.clear()
            self._world_cache[n] = (self.gen, cur, m)
        return cur, m

    def pose_at(self, n: int, stamp: int) -> tuple[int, QuatPose]:
        """(root id, pose root <- n) with each edge on the way as it was at ``stamp``
        (:meth:`dsr._posehist.PoseHistory.at`); :class:`BeforeHistory` names the first edge
        whose history begins later."""
        acc: QuatPose = IDENTITY
        cur = n
        p = self.tree.get(cur)
        while p is not None:
            key = (p, cur, RT)
            hist = self.core.history.get(key)
            if hist is not None:
                e = hist.at(stamp)
                if e is None:
                    raise BeforeHistory(key, hist.span() if len(hist) else None)
                acc = compose(e, acc)
            # (an RT edge never given a pose is the identity, as edge_matrix has it)
            cur = p
            p = self.tree.get(cur)
        return cur, acc

    def transform(self, dest: int, src: int, timestamp: int = 0) -> Array | None:
        """``dest <- src`` (maps points given in ``src`` into ``dest``), or None if unrelated."""
        root_d, wd = self.world(dest, timestamp)
        root_s, ws = self.world(src, timestamp)
        if root_d != root_s:
            return None
        return invert(wd) @ ws
