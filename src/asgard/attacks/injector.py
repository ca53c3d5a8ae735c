"""The attacker between the policy and the monitor: batched attack windows and the per-step injector.

:class:`BatchWindows` holds one attack window (or none) per env, on the control-step grid.
:class:`AttackInjector` keeps the windows of the running episodes and, each control step, turns the policy's
clean action into the received one, a' = a + b_t (not clipped: an attacked value may leave [-1, 1]),
and reports what it did: the privileged information x_t of the teacher and the attack-class label y_t.

Privileged information x_t (float32, :data:`PRIVILEGED_FIELDS`), per env and step:

* ``bias_<channel>`` (4): the bias b_t applied now, action units (0 outside the window);
* ``active`` (1): 1 while the window covers this step, else 0;
* ``elapsed_s`` (1): seconds since the window started while active, 0 before and after the window;
* ``duration_s`` (1): the window's total length in s while the window is active, else 0;
* ``target_<channel>`` (4): the window's target channels, 1 or 0, while active, else 0.

Nothing about a window is revealed before it starts: the onboard student can only infer an attack from its
effects, so a teacher latent that foresaw it could not be distilled.

The label y_t is the attack class (:class:`~asgard.attacks.AttackClass`) while active, 0 ("none") otherwise.

Extended (zoo) rows add ``a' = a + clip(k * s - a + p + w + n, -B, B)`` (:mod:`asgard.attacks.spec`); rows of the
paper's attacks take exactly the computation they always did. For attacks whose bias depends on the clean action
(scale, freeze, replay), the privileged information the env reports *before* a step (``apply(zeros, ...,
commit=False)``) holds the bias they would add to a zero action; the one of the step itself
(``info["step_privileged"]``) holds the bias applied.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from asgard.attacks.channels import CHANNELS, NUM_CHANNELS, attack_class
from asgard.attacks.spec import (
    MAX_SEGMENTS,
    PAPER_PROFILES,
    PROFILE_CODES,
    SCALE_LIMIT,
    AttackWindow,
    Profile,
    Source,
)
from asgard.attacks.streams import NOISE_STREAM, WALK_STREAM, uniform
from asgard.errors import ConfigError
from asgard.layout import PRIVILEGED

__all__ = [
    "PRIVILEGED_DIM",
    "PRIVILEGED_FIELDS",
    "SOURCE_CODES",
    "AttackInjector",
    "BatchWindows",
    "InjectionResult",
]

PRIVILEGED_FIELDS: tuple[str, ...] = PRIVILEGED.names
"""Names of the columns of the privileged information x_t, in order."""

PRIVILEGED_DIM: int = PRIVILEGED.dim
"""Width of the privileged information x_t (11)."""

_CONSTANT = PROFILE_CODES[Profile.CONSTANT]
_RAMP = PROFILE_CODES[Profile.RAMP]
_STEP = PROFILE_CODES[Profile.STEP]
_SINUSOID = PROFILE_CODES[Profile.SINUSOID]
_PULSE = PROFILE_CODES[Profile.PULSE]
_LEVELS = PROFILE_CODES[Profile.LEVELS]
_ZERO = PROFILE_CODES[Profile.ZERO]
_PROFILE_BY_CODE = {code: profile for profile, code in PROFILE_CODES.items()}

SOURCE_CODES: dict[Source, int] = {Source.CLEAN: 0, Source.FREEZE: 1, Source.REPLAY: 2}
"""Integer code of each source, as stored in :class:`BatchWindows`."""
_SOURCE_BY_CODE = {code: source for source, code in SOURCE_CODES.items()}


def _check_hz(field: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ConfigError(f"{field}={value!r} must be a positive integer, Hz")
    return int(value)


def _check_mask(field: str, mask: object, n: int) -> np.ndarray:
    arr = np.asarray(mask)
    if arr.shape != (n,) or arr.dtype != np.bool_:
        raise ConfigError(f"{field} has shape {arr.shape} and dtype {arr.dtype}; expected a bool array ({n},)")
    return arr


def extended_columns(n: int) -> dict[str, np.ndarray]:
    """The zoo's :class:`BatchWindows` columns of ``n`` rows that are not extended (their neutral values)."""
    return {
        "extended": np.zeros(n, dtype=bool), "bound": np.zeros((n, NUM_CHANNELS)), "frequency_hz": np.zeros(n),
        "phase_rad": np.zeros(n), "period_steps": np.zeros(n, dtype=np.int64), "on_steps": np.zeros(n, dtype=np.int64),
        "levels": np.zeros((n, MAX_SEGMENTS, NUM_CHANNELS)), "segments": np.zeros(n, dtype=np.int64),
        "scale": np.ones((n, NUM_CHANNELS)), "source": np.zeros(n, dtype=np.int64),
        "hold_steps": np.zeros(n, dtype=np.int64), "walk_step": np.zeros((n, NUM_CHANNELS)),
        "noise": np.zeros((n, NUM_CHANNELS)), "noise_key": np.zeros(n, dtype=np.int64),
    }


