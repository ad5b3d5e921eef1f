"""The anti-entropy digest: every stored entry hashed into one of 256 buckets (private).

Each entry's hash is one mixing round over its identity and its stamp; a bucket's digest is
the XOR of the hashes of its entries, so a replica keeps it up to date by flipping an entry's
hash out and the new one in. Two replicas compare their 256 buckets and exchange only the
entries of those that differ. Hashes must agree across processes and Python versions: no
``hash()``, only this mixer and CRC-32.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from typing import Any, TypeVar

from dsr._ops import KIND_A, KIND_B, KIND_E, KIND_G, KIND_N
from dsr.clock import Stamp
from dsr.model import Attribute, EdgeKey

__all__ = [
    "NO_DEFAULT",
    "N_BUCKETS",
    "Bucketed",
    "bucket_of",
    "crc",
    "h_eattr",
    "h_edge",
    "h_grave",
    "h_nattr",
    "h_node",
    "mix",
    "recompute_buckets",
]

N_BUCKETS = 256
_M64 = (1 << 64) - 1


def mix(a: int, b: int) -> int:
    """A stable 64-bit mixer (digests must agree across processes and Python versions)."""
    x = (a * 0x9E3779B97F4A7C15 + b) & _M64
    x ^= x >> 29
    x = (x * 0xBF58476D1CE4E5B9) & _M64
    return x ^ (x >> 32)


crc_cache: dict[str, int] = {}


def crc(s: str) -> int:
    v = crc_cache.get(s)
    if v is None:
        if len(crc_cache) > 100_000:
            crc_cache.clear()
        v = crc_cache[s] = zlib.crc32(s.encode())
    return v


bucket_cache: dict[int, int] = {}


def bucket_of(element: int) -> int:
    b = bucket_cache.get(element)
    if b is None:
        if len(bucket_cache) > 200_000:
            bucket_cache.clear()
        b = bucket_cache[element] = mix(element, 0x5BD1E995) % N_BUCKETS
    return b


V = TypeVar("V")
NO_DEFAULT: Any = object()  # (pop without a default)


class Bucketed(dict[int, V]):
    """A dict keyed by node id that also keeps its keys by digest bucket (``in_bucket``), so
    that anti-entropy reads the entries of a few buckets without scanning them all. Reads
    are a plain dict's; only the writes below are overridden (the ones the replica uses)."""

    __slots__ = ("in_bucket",)

    def __init__(self) -> None:
        super().__init__()
        self.in_bucket: list[set[int]] = [set() for _ in range(N_BUCKETS)]

    def __setitem__(self, key: int, value: V) -> None:
        if key not in self:
            self.in_bucket[bucket_of(key)].add(key)
        super().__setitem__(key, value)

    def __delitem__(self, key: int) -> None:
        super().__delitem__(key)
        self.in_bucket[bucket_of(key)].discard(key)

    def pop(self, key: int, default: Any = NO_DEFAULT) -> Any:
        if key in self:
            self.in_bucket[bucket_of(key)].discard(key)
            return super().pop(key)
        if default is NO_DEFAULT:
            raise KeyError(key)
        return default

    def clear(self) -> None:
        super().clear()
        for b in self.in_bucket:
            b.clear()

    def _unsupported(self, *_: Any, **__: Any) -> Any:
        raise TypeError("a Bucketed dict is written with [], del, pop and clear only")

    update = setdefault = popitem = __ior__ = _unsupported


def h_node(nid: int, hlc: int, agent: int) -> int:
    return mix(nid ^ (KIND_N << 60), hlc ^ (agent << 40))


def h_grave(nid: int, stamp: Stamp) -> int:
    return mix(nid ^ (KIND_G << 60), stamp[0] ^ (stamp[1] << 40))


def h_edge(key: EdgeKey, hlc: int, agent: int) -> int:
    x = key[0] ^ (key[1] << 7) ^ (crc(key[2]) << 29) ^ (KIND_E << 60)
    return mix(x, hlc ^ (agent << 40))


def h_nattr(nid: int, name: str, a: Attribute) -> int:
    return mix(nid ^ (crc(name) << 29) ^ (KIND_A << 60), a.hlc ^ (a.agent_id << 40))


def h_eattr(key: EdgeKey, name: str, a: Attribute) -> int:
    x = key[0] ^ (key[1] << 7) ^ (crc(key[2]) << 29) ^ (crc(name) << 13) ^ (KIND_B << 60)
    return mix(x, a.hlc ^ (a.agent_id << 40))


def recompute_buckets(
    nodes: Mapping[int, Any],
    graves: Mapping[int, Stamp],
    nattrs: Mapping[int, Mapping[str, Attribute]],
    edges: Mapping[EdgeKey, Any],
    eattrs: Mapping[EdgeKey, Mapping[str, Attribute]],
) -> list[int]:
    """The anti-entropy digest computed from scratch over stored entries (node and edge
    records carry ``hlc`` and ``agent``)."""
    b = [0] * N_BUCKETS
    for nid, rec in nodes.items():
        b[bucket_of(nid)] ^= h_node(nid, rec.hlc, rec.agent)
    for nid, st in graves.items():
        b[bucket_of(nid)] ^= h_grave(nid, st)
    for nid, attrs in nattrs.items():
        bk = bucket_of(nid)
        for name, a in attrs.items():
            b[bk] ^= h_nattr(nid, name, a)
    for key, erec in edges.items():
        b[bucket_of(key[0])] ^= h_edge(key, erec.hlc, erec.agent)
    for key, table in eattrs.items():
        bk = bucket_of(key[0])
        for name, a in table.items():
            b[bk] ^= h_eattr(key, name, a)
    return b
