"""Attack specifications (a family to draw from) and attack windows (one concrete attack).

An :class:`AttackSpec` is one row of Table 1 (or a stealthy variant): target channels, a bias range per
channel, a duration range and a bias profile. An :class:`AttackWindow` is one concrete attack drawn from a
spec (or written by a user: "an explicit window and bias"): the final bias per channel, when it starts,
how long it lasts, and how the bias builds up.

Profiles (``b`` the window's final bias on a channel, ``e`` the seconds since the window started):

* constant: ``b`` for the whole window;
* ramp: ``sign(b) * min(|b|, ramp_rate * e)`` (0 at the first attacked step, growing at ``ramp_rate`` per s);
* step: ``sign(b) * min(|b|, step_size * (floor(e / step_interval_s) + 1))`` (one increment at the first
  attacked step, another every ``step_interval_s``).

The magnitude never exceeds ``|b|``, so a bias drawn inside a channel's range stays inside it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np

from asgard.attacks.channels import (
    ALL_CHANNELS_ALIAS,
    CHANNEL_INDEX,
    CHANNELS,
    NUM_CHANNELS,
    attack_class,
    channel_mask,
    parse_channels,
)
from asgard.errors import ConfigError, check_choice, check_positive

__all__ = ["PROFILE_CODES", "AttackSpec", "AttackWindow", "Profile", "parse_profile"]


class Profile(str, Enum):
    """How an attack's bias builds up over its window."""

    CONSTANT = "constant"
    """The full bias for the whole window (Table 1)."""
    RAMP = "ramp"
    """Bias magnitude grows at a fixed rate (bias units per second) up to the drawn bias (stealthy)."""
    STEP = "step"
    """Bias magnitude grows by fixed increments at fixed intervals up to the drawn bias (stealthy)."""


PROFILE_CODES: dict[Profile, int] = {Profile.CONSTANT: 0, Profile.RAMP: 1, Profile.STEP: 2}
"""Integer code of each profile, as stored in :class:`~asgard.attacks.injector.BatchWindows`."""


def parse_profile(value: Profile | str, field: str = "profile") -> Profile:
    """Return ``value`` as a :class:`Profile`, or raise ConfigError listing the allowed names."""
    if isinstance(value, Profile):
        return value
    check_choice(field, value, [p.value for p in Profile])
    return Profile(value)


def _check_profile_params(
    owner: str,
    profile: Profile,
    ramp_rate: float | None,
    step_size: float | None,
    step_interval_s: float | None,
) -> None:
    """Each profile parameter is required by its profile and refused by the others (nothing is ignored)."""
    needed = {
        "ramp_rate": profile is Profile.RAMP,
        "step_size": profile is Profile.STEP,
        "step_interval_s": profile is Profile.STEP,
    }
    values = {"ramp_rate": ramp_rate, "step_size": step_size, "step_interval_s": step_interval_s}
    for name, value in values.items():
        if needed[name]:
            if value is None:
                raise ConfigError(f"{owner}.{name} is required with profile={profile.value!r}")
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
                raise ConfigError(f"{owner}.{name}={value!r} must be a number")
            check_positive(f"{owner}.{name}", float(value))
        elif value is not None:
            users = "ramp" if name == "ramp_rate" else "step"
            raise ConfigError(
                f"{owner}.{name}={value!r} is only used with profile={users!r}, but profile="
                f"{profile.value!r}; leave it as None"
            )


def _given_order(channels: str | Iterable[str]) -> tuple[str, ...]:
    """Channel names in the order given (``channels`` already validated by :func:`parse_channels`)."""
    if isinstance(channels, str):
        return CHANNELS if channels.strip() == ALL_CHANNELS_ALIAS else tuple(p.strip() for p in channels.split(","))
    names = tuple(channels)
    return CHANNELS if names == (ALL_CHANNELS_ALIAS,) else names