@dataclass(frozen=True)
class BatchWindows:
    """One attack window (or none) per env, on the control-step grid; env dimension first.

    Non-attacked rows are all zeros (label 0). Arrays are copied on construction; :meth:`set` writes rows in
    place (for masked resets).
    """

    ctrl_hz: int
    """Control rate the step counts refer to, Hz."""
    attacked: np.ndarray
    """(N,) bool: the episode has an attack window."""
    channel_mask: np.ndarray
    """(N, 4) bool: target channels of the episode's window (all False if not attacked)."""
    bias: np.ndarray
    """(N, 4) float64: final bias per channel, action units (0 off the target channels)."""
    start_step: np.ndarray
    """(N,) int64: first attacked control step (episode step index)."""
    duration_steps: np.ndarray
    """(N,) int64: window length in control steps (>= 1 if attacked, 0 otherwise)."""
    profile: np.ndarray
    """(N,) int64: profile code (:data:`~asgard.attacks.PROFILE_CODES`: 0 constant, 1 ramp, 2 step)."""
    ramp_rate: np.ndarray
    """(N, 4) float64: ramp growth per control step, signed like the bias, action units per step (0 unless
    the profile is ramp and the channel is targeted)."""
    step_size: np.ndarray
    """(N, 4) float64: step increment, signed like the bias, action units (0 unless the profile is step and
    the channel is targeted)."""
    step_interval_steps: np.ndarray
    """(N,) int64: control steps between increments (>= 1 for the step profile, 0 otherwise)."""
    label: np.ndarray
    """(N,) int64: attack class of the window while active (0 if not attacked)."""
    # ---- the zoo's extended attacks (asgard.attacks.spec); None: every row a paper attack (the defaults below)
    extended: np.ndarray | None = None
    """(N,) bool: the row is an extended attack (its bias clipped to ``bound``); default all False."""
    bound: np.ndarray | None = None
    """(N, 4) float64: largest |received - clean| per channel on extended rows, action units (0 elsewhere)."""
    frequency_hz: np.ndarray | None = None
    """(N,) float64: sinusoid frequency on sinusoid rows, Hz (0 elsewhere)."""
    phase_rad: np.ndarray | None = None
    """(N,) float64: sinusoid phase at the window's first step on sinusoid rows, rad (0 elsewhere)."""
    period_steps: np.ndarray | None = None
    """(N,) int64: pulse period on pulse rows, control steps (0 elsewhere)."""
    on_steps: np.ndarray | None = None
    """(N,) int64: "on" steps at the start of each pulse period on pulse rows, 1..period (0 elsewhere)."""
    levels: np.ndarray | None = None
    """(N, MAX_SEGMENTS, 4) float64: the levels of levels rows, action units (0 beyond ``segments``, elsewhere)."""
    segments: np.ndarray | None = None
    """(N,) int64: number of levels on levels rows (0 elsewhere)."""
    scale: np.ndarray | None = None
    """(N, 4) float64: gain on the intercepted source (1 off the target channels and on unscaled rows)."""
    source: np.ndarray | None = None
    """(N,) int64: source code (:data:`SOURCE_CODES`: 0 clean, 1 freeze, 2 replay)."""
    hold_steps: np.ndarray | None = None
    """(N,) int64: recorded clean actions replayed (1 for freeze, the replay's steps for replay, 0 for clean)."""
    walk_step: np.ndarray | None = None
    """(N, 4) float64: half-width of the random walk's uniform per-step increment, action units (0: no walk)."""
    noise: np.ndarray | None = None
    """(N, 4) float64: amplitude of the per-step uniform noise, action units (0: no noise)."""
    noise_key: np.ndarray | None = None
    """(N,) int64 >= 0: key of the row's walk and noise stream (:mod:`asgard.attacks.streams`)."""

    def __post_init__(self) -> None:
        _check_hz("BatchWindows.ctrl_hz", self.ctrl_hz)
        attacked = np.asarray(self.attacked)
        if attacked.ndim != 1:
            raise ConfigError(f"BatchWindows.attacked has shape {attacked.shape}; expected (N,)")
        n = attacked.shape[0]
        for name, value in extended_columns(n).items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)
        kinds = {"bool": "b", "int": "iu", "float": "fiu"}
        spec = {
            "attacked": ((n,), "bool"),
            "channel_mask": ((n, NUM_CHANNELS), "bool"),
            "bias": ((n, NUM_CHANNELS), "float"),
            "start_step": ((n,), "int"),
            "duration_steps": ((n,), "int"),
            "profile": ((n,), "int"),
            "ramp_rate": ((n, NUM_CHANNELS), "float"),
            "step_size": ((n, NUM_CHANNELS), "float"),
            "step_interval_steps": ((n,), "int"),
            "label": ((n,), "int"),
            "extended": ((n,), "bool"),
            "bound": ((n, NUM_CHANNELS), "float"),
            "frequency_hz": ((n,), "float"),
            "phase_rad": ((n,), "float"),
            "period_steps": ((n,), "int"),
            "on_steps": ((n,), "int"),
            "levels": ((n, MAX_SEGMENTS, NUM_CHANNELS), "float"),
            "segments": ((n,), "int"),
            "scale": ((n, NUM_CHANNELS), "float"),
            "source": ((n,), "int"),
            "hold_steps": ((n,), "int"),
            "walk_step": ((n, NUM_CHANNELS), "float"),
            "noise": ((n, NUM_CHANNELS), "float"),
            "noise_key": ((n,), "int"),
        }
        for name, (shape, kind) in spec.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape or arr.dtype.kind not in kinds[kind]:
                raise ConfigError(
                    f"BatchWindows.{name} has shape {arr.shape} and dtype {arr.dtype}; expected a {kind} "
                    f"array of shape {shape}"
                )
            dtype = {"bool": np.bool_, "int": np.int64, "float": np.float64}[kind]
            arr = np.array(arr, dtype=dtype, copy=True)
            if kind == "float" and not np.all(np.isfinite(arr)):
                raise ConfigError(f"BatchWindows.{name} holds NaN or inf; all entries must be finite")
            object.__setattr__(self, name, arr)
        self._check_consistent()

    def _check_consistent(self) -> None:
        """Raise ConfigError where the rows contradict each other."""
        a, m = self.attacked, self.channel_mask
        bad = np.flatnonzero(m.any(axis=1) != a)
        if bad.size:
            raise ConfigError(
                f"BatchWindows rows {bad[:5].tolist()}: attacked must be True exactly where channel_mask "
                f"has a target channel"
            )
        if np.any(self.bias[~m] != 0) or np.any(self.ramp_rate[~m] != 0) or np.any(self.step_size[~m] != 0):
            raise ConfigError("BatchWindows: bias, ramp_rate and step_size must be 0 off the target channels")
        if np.any(self.label != attack_class(m)):
            raise ConfigError("BatchWindows.label must equal attack_class(channel_mask) on every row")
        if np.any(self.start_step < 0) or np.any(self.duration_steps[a] < 1) or np.any(self.duration_steps[~a]):
            raise ConfigError(
                "BatchWindows: start_step must be >= 0, duration_steps >= 1 on attacked rows and 0 elsewhere"
            )
        codes = sorted(PROFILE_CODES.values())
        if not np.all(np.isin(self.profile, codes)):
            raise ConfigError(f"BatchWindows.profile holds codes outside {codes} ({PROFILE_CODES})")
        ramp = (self.profile == _RAMP)[:, None] & m
        step = (self.profile == _STEP)[:, None] & m
        if np.any(self.ramp_rate[ramp] == 0) or np.any(self.ramp_rate[~ramp] != 0):
            raise ConfigError("BatchWindows.ramp_rate must be nonzero exactly on the target channels of ramp rows")
        if np.any(self.step_size[step] == 0) or np.any(self.step_size[~step] != 0):
            raise ConfigError("BatchWindows.step_size must be nonzero exactly on the target channels of step rows")
        step_row = step.any(axis=1)
        if np.any(self.step_interval_steps[step_row] < 1) or np.any(self.step_interval_steps[~step_row]):
            raise ConfigError("BatchWindows.step_interval_steps must be >= 1 on step rows and 0 elsewhere")
        for name in ("ramp_rate", "step_size"):
            v = getattr(self, name)
            if np.any((v != 0) & (np.sign(v) != np.sign(self.bias)) & (self.bias != 0)):
                raise ConfigError(f"BatchWindows.{name} must have the sign of the bias on every channel")
        self._check_extended()

    def _check_extended(self) -> None:
        """Raise ConfigError where the zoo's columns contradict each other or the rows' kinds."""
        m, x = self.channel_mask, self.extended
        if np.any(x & ~self.attacked):
            raise ConfigError("BatchWindows.extended must be False on rows with no attack")
        paper = np.isin(self.profile, [PROFILE_CODES[p] for p in PAPER_PROFILES])
        plain = {"profile": ~paper, "scale": np.any(self.scale != 1, axis=1), "source": self.source != 0,
                 "walk_step": np.any(self.walk_step != 0, axis=1), "noise": np.any(self.noise != 0, axis=1),
                 "bound": np.any(self.bound != 0, axis=1)}
        for name, used in plain.items():
            if np.any(used & ~x):
                raise ConfigError(f"BatchWindows.{name}: rows that use it must be extended (and have a bound)")
        if np.any(self.bound < 0) or np.any(self.bound[~m] != 0) or np.any((self.bound <= 0) & m & x[:, None]):
            raise ConfigError("BatchWindows.bound must be > 0 on the target channels of extended rows, 0 elsewhere")
        if np.any((np.abs(self.bias) > self.bound) & x[:, None]):
            raise ConfigError("BatchWindows.bias must lie inside +-bound on extended rows")
        if np.any(self.scale[~m] != 1) or np.any(np.abs(self.scale) > SCALE_LIMIT):
            raise ConfigError(f"BatchWindows.scale must be 1 off the target channels and within +-{SCALE_LIMIT}")
        for name in ("walk_step", "noise"):
            v = getattr(self, name)
            if np.any(v < 0) or np.any(v[~m] != 0):
                raise ConfigError(f"BatchWindows.{name} must be >= 0 on target channels and 0 elsewhere")
        if np.any(self.noise_key < 0):
            raise ConfigError("BatchWindows.noise_key must be >= 0")
        codes = sorted(SOURCE_CODES.values())
        if not np.all(np.isin(self.source, codes)):
            raise ConfigError(f"BatchWindows.source holds codes outside {codes} ({SOURCE_CODES})")
        held = self.source != SOURCE_CODES[Source.CLEAN]
        freeze = self.source == SOURCE_CODES[Source.FREEZE]
        if np.any(held & (self.hold_steps < 1)) or np.any(~held & (self.hold_steps != 0)) or \
                np.any(freeze & (self.hold_steps != 1)):
            raise ConfigError("BatchWindows.hold_steps must be 1 on freeze rows, >= 1 on replay rows, 0 elsewhere")
        sin = self.profile == _SINUSOID
        if np.any(sin & (self.frequency_hz <= 0)) or np.any(~sin & ((self.frequency_hz != 0) | (self.phase_rad != 0))):
            raise ConfigError("BatchWindows.frequency_hz must be > 0 on sinusoid rows; it and phase_rad 0 elsewhere")
        pulse = self.profile == _PULSE
        if np.any(pulse & ((self.period_steps < 1) | (self.on_steps < 1) | (self.on_steps > self.period_steps))) \
                or np.any(~pulse & ((self.period_steps != 0) | (self.on_steps != 0))):
            raise ConfigError("BatchWindows: pulse rows need period_steps >= 1 and 1 <= on_steps <= period_steps; "
                              "both 0 elsewhere")
        lev = self.profile == _LEVELS
        if np.any(lev & ((self.segments < 1) | (self.segments > MAX_SEGMENTS))) or np.any(~lev & (self.segments != 0)):
            raise ConfigError(f"BatchWindows.segments must be 1..{MAX_SEGMENTS} on levels rows and 0 elsewhere")
        unused = np.arange(MAX_SEGMENTS)[None, :] >= self.segments[:, None]  # (N, S)
        if np.any(self.levels[unused] != 0) or np.any(self.levels.transpose(0, 2, 1)[~m] != 0):
            raise ConfigError("BatchWindows.levels must be 0 beyond each row's segments and off its target channels")
        if np.any((np.abs(self.levels) > self.bound[:, None, :]) & lev[:, None, None]):
            raise ConfigError("BatchWindows.levels must lie inside +-bound")
        if np.any((lev | (self.profile == _ZERO)) & np.any(self.bias != 0, axis=1)):
            raise ConfigError("BatchWindows.bias must be 0 on levels and zero rows")

    @property
    def num_envs(self) -> int:
        """Number of envs N."""
        return int(self.attacked.shape[0])

    @classmethod
    def none(cls, num_envs: int, ctrl_hz: int) -> BatchWindows:
        """Windows for ``num_envs`` envs with no attack."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 0:
            raise ConfigError(f"num_envs={num_envs!r} must be an integer >= 0")
        n = int(num_envs)
        z4 = np.zeros((n, NUM_CHANNELS))
        zi = np.zeros(n, dtype=np.int64)
        return cls(
            ctrl_hz=ctrl_hz,
            attacked=np.zeros(n, dtype=bool),
            channel_mask=np.zeros((n, NUM_CHANNELS), dtype=bool),
            bias=z4,
            start_step=zi,
            duration_steps=zi,
            profile=np.full(n, _CONSTANT, dtype=np.int64),
            ramp_rate=z4,
            step_size=z4,
            step_interval_steps=zi,
            label=zi,
        )

    def copy(self) -> BatchWindows:
        """An independent copy."""
        return BatchWindows(**{f.name: getattr(self, f.name) for f in fields(self)})

    @classmethod
    def concat(cls, parts: Sequence[BatchWindows]) -> BatchWindows:
        """The rows of ``parts`` one after another (one batch of their total size).

        Raises:
            ConfigError: no parts, or parts at different control rates.
        """
        if not parts:
            raise ConfigError("BatchWindows.concat: no parts")
        rates = {p.ctrl_hz for p in parts}
        if len(rates) != 1:
            raise ConfigError(f"BatchWindows.concat: parts at {sorted(rates)} Hz; they must share one control rate")
        return cls(ctrl_hz=parts[0].ctrl_hz, **{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                                                 for f in fields(cls) if f.name != "ctrl_hz"})

    def take(self, rows: np.ndarray) -> BatchWindows:
        """The rows ``rows`` (indices or a bool mask) as a new batch."""
        return BatchWindows(ctrl_hz=self.ctrl_hz, **{f.name: getattr(self, f.name)[rows] for f in fields(self)
                                                     if f.name != "ctrl_hz"})

    def set(self, mask: np.ndarray, other: BatchWindows) -> None:
        """Overwrite the rows where ``mask`` is True with rows of ``other`` (in place).

        Args:
            mask: (N,) bool, the rows to overwrite.
            other: windows at the same ``ctrl_hz`` with either N rows (row i replaces row i) or
                ``mask.sum()`` rows (taken in order for the masked rows).

        Raises:
            ConfigError: mask shape/dtype, row count or control rate do not match.
        """
        n = self.num_envs
        mask = _check_mask("mask", mask, n)
        if other.ctrl_hz != self.ctrl_hz:
            raise ConfigError(
                f"windows.ctrl_hz={other.ctrl_hz} does not match {self.ctrl_hz} Hz; build the windows at the "
                f"injector's control rate"
            )
        k = int(mask.sum())
        if other.num_envs == n:
            rows: np.ndarray | slice = mask
        elif other.num_envs == k:
            rows = slice(None)
        else:
            raise ConfigError(f"windows has {other.num_envs} rows; expected {n} (all envs) or {k} (the masked envs)")
        for f in fields(self):
            if f.name != "ctrl_hz":
                getattr(self, f.name)[mask] = getattr(other, f.name)[rows]

    def to_windows(self) -> list[AttackWindow | None]:
        """The rows as :class:`AttackWindow` objects (None for a row with no attack); times in seconds."""
        hz = self.ctrl_hz
        out: list[AttackWindow | None] = []
        for i in range(self.num_envs):
            if not self.attacked[i]:
                out.append(None)
                continue
            m = self.channel_mask[i]
            profile = _PROFILE_BY_CODE[int(self.profile[i])]
            ramp = float(np.abs(self.ramp_rate[i][m]).max()) * hz if profile is Profile.RAMP else None
            size = float(np.abs(self.step_size[i][m]).max()) if profile is Profile.STEP else None
            interval = int(self.step_interval_steps[i]) / hz if profile is Profile.STEP else None
            out.append(
                AttackWindow(
                    channels=tuple(c for c, on in zip(CHANNELS, m, strict=True) if on),
                    bias=tuple(float(b) for b in self.bias[i]),  # type: ignore[arg-type]
                    start_s=int(self.start_step[i]) / hz,
                    duration_s=int(self.duration_steps[i]) / hz,
                    profile=profile,
                    ramp_rate=ramp,
                    step_size=size,
                    step_interval_s=interval,
                    **(self._extended_fields(i, profile) if self.extended[i] else {}),
                )
            )
        return out

    def _extended_fields(self, i: int, profile: Profile) -> dict[str, Any]:
        """The zoo's :class:`AttackWindow` fields of extended row ``i``."""
        hz = self.ctrl_hz
        vec = lambda a: tuple(float(v) for v in a)  # noqa: E731
        source = _SOURCE_BY_CODE[int(self.source[i])]
        walk = self.walk_step[i] * np.sqrt(hz / 3.0)  # half-width -> standard deviation after 1 s
        stochastic = bool(np.any(self.walk_step[i]) or np.any(self.noise[i]))
        return {
            "frequency_hz": float(self.frequency_hz[i]) if profile is Profile.SINUSOID else None,
            "phase_rad": float(self.phase_rad[i]) if profile is Profile.SINUSOID else None,
            "period_s": int(self.period_steps[i]) / hz if profile is Profile.PULSE else None,
            "duty": int(self.on_steps[i]) / int(self.period_steps[i]) if profile is Profile.PULSE else None,
            "levels": tuple(vec(r) for r in self.levels[i, : self.segments[i]]) if profile is Profile.LEVELS else None,
            "scale": vec(self.scale[i]) if np.any(self.scale[i] != 1) else None,
            "source": source,
            "replay_s": int(self.hold_steps[i]) / hz if source is Source.REPLAY else None,
            "walk_sigma": vec(walk) if np.any(self.walk_step[i]) else None,
            "noise": vec(self.noise[i]) if np.any(self.noise[i]) else None,
            "noise_seed": int(self.noise_key[i]) if stochastic else None,
            "bound": vec(self.bound[i]),
        }


