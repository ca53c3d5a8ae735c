"""Attack specifications (a family to draw from) and attack windows (one concrete attack).

An :class:`AttackSpec` is one row of Table 1 (or a stealthy variant, or a zoo attack): target channels, a bias
range per channel, a duration range and a bias profile. An :class:`AttackWindow` is one concrete attack drawn
from a spec (or written by a user: "an explicit window and bias"): the final bias per channel, when it starts,
how long it lasts, and how the bias builds up.

Profiles (``b`` the window's final bias on a channel, ``e`` the seconds since the window started):

* constant: ``b`` for the whole window;
* ramp: ``sign(b) * min(|b|, ramp_rate * e)`` (0 at the first attacked step, growing at ``ramp_rate`` per s);
* step: ``sign(b) * min(|b|, step_size * (floor(e / step_interval_s) + 1))`` (one increment at the first
  attacked step, another every ``step_interval_s``).

The magnitude never exceeds ``|b|``, so a bias drawn inside a channel's range stays inside it.

Attacks beyond the paper (the zoo, :mod:`asgard.attacks.zoo`) are *extended* attacks. The attacker intercepts
the clean action ``a`` and sends, on each target channel,

    ``a' = a + clip(k * s - a + p(e) + w(e) + n(e), -B, B)``

with ``s`` the intercepted ``source`` (the clean action now, or a frozen / replayed earlier one), ``k`` the
``scale`` (1: none; -1: sign flip), ``p`` the profile above or one of the extended ones below, ``w`` a random
walk and ``n`` per-step noise, and ``B`` the channel's bound (Table 1's). The bias ``a' - a`` is clipped to
``[-B, B]``: the additive terms are drawn inside the bound, but the non-additive ones (a sign flip's ``-2a``, a
scaling's ``(k - 1) a``, a frozen action's ``s - a``) and sums of terms can leave it, and the attacker's budget is
the bound. Extended profiles:

* sinusoid: ``b * sin(2 pi f e + phi)`` (amplitude ``|b|``, frequency ``f``, phase ``phi``);
* pulse: ``b`` during the first ``duty * period`` of every period (from the window's start), else 0;
* levels: piecewise constant, the window split into equal segments with one level each;
* zero: no additive bias of its own (a pure sign flip, scaling, freeze or replay, or only walk / noise).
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
from asgard.errors import ConfigError, check_enum, check_positive

__all__ = [
    "MAX_REPLAY_S",
    "MAX_SEGMENTS",
    "PAPER_PROFILES",
    "PROFILE_CODES",
    "SCALE_LIMIT",
    "AttackSpec",
    "AttackWindow",
    "Profile",
    "Source",
    "parse_profile",
    "parse_source",
]


class Profile(str, Enum):
    """How an attack's bias builds up over its window."""

    CONSTANT = "constant"
    """The full bias for the whole window (Table 1)."""
    RAMP = "ramp"
    """Bias magnitude grows at a fixed rate (bias units per second) up to the drawn bias (stealthy)."""
    STEP = "step"
    """Bias magnitude grows by fixed increments at fixed intervals up to the drawn bias (stealthy)."""
    SINUSOID = "sinusoid"
    """``b * sin(2 pi f e + phi)``: an oscillating bias (extended). The attacker needs write access to the
    command and a clock, nothing more: it never reads the command it corrupts."""
    PULSE = "pulse"
    """``b`` for the first ``duty`` of every ``period``, 0 for the rest (extended). Write access and a timer; the
    off phases let a detector that waits for a sustained bias reset."""
    LEVELS = "levels"
    """Piecewise constant: the window in equal segments, one level each (extended; the adaptive attacker's
    parameterisation). Write access, a timer and a schedule of offsets."""
    ZERO = "zero"
    """No additive bias of its own (extended): the attack is its ``scale``, ``source``, walk or noise."""


