"""Named layouts of the flat arrays that cross module boundaries: field name -> slice, in one place.

Every writer and every reader of these arrays uses these layouts instead of positions:

* :data:`STATE` (12): the physical state o_t the simulator reports and the paper names.
* :data:`OBS` (20): the policy observation (:meth:`asgard.tasks.waypoint.WaypointTask.observe` writes it).
* :data:`CURRENT` (8): the observation after o_t, the student encoder's current input.
* :data:`PRIVILEGED` (11): the privileged attack information x_t (:class:`asgard.attacks.AttackInjector`
  writes it; the teacher's synthetic attacks write it too).
* :data:`HISTORY_ENTRY` (16): one entry of the student's history, ``[o_k, received a'_{k-1}]``.

A :class:`Layout` gives ``layout[name]`` (a slice), ``layout.get(x, name)`` (the field's columns of an ``(..., dim)``
array or tensor), ``layout.pack(**fields)`` (the array from its fields, NumPy or torch) and ``layout.names`` (one
name per column). tests/test_layout.py checks each writer against the readers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from asgard.errors import ConfigError

__all__ = ["CHANNELS", "CURRENT", "HISTORY_ENTRY", "OBS", "PRIVILEGED", "STATE", "Layout"]

CHANNELS: tuple[str, ...] = ("pitch", "roll", "thrust", "gain")
"""The paper's four action channels, in action order (``asgard.sim.control.CHANNELS`` is this)."""


@dataclass(frozen=True)
class Layout:
    """Consecutive named fields of a flat last dimension."""

    name: str
    """What the array is (for error messages)."""
    fields: tuple[tuple[str, tuple[str, ...]], ...]
    """``(field, column names)`` in order; a field's size is its number of columns."""

    @property
    def dim(self) -> int:
        """Width of the array."""
        return sum(len(cols) for _, cols in self.fields)

    @property
    def names(self) -> tuple[str, ...]:
        """One name per column, in order."""
        return tuple(c for _, cols in self.fields for c in cols)

    @property
    def field_names(self) -> tuple[str, ...]:
        """The fields, in order."""
        return tuple(f for f, _ in self.fields)

    def __getitem__(self, field: str) -> slice:
        start = 0
        for f, cols in self.fields:
            if f == field:
                return slice(start, start + len(cols))
            start += len(cols)
        raise ConfigError(f"{self.name} has no field {field!r}; fields: {list(self.field_names)}")

    def size(self, field: str) -> int:
        """Columns of ``field``."""
        s = self[field]
        return s.stop - s.start

    def get(self, x: Any, field: str) -> Any:
        """The columns of ``field`` of ``x`` ``(..., dim)`` (a view where the array type allows)."""
        if x.shape[-1] != self.dim:
            raise ConfigError(f"{self.name}: array has {x.shape[-1]} columns; expected {self.dim} "
                              f"({list(self.field_names)})")
        return x[..., self[field]]

    def pack(self, **values: Any) -> Any:
        """The ``(..., dim)`` array of the given fields (every field, each ``(..., size)``; a size-1 field may be
        ``(...,)``), NumPy or torch like the inputs (float32 for NumPy)."""
        missing = [f for f in self.field_names if f not in values]
        extra = [f for f in values if f not in self.field_names]
        if missing or extra:
            raise ConfigError(f"{self.name}.pack: missing fields {missing}, unknown fields {extra}; fields: "
                              f"{list(self.field_names)}")
        arrays = {f: values[f] if hasattr(values[f], "ndim") else np.asarray(values[f]) for f in self.field_names}
        ndim = max((a.ndim for f, a in arrays.items() if self.size(f) > 1), default=1)  # batch dims + 1
        parts = [a[..., None] if self.size(f) == 1 and a.ndim == ndim - 1 else a for f, a in arrays.items()]
        if type(parts[0]).__module__.startswith("torch"):
            import torch

            return torch.cat(parts, dim=-1)
        return np.concatenate([np.asarray(p, dtype=np.float32) for p in parts], axis=-1)


STATE = Layout("state o_t", (
    ("pos", ("x", "y", "z")),  # m, world frame
    ("rpy", ("roll", "pitch", "yaw")),  # rad
    ("vel", ("vx", "vy", "vz")),  # m/s, world frame
    ("ang_vel", ("wx", "wy", "wz")),  # rad/s
))
"""The 12-d physical state o_t (``asgard.sim.state.SimState.kinematics`` order)."""

CURRENT = Layout("current input", (
    ("target_rel", ("dx_target", "dy_target", "dz_target")),  # g_t - p_t, m
    ("prev_action", tuple(f"prev_{c}" for c in CHANNELS)),  # the policy's previous clean action
    ("final", ("final_target",)),  # 1 if g_t is the mission's last waypoint
))
"""The observation after o_t: the student encoder's current input (8)."""

OBS = Layout("observation", (("state", STATE.names), *CURRENT.fields))
"""The policy observation (20): ``[o_t, g_t - p_t, a_{t-1}, final]``."""

PRIVILEGED = Layout("privileged info x_t", (
    ("bias", tuple(f"bias_{c}" for c in CHANNELS)),  # the bias applied now, action units
    ("active", ("active",)),  # 1 while the window covers this step
    ("elapsed_s", ("elapsed_s",)),  # s since the window started (0 when inactive)
    ("duration_s", ("duration_s",)),  # the window's length while active, s
    ("target_channels", tuple(f"target_{c}" for c in CHANNELS)),  # 1 for the window's channels while active
))
"""The privileged attack information x_t (11)."""

HISTORY_ENTRY = Layout("history entry", (
    ("state", STATE.names),
    ("prev_received", tuple(f"prev_received_{c}" for c in CHANNELS)),  # the action received on the step before
))
"""One entry of the student's history (16): o_k and the received action of the step that led to it."""
