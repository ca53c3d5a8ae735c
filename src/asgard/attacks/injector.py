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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from asgard.attacks.channels import CHANNELS, NUM_CHANNELS, attack_class
from asgard.attacks.spec import PROFILE_CODES, AttackWindow, Profile
from asgard.errors import ConfigError
from asgard.layout import PRIVILEGED

__all__ = [
    "PRIVILEGED_DIM",
    "PRIVILEGED_FIELDS",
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
_PROFILE_BY_CODE = {code: profile for profile, code in PROFILE_CODES.items()}


def _check_hz(field: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ConfigError(f"{field}={value!r} must be a positive integer, Hz")
    return int(value)


def _check_mask(field: str, mask: object, n: int) -> np.ndarray:
    arr = np.asarray(mask)
    if arr.shape != (n,) or arr.dtype != np.bool_:
        raise ConfigError(f"{field} has shape {arr.shape} and dtype {arr.dtype}; expected a bool array ({n},)")
    return arr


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

    def __post_init__(self) -> None:
        _check_hz("BatchWindows.ctrl_hz", self.ctrl_hz)
        attacked = np.asarray(self.attacked)
        if attacked.ndim != 1:
            raise ConfigError(f"BatchWindows.attacked has shape {attacked.shape}; expected (N,)")
        n = attacked.shape[0]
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
                )
            )
        return out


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

    def reset(self, mask: np.ndarray, windows: BatchWindows) -> None:
        """Start new episodes: the envs where ``mask`` is True take their rows of ``windows``.

        Args:
            mask: (N,) bool, the envs being reset.
            windows: N rows, or ``mask.sum()`` rows for the masked envs (see :meth:`BatchWindows.set`).
        """
        self.windows.set(mask, windows)

    def apply(self, clean_action: np.ndarray, step: np.ndarray) -> InjectionResult:
        """Corrupt the clean actions of one control step.

        Args:
            clean_action: (N, 4) finite actions from the policy, action units.
            step: (N,) integer episode step index of each env (0 at the episode's first control step).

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