def _check_number(field: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(f"{field}={value!r} must be a finite number")
    if not math.isfinite(float(value)):
        raise ConfigError(f"{field}={value!r} must be a finite number")
    return float(value)


@dataclass(frozen=True)
class AttackSpec:
    """A family of attacks to draw from: one row of Table 1, or a stealthy variant.

    ``channels`` and ``bias_range`` are stored in action-vector order (pitch, roll, thrust, gain); if given in
    another order, both are reordered together.
    """

    name: str
    """Name of the attack (e.g. "pitch", "all", "roll-ramp")."""
    channels: tuple[str, ...]
    """Target channels (names from ``CHANNELS``, non-empty, distinct; "all" is accepted for all four)."""
    bias_range: tuple[tuple[float, float], ...]
    """(low, high) bias range per target channel, in action units (the policy's output lives in [-1, 1]);
    finite with low < high. The final bias of each channel is drawn uniformly in [low, high)."""
    max_duration_s: float
    """Longest attack window, s (Table 1's "max" duration)."""
    min_duration_s: float = 10.0
    """Shortest attack window, s; 0 < min_duration_s <= max_duration_s. The paper only gives a maximum;
    the default of 10 s keeps drawn attacks long enough to matter."""
    profile: Profile = Profile.CONSTANT
    """How the bias builds up over the window."""
    ramp_rate: float | None = None
    """Growth rate of the bias magnitude, action units per s; required with ``profile="ramp"``, else None."""
    step_size: float | None = None
    """Bias increment per step, action units; required with ``profile="step"``, else None."""
    step_interval_s: float | None = None
    """Time between increments, s; required with ``profile="step"``, else None."""

    def __post_init__(self) -> None:
        owner = f"AttackSpec({self.name!r})" if isinstance(self.name, str) else "AttackSpec"
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"AttackSpec.name={self.name!r} must be a non-empty string")
        parsed = parse_channels(self.channels, f"{owner}.channels")
        given = _given_order(self.channels)  # the channels in the order the ranges were given
        try:
            ranges = [tuple(pair) for pair in self.bias_range]
        except TypeError:
            raise ConfigError(
                f"{owner}.bias_range={self.bias_range!r} must be one (low, high) pair per channel"
            ) from None
        if len(ranges) != len(parsed) or any(len(pair) != 2 for pair in ranges):
            raise ConfigError(
                f"{owner}.bias_range={self.bias_range!r} must hold one (low, high) pair per channel of "
                f"{list(given)}: {len(parsed)} pair(s)"
            )
        by_name: dict[str, tuple[float, float]] = {}
        for i, (low, high) in enumerate(ranges):
            low_f = _check_number(f"{owner}.bias_range[{i}].low", low)
            high_f = _check_number(f"{owner}.bias_range[{i}].high", high)
            if not low_f < high_f:
                raise ConfigError(
                    f"{owner}.bias_range[{i}]=({low!r}, {high!r}) for channel {given[i]!r} is empty or "
                    f"inverted; need low < high"
                )
            by_name[given[i]] = (low_f, high_f)
        checked = [by_name[name] for name in parsed]
        object.__setattr__(self, "channels", parsed)
        object.__setattr__(self, "bias_range", tuple(checked))
        check_positive(f"{owner}.max_duration_s", _check_number(f"{owner}.max_duration_s", self.max_duration_s))
        check_positive(f"{owner}.min_duration_s", _check_number(f"{owner}.min_duration_s", self.min_duration_s))
        if self.min_duration_s > self.max_duration_s:
            raise ConfigError(
                f"{owner}.min_duration_s={self.min_duration_s} exceeds max_duration_s={self.max_duration_s}; "
                f"need 0 < min_duration_s <= max_duration_s"
            )
        object.__setattr__(self, "profile", parse_profile(self.profile, f"{owner}.profile"))
        _check_profile_params(owner, self.profile, self.ramp_rate, self.step_size, self.step_interval_s)

    @property
    def label(self) -> int:
        """Attack-class label y_t of this attack while active (see :class:`~asgard.attacks.AttackClass`)."""
        return int(attack_class(channel_mask(self.channels)))

    @property
    def low(self) -> np.ndarray:
        """(4,) lower bias bound per action channel (0 on channels this spec does not target)."""
        out = np.zeros(NUM_CHANNELS)
        for c, (lo, _) in zip(self.channels, self.bias_range, strict=True):
            out[CHANNEL_INDEX[c]] = lo
        return out

    @property
    def high(self) -> np.ndarray:
        """(4,) upper bias bound per action channel (0 on channels this spec does not target)."""
        out = np.zeros(NUM_CHANNELS)
        for c, (_, hi) in zip(self.channels, self.bias_range, strict=True):
            out[CHANNEL_INDEX[c]] = hi
        return out