PROFILE_CODES: dict[Profile, int] = {Profile.CONSTANT: 0, Profile.RAMP: 1, Profile.STEP: 2, Profile.SINUSOID: 3,
                                     Profile.PULSE: 4, Profile.LEVELS: 5, Profile.ZERO: 6}
"""Integer code of each profile, as stored in :class:`~asgard.attacks.injector.BatchWindows`."""

PAPER_PROFILES: tuple[Profile, ...] = (Profile.CONSTANT, Profile.RAMP, Profile.STEP)
"""The profiles of the paper's attacks (Table 1 and the stealthy ones): an attack with only these and no other
extended term is injected exactly as before the zoo existed."""


class Source(str, Enum):
    """What the attacker's ``scale`` multiplies: the clean action now, or one it intercepted earlier."""

    CLEAN = "clean"
    """The clean action of this step (with ``scale`` 1: a purely additive attack)."""
    FREEZE = "freeze"
    """The last clean action before the window, held for the whole window (the clean action of the window's
    first step if it starts at step 0). The attacker must read the command stream, keep one command and drop the
    new ones: a man-in-the-middle on the command link."""
    REPLAY = "replay"
    """The clean actions of the ``replay_s`` seconds before the window, replayed in a loop (fewer if the window
    starts earlier; the first clean action if it starts at step 0). The attacker must record the command stream
    (``replay_s * ctrl_hz`` commands) and inject the recording: a classic replay attack on an unauthenticated
    link, which looks like plausible commands to anything that checks their range."""


def parse_source(value: Source | str, field: str = "source") -> Source:
    """Return ``value`` as a :class:`Source`, or raise ConfigError listing the allowed names."""
    return check_enum(field, value, Source)


MAX_SEGMENTS: int = 8
"""Most segments of a ``levels`` profile."""

MAX_REPLAY_S: float = 10.0
"""Longest recorded stretch a ``replay`` source replays, s."""

SCALE_LIMIT: float = 3.0
"""Largest ``|scale|`` an attack may apply to the intercepted action (the zoo's scaling draws ``k`` in
[0, 3]; its sign flip is ``k = -1``)."""


def parse_profile(value: Profile | str, field: str = "profile") -> Profile:
    """Return ``value`` as a :class:`Profile`, or raise ConfigError listing the allowed names."""
    return check_enum(field, value, Profile)


_PAPER_PARAMS: dict[str, tuple[Profile, ...]] = {
    "ramp_rate": (Profile.RAMP,),
    "step_size": (Profile.STEP,),
    "step_interval_s": (Profile.STEP,),
}
"""The paper's profile parameters and the profiles that use them (positive numbers)."""


def _check_presence(owner: str, profile: Profile, values: dict[str, object],
                    users: dict[str, tuple[Profile, ...]], optional: tuple[str, ...] = ()) -> None:
    """Each profile parameter is required by the profiles that use it and refused by the others (nothing is
    ignored); those in ``optional`` may be left as None by their users too."""
    for name, value in values.items():
        if profile in users[name]:
            if value is None and name not in optional:
                raise ConfigError(f"{owner}.{name} is required with profile={profile.value!r}")
        elif value is not None:
            names = " or ".join(repr(p.value) for p in users[name])
            raise ConfigError(
                f"{owner}.{name}={value!r} is only used with profile={names}, but profile="
                f"{profile.value!r}; leave it as None"
            )


def _check_profile_params(
    owner: str,
    profile: Profile,
    ramp_rate: float | None,
    step_size: float | None,
    step_interval_s: float | None,
) -> None:
    """The paper's profile parameters: each required by its profile, refused by the others, positive."""
    values = {"ramp_rate": ramp_rate, "step_size": step_size, "step_interval_s": step_interval_s}
    _check_presence(owner, profile, values, _PAPER_PARAMS)
    for name, value in values.items():
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
                raise ConfigError(f"{owner}.{name}={value!r} must be a number")
            check_positive(f"{owner}.{name}", float(value))


