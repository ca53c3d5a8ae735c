"""Config dataclasses <-> plain JSON values, deep and typed.

``to_plain`` turns nested (frozen) dataclasses, tuples, enums and paths into JSON values; ``from_plain`` rebuilds
the dataclass from them using the type hints, so a run's saved config is enough to rebuild the run. Unknown keys
are a :class:`ConfigError` naming the allowed fields. A field missing from the data takes its default, or, where
the field declares one (``field(metadata={ABSENT: value})``), the value that configs saved before the field existed
meant: a default changed later does not change what an old run's saved config rebuilds to. ``with_changes``
changes fields by dotted path (``"ppo.lr"``) through the same two functions: the method presets and
``asgard train --set`` are such changes.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

from asgard.errors import ConfigError, check_enum, check_known_keys

T = TypeVar("T")

ABSENT = "asgard.absent"
"""Field metadata key: the value a saved config that lacks the field stands for (the behaviour before the field was
added), when it differs from the field's default."""


def absent_value(cls: type, name: str) -> Any:
    """The :data:`ABSENT` value the dataclass ``cls`` declares for its field ``name``.

    Raises:
        ConfigError: ``cls`` has no such field, or the field declares none.
    """
    field = {f.name: f for f in dataclasses.fields(cls)}.get(name)
    if field is None or ABSENT not in field.metadata:
        raise ConfigError(f"{cls.__name__}.{name}: not a field that declares an ABSENT value")
    return field.metadata[ABSENT]


def to_plain(value: Any) -> Any:
    """JSON-ready form of ``value`` (dataclasses become dicts of their init fields)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple | list):
        return [to_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    return value


def from_plain(cls: type[T], data: Any, where: str = "") -> T:
    """Rebuild an instance of dataclass ``cls`` from :func:`to_plain` output."""
    return _build(cls, data, where or cls.__name__)


def with_changes(cfg: T, changes: Mapping[str, Any], where: str = "") -> T:
    """``cfg`` with some fields changed, rebuilt (and so validated) by :func:`from_plain`.

    Args:
        cfg: a config dataclass instance.
        changes: ``{"field": value}`` or ``{"section.field": value}`` (any depth, e.g. ``"env.task.reward.crash"``);
            values are plain JSON values as :func:`to_plain` writes them (enums by value, tuples as lists). A
            value replaces the field whole, nested configs included.
        where: prefix of error messages (default: the class name).

    Raises:
        ConfigError: an unknown field (naming the allowed ones), a value of the wrong type, or a path through a
            field that is not a config.

    Fields that a config fills in from others on construction (``RunConfig.run_name``) keep their old value.
    """
    where = where or type(cfg).__name__
    plain = to_plain(cfg)
    for key, value in changes.items():
        *path, name = key.split(".")
        node = plain
        for i, part in enumerate(path):
            node = node.setdefault(part, {})  # an unknown part: from_plain names the allowed fields
            if not isinstance(node, dict):
                at = ".".join([where, *path[: i + 1]])
                raise ConfigError(f"{at} is {node!r}, not a config with fields: cannot set {key!r}")
        node[name] = value
    return from_plain(type(cfg), plain, where)


def _build(hint: Any, data: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    if hint is Any:
        return data
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(hint)
        if data is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            if isinstance(data, dict) and not (dataclasses.is_dataclass(arg) or typing.get_origin(arg) is dict):
                continue
            try:
                return _build(arg, data, where)
            except (ConfigError, TypeError, ValueError) as err:
                errors.append(str(err))
        raise ConfigError(f"{where}: {data!r} matches none of {args}: {errors}")
    if dataclasses.is_dataclass(hint):
        if not isinstance(data, dict):
            raise ConfigError(f"{where}: expected a mapping for {hint.__name__}, got {type(data).__name__}")
        check_known_keys(hint, data)
        hints = typing.get_type_hints(hint)
        kwargs = {k: _build(hints[k], v, f"{where}.{k}") for k, v in data.items()}
        kwargs |= {f.name: f.metadata[ABSENT] for f in dataclasses.fields(hint)
                   if f.init and f.name not in data and ABSENT in f.metadata}
        return hint(**kwargs)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(data, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {data!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, f"{where}[{i}]") for i, v in enumerate(data))
        if len(args) != len(data):
            raise ConfigError(f"{where}: expected {len(args)} entries, got {len(data)}")
        return tuple(_build(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, data, strict=True)))
    if origin is dict:
        _, vt = typing.get_args(hint)
        return {k: _build(vt, v, f"{where}[{k}]") for k, v in data.items()}
    if isinstance(hint, type) and issubclass(hint, Enum):
        return check_enum(where, data, hint)
    if hint is float and isinstance(data, int | float) and not isinstance(data, bool):
        return float(data)
    if hint is Path:
        return Path(data)
    if isinstance(hint, type) and not isinstance(data, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {data!r}")
    return data
