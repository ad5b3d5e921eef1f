"""Typed agent parameters: each agent kind declares a frozen dataclass of its ``params.*``.

:func:`parse_params` builds it from the merged configuration (file < environment < ``--set``):
an unknown key is an error naming the key and the agent's known ones, and a value of the wrong
type names the key and the type it needs, before the agent touches the network.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from agents.config import ConfigError

__all__ = ["NoParams", "parse_params"]

P = TypeVar("P")


@dataclasses.dataclass(frozen=True)
class NoParams:
    """An agent kind without parameters."""


def _convert(kind: str, key: str, hint: Any, value: Any) -> Any:  # noqa: C901 - one branch per supported field type
    origin = typing.get_origin(hint)
    if origin in (types.UnionType, typing.Union):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _convert(kind, key, option, value)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{kind}: params.{key}: no value allowed")
    if origin is tuple:  # tuple[X, ...]: a list of X
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{kind}: params.{key} must be a list, got {value!r}")
        return tuple(_convert(kind, key, args[0], v) for v in value)
    if (origin is not None and issubclass(origin, Mapping)) or hint is Mapping:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{kind}: params.{key} must be a table, got {value!r}")
        return dict(value)
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
        if isinstance(value, int | float) and not isinstance(value, bool):
            return str(value)  # (--set parses params.node=7 as JSON)
    else:
        raise TypeError(f"{kind}: params.{key} has an unsupported type {hint!r}")
    name = getattr(hint, "__name__", str(hint))
    raise ConfigError(f"{kind}: params.{key} must be {name}, got {value!r}")


def parse_params(cls: type[P], raw: Mapping[str, Any], kind: str) -> P:
    """``cls`` (a frozen dataclass) from the ``params`` table ``raw`` of agent kind ``kind``."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{kind}: params must be a table, got {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        known = ", ".join(sorted(fields)) or "none"
        raise ConfigError(
            f"{kind} has no parameter {', '.join(map(repr, unknown))}; its parameters: {known}"
        )
    hints = typing.get_type_hints(cls)
    values = {k: _convert(kind, k, hints[k], v) for k, v in raw.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{kind}: {exc}") from None