def _check_range(field: str, value: object, low: float, high: float, *, open_low: bool = False) -> tuple[float, float]:
    """``value`` as a (lo, hi) pair of finite numbers with ``low <= lo <= hi <= high`` (``low < lo`` if
    ``open_low``); lo == hi is a fixed value."""
    try:
        lo, hi = (_check_number(f"{field}[{i}]", v) for i, v in enumerate(value))  # type: ignore[union-attr]
    except (TypeError, ValueError) as err:
        if isinstance(err, ConfigError):
            raise
        raise ConfigError(f"{field}={value!r} must be a (low, high) pair of numbers") from None
    bad_low = lo <= low if open_low else lo < low
    if bad_low or hi > high or lo > hi:
        raise ConfigError(f"{field}=({lo}, {hi}) must satisfy {low} {'<' if open_low else '<='} low <= high <= "
                          f"{high}")
    return lo, hi


def _check_scalar(field: str, value: object, low: float, high: float, *, open_low: bool = True) -> float:
    """``value`` as a finite number in ``(low, high]`` (``[low, high]`` unless ``open_low``)."""
    v = _check_number(field, value)
    if (v <= low if open_low else v < low) or v > high:
        raise ConfigError(f"{field}={v} must lie in {'(' if open_low else '['}{low}, {high}]")
    return v