@dataclass(frozen=True)
class InjectionResult:
    """What the attacker did at one control step, for every env."""

    clean: np.ndarray
    """(N, 4) float64: the policy's action, a copy of the input, action units."""
    received: np.ndarray
    """(N, 4) float64: the received action, clean + bias_now, action units; not clipped (may leave [-1, 1])."""
    bias_now: np.ndarray
    """(N, 4) float64: bias applied at this step, action units (0 where not active)."""
    active: np.ndarray
    """(N,) bool: the env's attack window covers this step."""
    privileged: np.ndarray
    """(N, 11) float32: privileged information x_t, columns :data:`PRIVILEGED_FIELDS`."""
    label: np.ndarray
    """(N,) int64: attack class y_t while active, else 0 ("none")."""


class AttackInjector:
    """Applies each env's attack window to the clean action, every control step (vectorised over envs).

    Extended (zoo) attacks keep a memory between steps: the clean actions recorded for a freeze or a replay,
    and the random walk's value. :meth:`apply` updates it only with ``commit`` (the env's real step), so asking
    for a step's privileged information first changes nothing; steps must then be applied in order.

    Args:
        num_envs: number of envs N.
        ctrl_hz: control rate, Hz (windows must be built at this rate).
    """

    def __init__(self, num_envs: int, ctrl_hz: int) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs <= 0:
            raise ConfigError(f"AttackInjector num_envs={num_envs!r} must be a positive integer")
        self.num_envs: int = int(num_envs)
        """Number of envs N."""
        self.ctrl_hz: int = _check_hz("AttackInjector ctrl_hz", ctrl_hz)
        """Control rate, Hz."""
        self.windows: BatchWindows = BatchWindows.none(self.num_envs, self.ctrl_hz)
        """The windows of the running episodes (none until :meth:`reset`)."""
        self._walk = np.zeros((self.num_envs, NUM_CHANNELS))  # (N, 4) the walk's value at the last step
        self._recorded = np.zeros((self.num_envs, 0, NUM_CHANNELS))  # (N, R, 4) ring of recorded clean actions

    def reset(self, mask: np.ndarray, windows: BatchWindows) -> None:
        """Start new episodes: the envs where ``mask`` is True take their rows of ``windows``.

        Args:
            mask: (N,) bool, the envs being reset.
            windows: N rows, or ``mask.sum()`` rows for the masked envs (see :meth:`BatchWindows.set`).
        """
        self.windows.set(mask, windows)
        self._walk[mask] = 0.0
        self._grow(int(self.windows.hold_steps.max(initial=0)))
        self._recorded[mask] = 0.0

    def _grow(self, slots: int) -> None:
        """Make room for ``slots`` recorded actions per env (a row's ring uses its own first R slots only)."""
        if slots > self._recorded.shape[1]:
            grown = np.zeros((self.num_envs, slots, NUM_CHANNELS))
            grown[:, : self._recorded.shape[1]] = self._recorded
            self._recorded = grown

    def state_dict(self) -> dict[str, np.ndarray]:
        """The memory of extended attacks (the windows are :attr:`windows`)."""
        return {"walk": self._walk.copy(), "recorded": self._recorded.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restore :meth:`state_dict` output."""
        walk, recorded = np.array(state["walk"], dtype=np.float64), np.array(state["recorded"], dtype=np.float64)
        if walk.shape != (self.num_envs, NUM_CHANNELS) or recorded.ndim != 3 or recorded.shape[0] != self.num_envs:
            raise ConfigError(f"attack memory of shapes {walk.shape}, {recorded.shape} does not fit "
                              f"{self.num_envs} envs")
        self._walk, self._recorded = walk, recorded

    def apply(self, clean_action: np.ndarray, step: np.ndarray, commit: bool = True) -> InjectionResult:
        """Corrupt the clean actions of one control step.

        Args:
            clean_action: (N, 4) finite actions from the policy, action units.
            step: (N,) integer episode step index of each env (0 at the episode's first control step).
            commit: this is the step the env takes: extended attacks record it in their memory. False asks
                what the attack would do (the env's privileged information before the step, with a zero action).

        Returns:
            The clean and received actions, the bias applied, the active flags, x_t and y_t.

        Raises:
            ConfigError: wrong shapes or dtypes, non-finite actions, or negative steps.
        """
        n = self.num_envs
        clean = np.array(clean_action, dtype=np.float64, copy=True)  # (N, 4)
        if clean.shape != (n, NUM_CHANNELS):
            raise ConfigError(f"clean_action has shape {clean.shape}; expected ({n}, {NUM_CHANNELS})")
        if not np.all(np.isfinite(clean)):
            raise ConfigError("clean_action holds NaN or inf; the policy's actions must be finite")
        step = np.asarray(step)
        if step.shape != (n,) or step.dtype.kind not in "iu":
            raise ConfigError(f"step has shape {step.shape} and dtype {step.dtype}; expected integers ({n},)")
        if np.any(step < 0):
            raise ConfigError("step holds negative values; episode step indices start at 0")

        w = self.windows
        k = step.astype(np.int64) - w.start_step  # (N,) steps since the window started
        active = w.attacked & (k >= 0) & (k < w.duration_steps)  # (N,)
        kk = np.where(active, k, 0)  # (N,)
        full = np.abs(w.bias)  # (N, 4)
        ramp_mag = np.abs(w.ramp_rate) * kk[:, None]  # (N, 4)
        n_inc = kk // np.maximum(w.step_interval_steps, 1) + 1  # (N,)
        step_mag = np.abs(w.step_size) * n_inc[:, None]  # (N, 4)
        profile = w.profile[:, None]  # (N, 1)
        mag = np.where(
            profile == _RAMP,
            np.minimum(full, ramp_mag),
            np.where(profile == _STEP, np.minimum(full, step_mag), full),
        )  # (N, 4)
        bias_now = np.where(active[:, None], np.sign(w.bias) * mag, 0.0)  # (N, 4)
        if w.extended.any():  # the zoo's rows; the paper's rows keep exactly the bias above
            bias_now = self._extended(clean, step.astype(np.int64), kk, active, bias_now, commit)
        received = clean + bias_now  # (N, 4)

        hz = float(self.ctrl_hz)
        # duration and target channels only while the window is live: before it starts, an onboard student
        # could never know them, and a teacher that does would leave it a latent it cannot match
        privileged = PRIVILEGED.pack(
            bias=bias_now, active=active, elapsed_s=kk / hz, duration_s=np.where(active, w.duration_steps / hz, 0.0),
            target_channels=w.channel_mask & active[:, None],
        )  # (N, 11) float32
        label = np.where(active, w.label, 0)  # (N,)
        return InjectionResult(
            clean=clean,
            received=received,
            bias_now=bias_now,
            active=active,
            privileged=privileged,
            label=label,
        )

    def _extended(self, clean: np.ndarray, step: np.ndarray, e: np.ndarray, active: np.ndarray,
                  paper_bias: np.ndarray, commit: bool) -> np.ndarray:
        """The bias of this step with the extended rows' bias in place (see :mod:`asgard.attacks.spec`).

        Args:
            clean: (N, 4) clean actions.
            step: (N,) episode steps.
            e: (N,) steps since the window started where active, else 0.
            active: (N,) the window covers this step.
            paper_bias: (N, 4) the bias of the paper's profiles (constant, ramp, step) on every row.
            commit: record this step in the attacks' memory.
        """
        w, n = self.windows, self.num_envs
        rows = np.arange(n)
        ext = w.extended & active  # (N,)
        code = w.profile[:, None]  # (N, 1)
        additive = np.where(code == _ZERO, 0.0, paper_bias)  # (N, 4) the paper's profiles and zero
        if np.any(code == _SINUSOID):
            t = e / float(self.ctrl_hz)  # (N,) s since the window started
            sinusoid = w.bias * np.sin(2.0 * np.pi * w.frequency_hz * t + w.phase_rad)[:, None]  # (N, 4)
            additive = np.where(code == _SINUSOID, sinusoid, additive)
        if np.any(code == _PULSE):
            pulse = np.where((e % np.maximum(w.period_steps, 1) < w.on_steps)[:, None], w.bias, 0.0)  # (N, 4)
            additive = np.where(code == _PULSE, pulse, additive)
        if np.any(code == _LEVELS):
            segment = np.minimum(e * w.segments // np.maximum(w.duration_steps, 1), np.maximum(w.segments - 1, 0))
            additive = np.where(code == _LEVELS, w.levels[rows, segment], additive)  # (N, 4)

        source = clean
        held = w.hold_steps > 0  # (N,)
        if held.any():
            ring = np.maximum(w.hold_steps, 1)  # (N,) R
            start = w.start_step
            length = np.clip(start, 1, ring)  # (N,) recorded steps the window replays
            slot = (start - length + e % length) % ring  # (N,)
            from_memory = held & ~((start == 0) & (e == 0))  # a window at step 0 holds its first clean action
            self._grow(int(ring.max()))
            source = np.where(from_memory[:, None], self._recorded[rows, slot], clean)
            if commit:  # record the clean actions before the window (at step 0 too for a window starting there)
                record = held & w.attacked & ((step < start) | ((start == 0) & (step == 0)))
                at = np.where(step < start, step % ring, (start - 1) % ring)
                self._recorded[rows[record], at[record]] = clean[record]
        identity = (w.scale == 1.0) & ~held[:, None]  # (N, 4) the source is the clean action, unscaled
        intercept = np.where(identity, 0.0, w.scale * source - clean)  # (N, 4)

        bound = w.bound
        walk = np.zeros_like(clean)
        if np.any(w.walk_step):
            inc = w.walk_step * (2.0 * uniform(w.noise_key, e, NUM_CHANNELS, WALK_STREAM) - 1.0)
            walk = np.where((e > 0)[:, None], np.clip(self._walk + inc, -bound, bound), 0.0)  # starts at 0
            if commit:
                self._walk = np.where(ext[:, None], walk, self._walk)
        noise = w.noise * (2.0 * uniform(w.noise_key, e, NUM_CHANNELS, NOISE_STREAM) - 1.0) if np.any(w.noise) \
            else 0.0
        total = np.clip(additive + intercept + walk + noise, -bound, bound)  # (N, 4); 0 off target (bound 0)
        return np.where(ext[:, None], total, paper_bias)
