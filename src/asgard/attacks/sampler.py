"""Drawing attack windows for a batch of episodes, and building windows from explicit ones.

Per env, :meth:`AttackSampler.sample` draws: attacked or not (probability ``p_attack``); which preset
(uniformly, or by ``weights``); the final bias of each target channel uniformly in its range (independently
per channel, so "all" gets four independent biases); the duration uniformly in [min_duration_s,
max_duration_s]; and the start uniformly over the control steps that keep the whole window inside the
mission (start + duration <= mission duration). Times are put on the control grid: durations rounded to the
nearest step, the mission's length rounded down to whole steps.

Every random number comes from the ``rng`` passed in, in a fixed order, so the same seed gives the same
windows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from asgard.attacks.channels import CHANNEL_INDEX, NUM_CHANNELS, attack_class
from asgard.attacks.injector import SOURCE_CODES, BatchWindows, extended_columns
from asgard.attacks.presets import MIX_NAMES, MIXES, PRESET_NAMES, describe_presets, get_mix, get_preset
from asgard.attacks.spec import MAX_SEGMENTS, PROFILE_CODES, AttackSpec, AttackWindow, Profile, Source
from asgard.errors import ConfigError, check_array

__all__ = ["AttackSampler", "AttackSamplerConfig", "windows_to_batch"]

_GRID_EPS = 1e-9
"""Tolerance when putting a mission length on the control grid (so 90.0 s at 30 Hz is 2700 steps)."""


def _mission_steps(mission_duration_s: np.ndarray, ctrl_hz: int) -> np.ndarray:
    """(N,) whole control steps inside each mission (rounded down)."""
    return np.floor(mission_duration_s * ctrl_hz + _GRID_EPS).astype(np.int64)


def _check_mission(mission_duration_s: np.ndarray) -> np.ndarray:
    arr = check_array("mission_duration_s", mission_duration_s, (None,))
    bad = np.flatnonzero(arr <= 0)
    if bad.size:
        raise ConfigError(f"mission_duration_s must be > 0 s for every env; env {int(bad[0])} has {arr[bad[0]]} s")
    return arr


def _grid_steps(field: str, seconds: float, ctrl_hz: int) -> int:
    """``seconds`` rounded to whole control steps; at least one step or ConfigError."""
    steps = round(seconds * ctrl_hz)
    if steps < 1:
        raise ConfigError(
            f"{field}={seconds} s is shorter than one control step (1/{ctrl_hz} s); use at least {1 / ctrl_hz} s"
        )
    return steps


def _check_spec_grid(spec: AttackSpec, ctrl_hz: int) -> None:
    owner = f"AttackSpec({spec.name!r})"
    _grid_steps(f"{owner}.min_duration_s", spec.min_duration_s, ctrl_hz)
    if spec.step_interval_s is not None:
        _grid_steps(f"{owner}.step_interval_s", spec.step_interval_s, ctrl_hz)


def _on_steps(duty: np.ndarray, period_steps: np.ndarray) -> np.ndarray:
    """(N,) "on" steps of a pulse period: ``duty * period`` rounded, at least 1, at most the period."""
    return np.clip(np.rint(duty * period_steps), 1, np.maximum(period_steps, 1)).astype(np.int64)


def _walk_step(walk_sigma: np.ndarray, ctrl_hz: int) -> np.ndarray:
    """Half-width of the uniform per-step increment whose sum has standard deviation ``walk_sigma`` after 1 s
    (``ctrl_hz`` increments of variance ``d^2 / 3``)."""
    return walk_sigma * math.sqrt(3.0 / ctrl_hz)


def _build_batch(
    ctrl_hz: int,
    channel_mask: np.ndarray,
    bias: np.ndarray,
    start_step: np.ndarray,
    duration_steps: np.ndarray,
    profile: np.ndarray,
    ramp_rate_s: np.ndarray,
    step_size: np.ndarray,
    step_interval_steps: np.ndarray,
    extended: dict[str, np.ndarray] | None = None,
) -> BatchWindows:
    """Assemble :class:`BatchWindows` from per-env values; rows with an empty mask become "no attack".

    Args:
        ctrl_hz: control rate, Hz.
        channel_mask: (N, 4) bool target channels.
        bias: (N, 4) final bias (ignored off the mask).
        start_step: (N,) first attacked step.
        duration_steps: (N,) window length, steps.
        profile: (N,) profile codes.
        ramp_rate_s: (N,) ramp growth magnitude, action units per s (used on ramp rows).
        step_size: (N,) step increment magnitude, action units (used on step rows).
        step_interval_steps: (N,) steps between increments (used on step rows).
        extended: the zoo's columns (:func:`_extended_columns`, filled on extended rows), or None for none.
    """
    attacked = channel_mask.any(axis=1)  # (N,)
    if extended is not None:  # rows without an attack take the paper's neutral values
        neutral = extended_columns(len(attacked))
        keep = extended["extended"] & attacked  # (N,)
        extended = {k: np.where(keep.reshape(-1, *([1] * (v.ndim - 1))), v, neutral[k]) for k, v in extended.items()}
    sign = np.where(bias < 0, -1.0, 1.0)  # (N, 4) a zero bias ramps "upwards" (and stays 0)
    is_ramp = (profile == PROFILE_CODES[Profile.RAMP])[:, None] & channel_mask  # (N, 4)
    is_step = (profile == PROFILE_CODES[Profile.STEP])[:, None] & channel_mask  # (N, 4)
    step_row = is_step.any(axis=1)  # (N,)
    return BatchWindows(
        ctrl_hz=ctrl_hz,
        attacked=attacked,
        channel_mask=channel_mask,
        bias=np.where(channel_mask, bias, 0.0),
        start_step=np.where(attacked, start_step, 0).astype(np.int64),
        duration_steps=np.where(attacked, duration_steps, 0).astype(np.int64),
        profile=np.where(attacked, profile, PROFILE_CODES[Profile.CONSTANT]).astype(np.int64),
        ramp_rate=np.where(is_ramp, sign * (ramp_rate_s / ctrl_hz)[:, None], 0.0),
        step_size=np.where(is_step, sign * step_size[:, None], 0.0),
        step_interval_steps=np.where(step_row, step_interval_steps, 0).astype(np.int64),
        label=attack_class(channel_mask),
        **(extended or {}),
    )


@dataclass(frozen=True)
class AttackSamplerConfig:
    """Which attacks the episodes of a batch get."""

    p_attack: float
    """Probability that an episode is attacked, in [0, 1]."""
    presets: tuple[str | AttackSpec, ...] = MIXES["attack-mix"]
    """Attacks an attacked episode draws from: preset names (see ``PRESET_NAMES``) or specs. May be empty only
    with ``p_attack = 0``."""
    weights: tuple[float, ...] | None = None
    """Relative probability of each preset (finite, >= 0, positive sum), or None for uniform."""

    def __post_init__(self) -> None:
        p = self.p_attack
        if (
            isinstance(p, bool)
            or not isinstance(p, int | float | np.integer | np.floating)
            or not math.isfinite(float(p))
            or not 0.0 <= float(p) <= 1.0
        ):
            raise ConfigError(f"AttackSamplerConfig.p_attack={p!r} must be a number in [0, 1]")
        if isinstance(self.presets, str | AttackSpec):
            raise ConfigError(
                f"AttackSamplerConfig.presets={self.presets!r} must be a tuple of preset names or AttackSpecs"
            )
        presets = tuple(self.presets)
        for item in presets:
            if not isinstance(item, AttackSpec) and (not isinstance(item, str) or item not in PRESET_NAMES):
                raise ConfigError(
                    f"AttackSamplerConfig.presets: unknown preset {item!r}; allowed presets are "
                    f"{describe_presets()} (or AttackSpec objects)"
                )
        object.__setattr__(self, "presets", presets)
        if not presets and p > 0:
            raise ConfigError(
                f"AttackSamplerConfig.presets is empty but p_attack={p}; give at least one preset or set p_attack=0"
            )
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=np.float64)
            if w.shape != (len(presets),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
                raise ConfigError(
                    f"AttackSamplerConfig.weights={self.weights!r} must be {len(presets)} finite numbers "
                    f">= 0 (one per preset) with a positive sum, or None for uniform"
                )
            object.__setattr__(self, "weights", tuple(float(x) for x in w))

    @classmethod
    def from_mix(cls, name: str, p_attack: float, weights: tuple[float, ...] | None = None) -> AttackSamplerConfig:
        """Config for the mix called ``name`` (one of ``MIX_NAMES``); "nominal" needs ``p_attack = 0``."""
        presets = get_mix(name)
        if not presets and p_attack != 0:
            raise ConfigError(
                f"attack mix {name!r} has no attacks, so p_attack must be 0 (got {p_attack}); mixes with "
                f"attacks are {[m for m in MIX_NAMES if MIXES[m]]}"
            )
        return cls(p_attack=p_attack, presets=presets, weights=weights)

    @property
    def specs(self) -> tuple[AttackSpec, ...]:
        """The presets as :class:`AttackSpec` objects."""
        return tuple(p if isinstance(p, AttackSpec) else get_preset(p) for p in self.presets)

    @property
    def drawn_specs(self) -> tuple[AttackSpec, ...]:
        """The attacks an episode can actually draw: :attr:`specs`, or none when ``p_attack`` is 0."""
        return self.specs if self.p_attack > 0 else ()


class AttackSampler:
    """Draws one attack window (or none) per env; see the module docstring for the distribution.

    Args:
        config: which attacks, how often.
        ctrl_hz: control rate the windows are put on, Hz.

    Raises:
        ConfigError: a preset's min duration or step interval is shorter than one control step.
    """

    def __init__(self, config: AttackSamplerConfig, ctrl_hz: int) -> None:
        if not isinstance(config, AttackSamplerConfig):
            raise ConfigError(f"AttackSampler config={config!r} must be an AttackSamplerConfig")
        if isinstance(ctrl_hz, bool) or not isinstance(ctrl_hz, int | np.integer) or ctrl_hz <= 0:
            raise ConfigError(f"AttackSampler ctrl_hz={ctrl_hz!r} must be a positive integer, Hz")
        self.config: AttackSamplerConfig = config
        """Which attacks, how often."""
        self.ctrl_hz: int = int(ctrl_hz)
        """Control rate, Hz."""
        self.specs: tuple[AttackSpec, ...] = config.specs
        """The presets, resolved."""
        for spec in self.specs:
            _check_spec_grid(spec, self.ctrl_hz)
        hz = self.ctrl_hz
        specs = self.specs
        # Per-preset tables, preset dimension first.
        self._low = np.array([s.low for s in specs]).reshape(-1, NUM_CHANNELS)  # (P, 4)
        self._high = np.array([s.high for s in specs]).reshape(-1, NUM_CHANNELS)  # (P, 4)
        mask = np.zeros((len(specs), NUM_CHANNELS), dtype=bool)  # (P, 4)
        for i, s in enumerate(specs):
            mask[i, [CHANNEL_INDEX[c] for c in s.channels]] = True
        self._mask = mask
        self._min_d = np.array([s.min_duration_s for s in specs], dtype=np.float64)  # (P,)
        self._max_d = np.array([s.max_duration_s for s in specs], dtype=np.float64)  # (P,)
        self._max_steps = np.array([round(s.max_duration_s * hz) for s in specs], dtype=np.int64)  # (P,)
        self._profile = np.array([PROFILE_CODES[s.profile] for s in specs], dtype=np.int64)  # (P,)
        self._ramp = np.array([s.ramp_rate or 0.0 for s in specs], dtype=np.float64)  # (P,)
        self._size = np.array([s.step_size or 0.0 for s in specs], dtype=np.float64)  # (P,)
        self._interval = np.array(
            [round(s.step_interval_s * hz) if s.step_interval_s is not None else 0 for s in specs],
            dtype=np.int64,
        )  # (P,)
        if config.weights is None:
            self._p = None
        else:
            w = np.asarray(config.weights, dtype=np.float64)
            self._p = w / w.sum()
        self._extended = any(s.extended for s in specs)
        """Whether any preset is a zoo attack: only then are the zoo's parameters drawn (after the paper's)."""
        if self._extended:
            self._zoo = self._zoo_tables(specs, hz)

    @staticmethod
    def _zoo_tables(specs: tuple[AttackSpec, ...], hz: int) -> dict[str, np.ndarray]:
        """Per-preset tables (preset dimension first) of the zoo's parameters (neutral for paper presets)."""
        def pair(get, neutral: float) -> np.ndarray:  # (P, 2) low, high
            return np.array([get(s) if get(s) is not None else (neutral, neutral) for s in specs], dtype=np.float64)

        replay = [_grid_steps(f"AttackSpec({s.name!r}).replay_s", s.replay_s, hz) if s.replay_s is not None else 0
                  for s in specs]
        hold = [1 if s.source is Source.FREEZE else steps for s, steps in zip(specs, replay, strict=True)]
        return {
            "extended": np.array([s.extended for s in specs], dtype=bool),
            "bound": np.array([s.bound if s.extended else np.zeros(NUM_CHANNELS) for s in specs]),
            "scale": pair(lambda s: s.scale, 1.0),
            "frequency_hz": pair(lambda s: s.frequency_hz, 0.0),
            "period_s": pair(lambda s: s.period_s, 0.0),
            "duty": pair(lambda s: s.duty, 0.0),
            "segments": np.array([s.segments or 0 for s in specs], dtype=np.int64),
            "source": np.array([SOURCE_CODES[s.source] for s in specs], dtype=np.int64),
            "hold_steps": np.array(hold, dtype=np.int64),
            "walk_rate": np.array([s.walk_rate or 0.0 for s in specs]),
            "noise": np.array([s.noise or 0.0 for s in specs]),
        }

    def _draw_zoo(self, rng: np.random.Generator, idx: np.ndarray, mask: np.ndarray, bias: np.ndarray,
                  low: np.ndarray, high: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Draw the zoo's parameters of ``n`` rows (fixed order: scale, frequency, phase, period, duty, levels,
        stream keys); returns the columns and the bias (0 on levels and zero rows)."""
        t, hz, n = self._zoo, self.ctrl_hz, idx.shape[0]
        u = rng.random((n, 8))  # (N, 8): scale x 4, frequency, phase, period, duty
        u_levels = rng.random((n, MAX_SEGMENTS, NUM_CHANNELS))  # (N, S, 4)
        key = rng.integers(0, 2**62, size=n)  # (N,)
        profile = self._profile[idx]  # (N,)
        ext = t["extended"][idx] & mask.any(axis=1)  # (N,)
        cols = extended_columns(n)

        def draw(name: str, v: np.ndarray) -> np.ndarray:
            lo, hi = t[name][idx, 0], t[name][idx, 1]
            return lo + v * (hi - lo)

        sin = ext & (profile == PROFILE_CODES[Profile.SINUSOID])
        pulse = ext & (profile == PROFILE_CODES[Profile.PULSE])
        lev = ext & (profile == PROFILE_CODES[Profile.LEVELS])
        period = np.where(pulse, np.maximum(np.rint(draw("period_s", u[:, 6]) * hz), 1), 0).astype(np.int64)
        segments = np.where(lev, t["segments"][idx], 0)
        in_use = (np.arange(MAX_SEGMENTS)[None, :] < segments[:, None])[:, :, None] & mask[:, None, :]  # (N, S, 4)
        bound = t["bound"][idx]  # (N, 4)
        stochastic = ext & ((t["walk_rate"][idx] > 0) | (t["noise"][idx] > 0))
        lo_s, hi_s = t["scale"][idx, 0][:, None], t["scale"][idx, 1][:, None]
        cols.update(
            extended=ext,
            bound=np.where(mask, bound, 0.0),
            scale=np.where(mask, lo_s + u[:, :4] * (hi_s - lo_s), 1.0),
            frequency_hz=np.where(sin, draw("frequency_hz", u[:, 4]), 0.0),
            phase_rad=np.where(sin, 2.0 * np.pi * u[:, 5], 0.0),
            period_steps=period,
            on_steps=np.where(pulse, _on_steps(draw("duty", u[:, 7]), period), 0),
            levels=np.where(in_use, low[:, None, :] + u_levels * (high - low)[:, None, :], 0.0),
            segments=segments,
            source=t["source"][idx],
            hold_steps=t["hold_steps"][idx],
            walk_step=np.where(mask, _walk_step(t["walk_rate"][idx, None] * bound, hz), 0.0),
            noise=np.where(mask, t["noise"][idx, None] * bound, 0.0),
            noise_key=np.where(stochastic, key, 0),
        )
        no_bias = lev | (ext & (profile == PROFILE_CODES[Profile.ZERO]))
        return cols, np.where(no_bias[:, None], 0.0, bias)

    def check_fits(self, mission_duration_s: np.ndarray) -> None:
        """Raise ConfigError unless every preset's longest window fits inside every mission.

        Args:
            mission_duration_s: (N,) mission length of each env, s.
        """
        mission = _check_mission(mission_duration_s)
        if not self.specs or mission.size == 0:
            return
        steps = _mission_steps(mission, self.ctrl_hz)  # (N,)
        shortest = int(np.argmin(steps))
        for spec, max_steps in zip(self.specs, self._max_steps, strict=True):
            if max_steps > steps[shortest]:
                raise ConfigError(
                    f"mission_duration_s={mission[shortest]} s (env {shortest}) is shorter than attack "
                    f"preset {spec.name!r} max_duration_s={spec.max_duration_s} s; the whole attack window "
                    f"must fit inside the mission: use missions of at least {spec.max_duration_s} s or a "
                    f"preset with a shorter max_duration_s"
                )

    def sample(self, rng: np.random.Generator, mission_duration_s: np.ndarray) -> BatchWindows:
        """Draw one window (or none) per env.

        Args:
            rng: the random generator (the only source of randomness).
            mission_duration_s: (N,) mission length of each env, s.

        Returns:
            The windows of the N envs at ``ctrl_hz``.

        Raises:
            ConfigError: a preset's max duration does not fit a mission, or bad ``mission_duration_s``.
        """
        if not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng={rng!r} must be a numpy.random.Generator (np.random.default_rng(seed))")
        mission = _check_mission(mission_duration_s)
        self.check_fits(mission)
        n = mission.shape[0]
        hz = self.ctrl_hz
        if not self.specs:
            return BatchWindows.none(n, hz)
        # Fixed draw order: attacked, preset, bias, duration, start.
        attacked = rng.random(n) < self.config.p_attack  # (N,)
        idx = rng.choice(len(self.specs), size=n, p=self._p)  # (N,)
        u_bias = rng.random((n, NUM_CHANNELS))  # (N, 4)
        u_dur = rng.random(n)  # (N,)
        low, high = self._low[idx], self._high[idx]  # (N, 4)
        bias = low + u_bias * (high - low)  # (N, 4)
        min_d, max_d = self._min_d[idx], self._max_d[idx]  # (N,)
        duration_steps = np.rint((min_d + u_dur * (max_d - min_d)) * hz).astype(np.int64)  # (N,)
        max_start = _mission_steps(mission, hz) - duration_steps  # (N,) >= 0 by check_fits
        start_step = rng.integers(0, max_start + 1)  # (N,)
        mask = self._mask[idx] & attacked[:, None]  # (N, 4)
        extended = None
        if self._extended:  # only a mix with zoo presets draws more, so the paper's mixes draw what they always did
            extended, bias = self._draw_zoo(rng, idx, mask, bias, low, high)
        return _build_batch(
            hz,
            mask,
            bias,
            start_step,
            duration_steps,
            self._profile[idx],
            self._ramp[idx],
            self._size[idx],
            self._interval[idx],
            extended,
        )


def windows_to_batch(
    windows: Sequence[AttackWindow | None],
    ctrl_hz: int,
    mission_duration_s: np.ndarray | None = None,
) -> BatchWindows:
    """Build :class:`BatchWindows` from explicit windows (one per env; None for no attack).

    Args:
        windows: N windows or None.
        ctrl_hz: control rate, Hz; start and duration are rounded to the nearest control step.
        mission_duration_s: optional (N,) mission lengths, s; if given, every window must end inside its
            mission.

    Raises:
        ConfigError: an entry is not an AttackWindow or None, a duration or step interval is shorter than one
            control step, or a window does not fit its mission.
    """
    if isinstance(ctrl_hz, bool) or not isinstance(ctrl_hz, int | np.integer) or ctrl_hz <= 0:
        raise ConfigError(f"ctrl_hz={ctrl_hz!r} must be a positive integer, Hz")
    hz = int(ctrl_hz)
    windows = list(windows)
    n = len(windows)
    mask = np.zeros((n, NUM_CHANNELS), dtype=bool)
    bias = np.zeros((n, NUM_CHANNELS))
    start = np.zeros(n, dtype=np.int64)
    duration = np.zeros(n, dtype=np.int64)
    profile = np.zeros(n, dtype=np.int64)
    ramp = np.zeros(n)
    size = np.zeros(n)
    interval = np.zeros(n, dtype=np.int64)
    ext = extended_columns(n) if any(isinstance(w, AttackWindow) and w.extended for w in windows) else None
    for i, w in enumerate(windows):
        if w is None:
            continue
        if not isinstance(w, AttackWindow):
            raise ConfigError(f"windows[{i}]={w!r} must be an AttackWindow or None")
        if ext is not None and w.extended:
            _fill_extended(ext, i, w, hz)
        mask[i, [CHANNEL_INDEX[c] for c in w.channels]] = True
        bias[i] = w.bias
        start[i] = round(w.start_s * hz)
        duration[i] = _grid_steps(f"windows[{i}].duration_s", w.duration_s, hz)
        profile[i] = PROFILE_CODES[w.profile]
        ramp[i] = w.ramp_rate or 0.0
        size[i] = w.step_size or 0.0
        if w.step_interval_s is not None:
            interval[i] = _grid_steps(f"windows[{i}].step_interval_s", w.step_interval_s, hz)
    if mission_duration_s is not None:
        mission = _check_mission(mission_duration_s)
        if mission.shape != (n,):
            raise ConfigError(f"mission_duration_s has shape {mission.shape}; expected ({n},), one per window")
        over = np.flatnonzero(mask.any(axis=1) & (start + duration > _mission_steps(mission, hz)))
        if over.size:
            i = int(over[0])
            w = windows[i]
            assert w is not None
            raise ConfigError(
                f"windows[{i}] (start_s={w.start_s}, duration_s={w.duration_s}) ends at {w.end_s} s, after "
                f"its mission_duration_s={mission[i]} s; the whole attack window must fit inside the mission"
            )
    return _build_batch(hz, mask, bias, start, duration, profile, ramp, size, interval, ext)


def _fill_extended(cols: dict[str, np.ndarray], i: int, w: AttackWindow, hz: int) -> None:
    """Write extended window ``w`` into row ``i`` of the zoo's columns."""
    assert w.bound is not None
    cols["extended"][i] = True
    cols["bound"][i] = w.bound
    if w.profile is Profile.SINUSOID:
        cols["frequency_hz"][i] = w.frequency_hz
        cols["phase_rad"][i] = w.phase_rad or 0.0
    if w.profile is Profile.PULSE:
        assert w.period_s is not None and w.duty is not None
        period = _grid_steps(f"windows[{i}].period_s", w.period_s, hz)
        cols["period_steps"][i] = period
        cols["on_steps"][i] = _on_steps(np.array([w.duty]), np.array([period]))[0]
    if w.levels is not None:
        cols["segments"][i] = len(w.levels)
        cols["levels"][i, : len(w.levels)] = w.levels
    if w.scale is not None:
        cols["scale"][i] = w.scale
    cols["source"][i] = SOURCE_CODES[w.source]
    if w.source is Source.FREEZE:
        cols["hold_steps"][i] = 1
    elif w.source is Source.REPLAY:
        assert w.replay_s is not None
        cols["hold_steps"][i] = _grid_steps(f"windows[{i}].replay_s", w.replay_s, hz)
    if w.walk_sigma is not None:
        cols["walk_step"][i] = _walk_step(np.asarray(w.walk_sigma), hz)
    if w.noise is not None:
        cols["noise"][i] = w.noise
    if w.noise_seed is not None:
        cols["noise_key"][i] = w.noise_seed