def _check_int(field: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not low <= int(value) <= high:
        raise ConfigError(f"{field}={value!r} must be an integer in [{low}, {high}]")
    return int(value)


def _check_vector(field: str, value: object, low: float, high: float) -> tuple[float, float, float, float]:
    """``value`` as one finite number in ``[low, high]`` per action channel."""
    try:
        vals = [_check_number(f"{field}[{i}]", v) for i, v in enumerate(value)]  # type: ignore[union-attr]
    except TypeError:
        raise ConfigError(f"{field}={value!r} must be {NUM_CHANNELS} numbers, one per channel {list(CHANNELS)}") \
            from None
    if len(vals) != NUM_CHANNELS:
        raise ConfigError(f"{field} has {len(vals)} entries; expected {NUM_CHANNELS}, one per channel "
                          f"{list(CHANNELS)}")
    for i, v in enumerate(vals):
        if not low <= v <= high:
            raise ConfigError(f"{field}[{i}]={v} must lie in [{low}, {high}]")
    return tuple(vals)  # type: ignore[return-value]


def _check_off_target(field: str, vals: Sequence[float], channels: tuple[str, ...], neutral: float) -> None:
    for i, name in enumerate(CHANNELS):
        if name not in channels and vals[i] != neutral:
            raise ConfigError(f"{field}[{i}]={vals[i]} is on channel {name!r}, which is not in channels="
                              f"{list(channels)}; non-target channels must have {neutral}")


_SPEC_PARAMS: dict[str, tuple[Profile, ...]] = {
    "frequency_hz": (Profile.SINUSOID,),
    "period_s": (Profile.PULSE,),
    "duty": (Profile.PULSE,),
    "segments": (Profile.LEVELS,),
}
"""The extended profiles' parameters of an :class:`AttackSpec` and the profiles that use them."""

_WINDOW_PARAMS: dict[str, tuple[Profile, ...]] = {
    "frequency_hz": (Profile.SINUSOID,),
    "phase_rad": (Profile.SINUSOID,),
    "period_s": (Profile.PULSE,),
    "duty": (Profile.PULSE,),
    "levels": (Profile.LEVELS,),
}
"""The extended profiles' parameters of an :class:`AttackWindow` and the profiles that use them."""


def _check_replay(owner: str, source: Source, replay_s: object) -> None:
    if source is Source.REPLAY:
        if replay_s is None:
            raise ConfigError(f"{owner}.replay_s is required with source='replay'")
        _check_scalar(f"{owner}.replay_s", replay_s, 0.0, MAX_REPLAY_S)
    elif replay_s is not None:
        raise ConfigError(f"{owner}.replay_s={replay_s!r} is only used with source='replay', but source="
                          f"{source.value!r}; leave it as None")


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
    frequency_hz: tuple[float, float] | None = None
    """Range of the sinusoid's frequency, Hz, drawn uniformly per window (its phase uniformly in [0, 2 pi));
    required with ``profile="sinusoid"``, else None. The drawn bias is the amplitude."""
    period_s: tuple[float, float] | None = None
    """Range of the pulse train's period, s, drawn uniformly per window; required with ``profile="pulse"``."""
    duty: tuple[float, float] | None = None
    """Range of the pulse train's duty cycle (the "on" fraction of a period), in (0, 1]; required with
    ``profile="pulse"``. The drawn bias is the level of the "on" phase."""
    segments: int | None = None
    """Segments of a ``levels`` profile (1 to :data:`MAX_SEGMENTS`), each level drawn uniformly in the channel's
    range; required with ``profile="levels"``."""
    scale: tuple[float, float] | None = None
    """Range of the gain k on the intercepted ``source`` (a' = k * source + ...), drawn uniformly per target
    channel, inside [-:data:`SCALE_LIMIT`, :data:`SCALE_LIMIT`]; (-1, -1) is a sign flip. None: k = 1."""
    source: Source = Source.CLEAN
    """What the scale multiplies: the clean action now, a frozen one or a replayed stretch (:class:`Source`)."""
    replay_s: float | None = None
    """Length of the replayed stretch, s, in (0, :data:`MAX_REPLAY_S`]; required with ``source="replay"``."""
    walk_rate: float | None = None
    """Random walk added to the bias: its standard deviation after 1 s (before clipping), as a fraction of the
    channel's bound (the walk starts at 0 and is clipped to the bound; per-step increments uniform). None: no
    walk."""
    noise: float | None = None
    """Per-step noise added to the bias, uniform in +-(noise * the channel's bound), noise in (0, 1]. None: no
    noise."""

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
        self._check_extended(owner)

    def _check_extended(self, owner: str) -> None:
        """Validate (and normalise) the zoo's fields; an extended spec needs symmetric ranges (its bound)."""
        profile = self.profile
        values = {"frequency_hz": self.frequency_hz, "period_s": self.period_s, "duty": self.duty,
                  "segments": self.segments}
        _check_presence(owner, profile, values, _SPEC_PARAMS)
        inf = math.inf
        if self.frequency_hz is not None:
            object.__setattr__(self, "frequency_hz",
                               _check_range(f"{owner}.frequency_hz", self.frequency_hz, 0.0, inf, open_low=True))
        if self.period_s is not None:
            object.__setattr__(self, "period_s", _check_range(f"{owner}.period_s", self.period_s, 0.0, inf,
                                                              open_low=True))
        if self.duty is not None:
            object.__setattr__(self, "duty", _check_range(f"{owner}.duty", self.duty, 0.0, 1.0, open_low=True))
        if self.segments is not None:
            _check_int(f"{owner}.segments", self.segments, 1, MAX_SEGMENTS)
        if self.scale is not None:
            object.__setattr__(self, "scale", _check_range(f"{owner}.scale", self.scale, -SCALE_LIMIT, SCALE_LIMIT))
        object.__setattr__(self, "source", parse_source(self.source, f"{owner}.source"))
        _check_replay(owner, self.source, self.replay_s)
        if self.walk_rate is not None:
            object.__setattr__(self, "walk_rate", _check_scalar(f"{owner}.walk_rate", self.walk_rate, 0.0, inf))
        if self.noise is not None:
            object.__setattr__(self, "noise", _check_scalar(f"{owner}.noise", self.noise, 0.0, 1.0))
        if self.extended:
            for c, (lo, hi) in zip(self.channels, self.bias_range, strict=True):
                if lo != -hi:
                    raise ConfigError(
                        f"{owner}.bias_range=({lo}, {hi}) for channel {c!r}: an extended attack (profile "
                        f"{profile.value!r}, scale, source, walk or noise) clips its bias to the channel's bound "
                        f"+-B, so its range must be symmetric (-B, B)"
                    )

    @property
    def extended(self) -> bool:
        """Whether this is a zoo attack (an extended profile, a scale, a frozen/replayed source, walk or noise):
        its bias is clipped to :attr:`bound`. The paper's attacks are not."""
        return (self.profile not in PAPER_PROFILES or self.scale is not None or self.source is not Source.CLEAN
                or self.walk_rate is not None or self.noise is not None)

    @property
    def bound(self) -> np.ndarray:
        """(4,) the largest |received - clean| per action channel: the range's high end (0 off target)."""
        return np.abs(self.high)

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
    frequency_hz: float | None = None
    """Sinusoid frequency, Hz (> 0); required with ``profile="sinusoid"`` (``bias`` is its amplitude)."""
    phase_rad: float | None = None
    """Sinusoid phase at the window's first step, rad; optional with ``profile="sinusoid"`` (None: 0)."""
    period_s: float | None = None
    """Pulse period, s (> 0); required with ``profile="pulse"`` (``bias`` is the level of the "on" phase)."""
    duty: float | None = None
    """Pulse duty cycle in (0, 1], the "on" fraction of each period; required with ``profile="pulse"``."""
    levels: tuple[tuple[float, float, float, float], ...] | None = None
    """Levels of a ``levels`` profile: one bias per action channel for each of 1 to :data:`MAX_SEGMENTS` equal
    segments of the window (0 on non-target channels); required with ``profile="levels"`` (``bias`` is then 0)."""
    scale: tuple[float, float, float, float] | None = None
    """Gain k on the intercepted ``source`` per action channel, in [-:data:`SCALE_LIMIT`, :data:`SCALE_LIMIT`]
    (1 on non-target channels); None: k = 1."""
    source: Source = Source.CLEAN
    """What the scale multiplies (:class:`Source`)."""
    replay_s: float | None = None
    """Length of the replayed stretch, s; required with ``source="replay"``."""
    walk_sigma: tuple[float, float, float, float] | None = None
    """Random walk per action channel: its standard deviation after 1 s before clipping, action units per
    sqrt(s) (>= 0; 0 on non-target channels); None: no walk."""
    noise: tuple[float, float, float, float] | None = None
    """Per-step uniform noise amplitude per action channel, action units (>= 0; 0 on non-target channels);
    None: no noise."""
    noise_seed: int | None = None
    """Key of the walk's and the noise's random stream (an integer >= 0); required with ``walk_sigma`` or
    ``noise``, else None. Every env given this window draws the same stream."""
    bound: tuple[float, float, float, float] | None = None
    """The largest |received - clean| per action channel, action units (> 0 on target channels, 0 elsewhere):
    the bias is clipped to +-bound. Required by an extended window (an extended profile, a scale, a frozen or
    replayed source, walk or noise); a window with a bound is extended (clipped)."""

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
        self._check_extended(owner, channels)

    def _check_extended(self, owner: str, channels: tuple[str, ...]) -> None:
        """Validate (and normalise) the zoo's fields: every explicit value inside the bound."""
        profile = self.profile
        values = {"frequency_hz": self.frequency_hz, "phase_rad": self.phase_rad, "period_s": self.period_s,
                  "duty": self.duty, "levels": self.levels}
        _check_presence(owner, profile, values, _WINDOW_PARAMS, optional=("phase_rad",))
        inf = math.inf
        if self.frequency_hz is not None:
            object.__setattr__(self, "frequency_hz", _check_scalar(f"{owner}.frequency_hz", self.frequency_hz, 0, inf))
        if self.phase_rad is not None:
            object.__setattr__(self, "phase_rad", _check_number(f"{owner}.phase_rad", self.phase_rad))
        if self.period_s is not None:
            object.__setattr__(self, "period_s", _check_scalar(f"{owner}.period_s", self.period_s, 0, inf))
        if self.duty is not None:
            object.__setattr__(self, "duty", _check_scalar(f"{owner}.duty", self.duty, 0.0, 1.0))
        if profile in (Profile.LEVELS, Profile.ZERO) and any(self.bias):
            raise ConfigError(f"{owner}.bias={self.bias} must be all 0 with profile={profile.value!r} (the levels "
                              f"profile takes its values from levels, the zero profile has none)")
        if self.levels is not None:
            try:
                rows = list(self.levels)
            except TypeError:
                raise ConfigError(f"{owner}.levels={self.levels!r} must be a list of levels") from None
            if not 1 <= len(rows) <= MAX_SEGMENTS:
                raise ConfigError(f"{owner}.levels has {len(rows)} segments; give 1 to {MAX_SEGMENTS}")
            levels = tuple(_check_vector(f"{owner}.levels[{j}]", row, -inf, inf) for j, row in enumerate(rows))
            for j, row in enumerate(levels):
                _check_off_target(f"{owner}.levels[{j}]", row, channels, 0.0)
            object.__setattr__(self, "levels", levels)
        if self.scale is not None:
            scale = _check_vector(f"{owner}.scale", self.scale, -SCALE_LIMIT, SCALE_LIMIT)
            _check_off_target(f"{owner}.scale", scale, channels, 1.0)
            object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "source", parse_source(self.source, f"{owner}.source"))
        _check_replay(owner, self.source, self.replay_s)
        for name in ("walk_sigma", "noise"):
            if getattr(self, name) is not None:
                vec = _check_vector(f"{owner}.{name}", getattr(self, name), 0.0, inf)
                _check_off_target(f"{owner}.{name}", vec, channels, 0.0)
                object.__setattr__(self, name, vec)
        stochastic = self.walk_sigma is not None or self.noise is not None
        if stochastic and self.noise_seed is None:
            raise ConfigError(f"{owner}.noise_seed is required with walk_sigma or noise (the key of their stream)")
        if not stochastic and self.noise_seed is not None:
            raise ConfigError(f"{owner}.noise_seed={self.noise_seed!r} is only used with walk_sigma or noise; "
                              f"leave it as None")
        if self.noise_seed is not None:
            _check_int(f"{owner}.noise_seed", self.noise_seed, 0, 2**62)
        needs_bound = (profile not in PAPER_PROFILES or self.scale is not None or self.source is not Source.CLEAN
                       or stochastic)
        if self.bound is None:
            if needs_bound:
                raise ConfigError(f"{owner}.bound is required by an extended window (profile {profile.value!r}, "
                                  f"scale, source, walk or noise): the largest |received - clean| per channel")
            return
        bound = _check_vector(f"{owner}.bound", self.bound, 0.0, inf)
        _check_off_target(f"{owner}.bound", bound, channels, 0.0)
        for c in channels:
            i = CHANNEL_INDEX[c]
            if bound[i] <= 0:
                raise ConfigError(f"{owner}.bound[{i}]={bound[i]} must be > 0 on target channel {c!r}")
            if abs(self.bias[i]) > bound[i]:
                raise ConfigError(f"{owner}.bias[{i}]={self.bias[i]} is outside bound[{i}]={bound[i]}")
            for j, row in enumerate(self.levels or ()):
                if abs(row[i]) > bound[i]:
                    raise ConfigError(f"{owner}.levels[{j}][{i}]={row[i]} is outside bound[{i}]={bound[i]}")
        object.__setattr__(self, "bound", bound)

    @property
    def extended(self) -> bool:
        """Whether this window takes the extended injection path (it has a ``bound``; see the module doc)."""
        return self.bound is not None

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
