"""Exceptions raised by asgard.

Every invalid input raises :class:`ConfigError` (a ``ValueError``) whose message names the offending field and
the values that are allowed. Nothing is clipped, dropped or defaulted silently.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import fields, is_dataclass
from enum import Enum
from typing import Any, TypeVar

import numpy as np


class ConfigError(ValueError):
    """An invalid configuration value, shape or name; the message names the field and what is allowed."""


def check_known_keys(cls: type, values: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` if ``values`` holds a key that is not a field of the dataclass ``cls``."""
    assert is_dataclass(cls), cls
    allowed = [f.name for f in fields(cls)]
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown field(s) {unknown}; allowed fields are {allowed}")


def check_choice(field: str, value: Any, allowed: Iterable[Any]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``allowed``."""
    allowed = list(allowed)
    if value not in allowed:
        raise ConfigError(f"{field}={value!r} is not allowed; choose one of {allowed}")


E = TypeVar("E", bound=Enum)


def check_enum(field: str, value: Any, kind: type[E]) -> E:
    """Return ``value`` (a member of the enum ``kind`` or its value) as a member, or raise :class:`ConfigError`
    naming ``field`` and the allowed values."""
    check_choice(field, value, [m.value for m in kind])
    return kind(value)


def check_positive(field: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise :class:`ConfigError` unless ``value`` is a finite number > 0 (or >= 0 with ``allow_zero``)."""
    ok = np.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{field}={value!r} must be a finite number {bound}")


def check_array(field: str, value: Any, shape: tuple[int | None, ...], *, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a float64 array of ``shape`` (``None`` matches any size), or raise ConfigError.

    Args:
        field: name used in the error message.
        value: array-like to check.
        shape: expected shape; ``None`` entries match any length.
        finite: also require every entry to be finite.
    """
    arr = np.asarray(value, dtype=np.float64)
    ok = arr.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, arr.shape, strict=False))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ConfigError(f"{field} has shape {arr.shape}; expected {want}")
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[:3].tolist()
        raise ConfigError(f"{field} holds NaN or inf (first bad indices {bad}); all entries must be finite")
    return arr


def check_rows(field: str, rows: Any, n: int) -> np.ndarray:
    """Return ``rows`` as an int64 array of row indices into ``n`` rows, at least one, or raise ConfigError (the
    ``take_rows`` of the envs, controllers and defences). A row may appear more than once and in any order: row i
    of the result is a copy of row ``rows[i]`` (the evaluator drops finished episodes with increasing indices and
    forks an episode into copies with repeated ones)."""
    arr = np.asarray(rows)
    if arr.ndim != 1 or arr.size == 0 or arr.dtype.kind not in "iu":
        raise ConfigError(f"{field}: rows has shape {arr.shape} and dtype {arr.dtype}; expected a non-empty (K,) "
                          "integer array of row indices")
    arr = arr.astype(np.int64)
    if arr.min() < 0 or arr.max() >= n:
        raise ConfigError(f"{field}: rows must be indices in [0, {n}); got {arr[:8].tolist()}"
                          + ("..." if arr.size > 8 else ""))
    return arr