@dataclass(frozen=True)
class AttackWindow:
    """One concrete attack on one episode: drawn from an :class:`AttackSpec` or written by a user.

    The window covers the control steps ``round(start_s * ctrl_hz) <= step < that + round(duration_s *
    ctrl_hz)`` (times are put on the control grid by rounding to the nearest step).
    """

    channels: tuple[str, ...]
    """Target channels (names from ``CHANNELS``; "all" for all four); stored in action order."""
    bias: tuple[float, float, float, float]
    """Final bias per action channel [pitch, roll, thrust, gain], action units; 0 on non-target channels."""
    start_s: float
    """Window start, s since the episode began (>= 0)."""
    duration_s: float
    """Window length, s (> 0)."""
    profile: Profile = Profile.CONSTANT
    """How the bias builds up over the window."""
    ramp_rate: float | None = None
    """Growth rate of the bias magnitude, action units per s; required with ``profile="ramp"``, else None."""
    step_size: float | None = None
    """Bias increment per step, action units; required with ``profile="step"``, else None."""
    step_interval_s: float | None = None
    """Time between increments, s; required with ``profile="step"``, else None."""

    def __post_init__(self) -> None:
        owner = "AttackWindow"
        channels = parse_channels(self.channels, f"{owner}.channels")
        object.__setattr__(self, "channels", channels)
        try:
            bias = [_check_number(f"{owner}.bias[{i}]", b) for i, b in enumerate(self.bias)]
        except TypeError:
            raise ConfigError(
                f"{owner}.bias={self.bias!r} must be {NUM_CHANNELS} numbers, one per channel {list(CHANNELS)}"
            ) from None
        if len(bias) != NUM_CHANNELS:
            raise ConfigError(
                f"{owner}.bias has {len(bias)} entries; expected {NUM_CHANNELS}, one per channel "
                f"{list(CHANNELS)} (0 on channels not attacked)"
            )
        for i, name in enumerate(CHANNELS):
            if name not in channels and bias[i] != 0.0:
                raise ConfigError(
                    f"{owner}.bias[{i}]={bias[i]} is on channel {name!r}, which is not in channels="
                    f"{list(channels)}; non-target channels must have bias 0"
                )
        object.__setattr__(self, "bias", tuple(bias))
        start = _check_number(f"{owner}.start_s", self.start_s)
        check_positive(f"{owner}.start_s", start, allow_zero=True)
        check_positive(f"{owner}.duration_s", _check_number(f"{owner}.duration_s", self.duration_s))
        object.__setattr__(self, "profile", parse_profile(self.profile, f"{owner}.profile"))
        _check_profile_params(owner, self.profile, self.ramp_rate, self.step_size, self.step_interval_s)

    @classmethod
    def on_channels(
        cls,
        channels: str | Iterable[str],
        values: float | Sequence[float],
        start_s: float,
        duration_s: float,
        profile: Profile | str = Profile.CONSTANT,
        ramp_rate: float | None = None,
        step_size: float | None = None,
        step_interval_s: float | None = None,
    ) -> AttackWindow:
        """Build a window from per-target-channel bias values.

        Args:
            channels: target channels (as for :func:`~asgard.attacks.parse_channels`).
            values: one bias for every target channel, or one per target channel in action order.
            start_s: window start, s.
            duration_s: window length, s.
            profile: bias profile.
            ramp_rate: ramp growth rate, action units per s (ramp only).
            step_size: step increment, action units (step only).
            step_interval_s: time between increments, s (step only).
        """
        names = parse_channels(channels, "AttackWindow.channels")
        vals = [values] * len(names) if np.ndim(values) == 0 else list(values)  # type: ignore[arg-type]
        if len(vals) != len(names):
            raise ConfigError(f"AttackWindow values={values!r} must be one number or one per channel of {list(names)}")
        bias = [0.0] * NUM_CHANNELS
        for name, v in zip(names, vals, strict=True):
            bias[CHANNEL_INDEX[name]] = v
        return cls(names, tuple(bias), start_s, duration_s, profile, ramp_rate, step_size, step_interval_s)  # type: ignore[arg-type]

    @property
    def label(self) -> int:
        """Attack-class label y_t of this attack while active."""
        return int(attack_class(channel_mask(self.channels)))

    @property
    def end_s(self) -> float:
        """Window end, s since the episode began (``start_s + duration_s``)."""
        return self.start_s + self.duration_s
