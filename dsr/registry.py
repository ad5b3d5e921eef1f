"""Node, edge and attribute type registries, loaded from data files and extendable at run time.

The defaults are CORTEX's names plus the ones this project's agents need (``virtual_RT``,
``grasping``, ...), read from ``dsr/data``. Each graph owns a :class:`Registry` (a copy of the
defaults), so extending one graph's types never changes another's.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from dsr.errors import AttributeTypeError, UnknownType
from dsr.values import ValueType

__all__ = ["Registry", "default_registry"]


_CODEBOOK_IDS: dict[int, int] = {}  # codebooks are loaded once and never change


def _lines(text: str) -> list[str]:
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            out.append(line)
    return out


def _read(name: str) -> str:
    return resources.files("dsr").joinpath("data", name).read_text(encoding="utf-8")


@dataclass
class Registry:
    """The type vocabulary of one graph.

    ``attribute_codes`` gives the packaged attribute names a stable small integer used on the
    wire; names added at run time travel as strings.
    """

    node_types: set[str] = field(default_factory=set)
    edge_types: set[str] = field(default_factory=set)
    attribute_types: dict[str, ValueType] = field(default_factory=dict)
    attribute_codes: dict[str, int] = field(default_factory=dict)
    code_names: list[str] = field(default_factory=list)

    @classmethod
    def from_texts(cls, nodes: str, edges: str, attrs: str) -> Registry:
        reg = cls(set(_lines(nodes)), set(_lines(edges)))
        for i, line in enumerate(_lines(attrs)):
            try:
                name, tag = line.split()
                reg.attribute_types[name] = ValueType(int(tag))
            except ValueError:
                raise UnknownType(f"bad attribute type line {i + 1}: {line!r}") from None
            reg.attribute_codes[name] = len(reg.code_names)
            reg.code_names.append(name)
        return reg

    @classmethod
    def from_files(cls, nodes: Path, edges: Path, attrs: Path) -> Registry:
        """A registry from three user files in the formats of ``dsr/data``."""
        return cls.from_texts(
            nodes.read_text(encoding="utf-8"),
            edges.read_text(encoding="utf-8"),
            attrs.read_text(encoding="utf-8"),
        )

    def copy(self) -> Registry:
        return Registry(
            set(self.node_types),
            set(self.edge_types),
            dict(self.attribute_types),
            self.attribute_codes,  # the codebook is immutable once loaded: share it
            self.code_names,
        )

    @property
    def codebook_id(self) -> int:
        """A checksum of the wire codebook; peers with a different one cannot talk."""
        cid = _CODEBOOK_IDS.get(id(self.code_names))
        if cid is None:
            cid = _CODEBOOK_IDS[id(self.code_names)] = zlib.crc32(
                "\n".join(self.code_names).encode()
            )
        return cid

    # --- extension ---------------------------------------------------------------------------

    def add_node_type(self, name: str) -> None:
        _check_name(name, "node type")
        self.node_types.add(name)

    def add_edge_type(self, name: str) -> None:
        _check_name(name, "edge type")
        self.edge_types.add(name)

    def add_attribute_type(self, name: str, tag: ValueType | int) -> None:
        """Register ``name`` with value type ``tag``; re-registering with another type fails."""
        _check_name(name, "attribute name")
        t = ValueType(tag)
        old = self.attribute_types.get(name)
        if old is not None and old != t:
            raise AttributeTypeError(
                f"attribute {name!r} is registered as {old.name}; cannot re-register as {t.name}"
            )
        self.attribute_types[name] = t

    def extend(
        self,
        node_types: Iterable[str] = (),
        edge_types: Iterable[str] = (),
        attribute_types: dict[str, ValueType | int] | None = None,
    ) -> None:
        for n in node_types:
            self.add_node_type(n)
        for e in edge_types:
            self.add_edge_type(e)
        for a, t in (attribute_types or {}).items():
            self.add_attribute_type(a, t)

    # --- checks ------------------------------------------------------------------------------

    def check_node_type(self, name: str) -> None:
        if name not in self.node_types:
            raise UnknownType(
                f"unknown node type {name!r}; register it with registry.add_node_type({name!r})"
            )

    def check_edge_type(self, name: str) -> None:
        if name not in self.edge_types:
            raise UnknownType(
                f"unknown edge type {name!r}; register it with registry.add_edge_type({name!r})"
            )


def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not name or name.strip() != name:
        raise UnknownType(f"invalid {what} {name!r}: a non-empty string without outer spaces")


_DEFAULT: Registry | None = None


def default_registry() -> Registry:
    """A fresh copy of the packaged default registry."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Registry.from_texts(
            _read("node_types.txt"), _read("edge_types.txt"), _read("attribute_types.txt")
        )
    return _DEFAULT.copy()
