"""Action channels an attacker can target, channel-set parsing, and the attack-class label y_t.

The action is a = [pitch, roll, thrust, gain] (:data:`asgard.sim.control.CHANNELS`). An attack targets a
non-empty set of channels; its class (the label y_t the student's attack head predicts) is the single channel
it targets, or "multi" when it targets more than one (Table 1's "All"), or "none" when no attack is active.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

import numpy as np

from asgard.errors import ConfigError
from asgard.sim.control import CHANNELS

__all__ = [
    "ALL_CHANNELS_ALIAS",
    "ATTACK_CLASSES",
    "CHANNELS",
    "CHANNEL_INDEX",
    "NUM_ATTACK_CLASSES",
    "NUM_CHANNELS",
    "AttackClass",
    "attack_class",
    "channel_mask",
    "parse_channels",
]

NUM_CHANNELS: int = len(CHANNELS)
"""Number of action channels (4)."""

CHANNEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}
"""Channel name -> index in the action vector."""

ALL_CHANNELS_ALIAS: str = "all"
"""Channel-set shorthand for all four channels (Table 1's "All")."""


class AttackClass(IntEnum):
    """Attack-class label y_t: which channel(s) the active attack targets."""

    NONE = 0
    """No attack is active at this step."""
    PITCH = 1
    """Only the pitch channel (index 0) is attacked."""
    ROLL = 2
    """Only the roll channel (index 1) is attacked."""
    THRUST = 3
    """Only the thrust channel (index 2) is attacked."""
    GAIN = 4
    """Only the gain channel (index 3) is attacked."""
    MULTI = 5
    """More than one channel is attacked (e.g. Table 1's "All")."""


ATTACK_CLASSES: tuple[str, ...] = tuple(c.name.lower() for c in AttackClass)
"""Names of the attack classes, indexed by label: ("none", "pitch", "roll", "thrust", "gain", "multi")."""

NUM_ATTACK_CLASSES: int = len(ATTACK_CLASSES)
"""Number of attack classes (6)."""


def parse_channels(value: str | Iterable[str], field: str = "channels") -> tuple[str, ...]:
    """Parse a channel set into channel names in action order.

    Args:
        value: a channel name ("roll"), a comma-separated list ("pitch,roll"), the alias "all" for all four
            channels, or an iterable of channel names.
        field: name of the field being parsed, used in error messages.

    Returns:
        The distinct channel names, sorted in action-vector order (pitch, roll, thrust, gain).

    Raises:
        ConfigError: an unknown name, a repeated name, or an empty set.
    """
    if isinstance(value, str):
        names = [part.strip() for part in value.split(",")] if value.strip() else []
    else:
        try:
            names = list(value)
        except TypeError:
            raise ConfigError(
                f"{field}={value!r} is not a channel set; give a name, a comma-separated string or a list "
                f"of names from {list(CHANNELS)} (or {ALL_CHANNELS_ALIAS!r})"
            ) from None
    if names == [ALL_CHANNELS_ALIAS]:
        return CHANNELS
    if not names:
        raise ConfigError(
            f"{field}={value!r} is empty; an attack needs at least one channel from {list(CHANNELS)} "
            f"(or {ALL_CHANNELS_ALIAS!r})"
        )
    for name in names:
        if not isinstance(name, str) or name not in CHANNEL_INDEX:
            raise ConfigError(
                f"{field}: unknown channel {name!r}; allowed channels are {list(CHANNELS)} "
                f"(or {ALL_CHANNELS_ALIAS!r} alone for all four)"
            )
    if len(set(names)) != len(names):
        raise ConfigError(f"{field}={value!r} names a channel more than once; give each channel once")
    return tuple(sorted(names, key=CHANNEL_INDEX.__getitem__))


def channel_mask(channels: str | Iterable[str], field: str = "channels") -> np.ndarray:
    """Boolean mask (4,) of the channels in ``channels`` (parsed as by :func:`parse_channels`)."""
    mask = np.zeros(NUM_CHANNELS, dtype=bool)
    for name in parse_channels(channels, field):
        mask[CHANNEL_INDEX[name]] = True
    return mask


def attack_class(channel_mask: np.ndarray) -> np.ndarray:
    """Attack-class labels of channel masks.

    Args:
        channel_mask: (..., 4) bool, the attacked channels (one row per env, or a single (4,) mask).

    Returns:
        (...,) int64 labels: 0 none, 1 pitch, 2 roll, 3 thrust, 4 gain, 5 multi (see :class:`AttackClass`).
        A single (4,) mask gives a 0-d array (use ``int(...)``).

    Raises:
        ConfigError: the last axis is not of length 4 or the mask is not boolean.
    """
    mask = np.asarray(channel_mask)
    if mask.dtype != np.bool_ or mask.ndim < 1 or mask.shape[-1] != NUM_CHANNELS:
        raise ConfigError(
            f"channel_mask has shape {mask.shape} and dtype {mask.dtype}; expected a bool array of shape "
            f"(..., {NUM_CHANNELS}) over channels {list(CHANNELS)}"
        )
    count = mask.sum(axis=-1)  # (...,)
    single = np.argmax(mask, axis=-1) + 1  # (...,) label if exactly one channel
    return np.where(count == 0, AttackClass.NONE, np.where(count == 1, single, AttackClass.MULTI)).astype(np.int64)
