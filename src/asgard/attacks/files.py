"""Attacks as JSON files, and the env settings of an attack named by preset or by file.

A file holds one attack: a concrete :class:`AttackWindow` (every episode gets exactly it, e.g. the best attack
an adaptive search found) or an :class:`AttackSpec` (a family each episode draws from, like a preset), with free
``meta`` (where it came from)::

    {"format": "asgard-attack", "version": 1, "window": {...AttackWindow...}, "meta": {...}}
    {"format": "asgard-attack", "version": 1, "spec": {...AttackSpec...}, "meta": {...}}

:func:`attack_settings` turns a preset name, ``none`` or such a file into the env's ``attack`` and
``attack_window``, so ``asgard eval --attack FILE`` replays a saved attack through the same evaluator as a preset.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from asgard.attacks.presets import PRESETS, describe_presets
from asgard.attacks.sampler import AttackSamplerConfig
from asgard.attacks.spec import AttackSpec, AttackWindow
from asgard.errors import ConfigError
from asgard.utils.config import from_plain, to_plain

__all__ = ["ATTACK_FILE_FORMAT", "ATTACK_FILE_VERSION", "attack_settings", "load_attack", "read_attack_file",
           "save_attack"]

ATTACK_FILE_FORMAT = "asgard-attack"
"""The ``format`` of an attack file."""

ATTACK_FILE_VERSION = 1
"""The ``version`` of the attack files this code writes and reads."""


def save_attack(path: Path | str, attack: AttackWindow | AttackSpec, meta: dict[str, Any] | None = None) -> Path:
    """Write ``attack`` (a window or a spec) and ``meta`` (JSON values) to ``path``; returns the path."""
    if not isinstance(attack, AttackWindow | AttackSpec):
        raise ConfigError(f"save_attack: attack={attack!r} must be an AttackWindow or an AttackSpec")
    key = "window" if isinstance(attack, AttackWindow) else "spec"
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"format": ATTACK_FILE_FORMAT, "version": ATTACK_FILE_VERSION, key: to_plain(attack), "meta": meta or {}}
    path.write_text(json.dumps(body, indent=2, allow_nan=True))
    return path


def read_attack_file(path: Path | str) -> tuple[AttackWindow | AttackSpec, dict[str, Any]]:
    """The attack in the file at ``path`` and its ``meta``.

    Raises:
        ConfigError: the file is missing, not JSON, not an attack file of this version, or its attack is invalid.
    """
    path = Path(path)
    try:
        body = json.loads(path.read_text())
    except OSError as err:
        raise ConfigError(f"attack file {path}: cannot be read ({err})") from None
    except ValueError as err:
        raise ConfigError(f"attack file {path}: not JSON ({err})") from None
    if not isinstance(body, dict) or body.get("format") != ATTACK_FILE_FORMAT:
        raise ConfigError(f"attack file {path}: 'format' must be {ATTACK_FILE_FORMAT!r}")
    if body.get("version") != ATTACK_FILE_VERSION:
        raise ConfigError(f"attack file {path}: version {body.get('version')!r}; this code reads version "
                          f"{ATTACK_FILE_VERSION}")
    kinds = [k for k in ("window", "spec") if k in body]
    if len(kinds) != 1:
        raise ConfigError(f"attack file {path}: give exactly one of 'window' (one attack) or 'spec' (a family)")
    cls = AttackWindow if kinds[0] == "window" else AttackSpec
    try:
        attack = from_plain(cls, body[kinds[0]], f"{path.name}:{kinds[0]}")
    except TypeError as err:  # a required field missing
        raise ConfigError(f"attack file {path}: {kinds[0]} is not a complete {cls.__name__} ({err})") from None
    return attack, dict(body.get("meta") or {})


def load_attack(path: Path | str) -> AttackWindow | AttackSpec:
    """The attack in the file at ``path`` (see :func:`read_attack_file`)."""
    return read_attack_file(path)[0]


def attack_settings(attack: str | Path) -> tuple[AttackSamplerConfig, AttackWindow | None]:
    """The env's ``(attack, attack_window)`` under which every episode is attacked by ``attack``.

    Args:
        attack: ``none``, a preset name (``asgard.attacks.PRESETS``) or the path of an attack file (``.json``).

    Raises:
        ConfigError: neither a preset nor an attack file.
    """
    none = AttackSamplerConfig(p_attack=0.0, presets=())
    if isinstance(attack, str) and attack == "none":
        return none, None
    if isinstance(attack, str) and attack in PRESETS:
        return AttackSamplerConfig(p_attack=1.0, presets=(attack,)), None
    if Path(attack).suffix == ".json":
        loaded = load_attack(attack)
        if isinstance(loaded, AttackWindow):
            return none, loaded
        return AttackSamplerConfig(p_attack=1.0, presets=(loaded,)), None
    raise ConfigError(f"attack {str(attack)!r} is neither none, a preset ({describe_presets()}) nor an attack file "
                      f"(.json, asgard.attacks.files)")
