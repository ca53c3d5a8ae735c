"""The control-step stepper: velocity action -> PID (once per control step) -> physics substeps.

``Simulator`` holds only configuration; the state lives in a :class:`SimState` the caller owns, so the same
simulator steps the real state and any copy of it (the clean counterfactual).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from asgard.errors import ConfigError, check_array, check_positive
from asgard.sim.control import PIDGains, velocity_pid, velocity_target
from asgard.sim.dynamics import integrate, motor_wrench
from asgard.sim.params import QuadrotorParams
from asgard.sim.state import SimState


@dataclass(frozen=True)
class SimConfig:
    """Simulator configuration."""

    ctrl_hz: int = 30
    """Control rate: PID calls and policy actions per second, Hz."""
    physics_hz: int = 240
    """Physics rate, Hz; must be a whole multiple of ``ctrl_hz``."""
    damping: bool = True
    """Apply PyBullet's default multibody damping (the reference's RL envs carry it)."""
    ground: bool = True
    """Keep drones above a ground plane at z = 0 and report contact."""
    reference_force_timing: bool = False
    """Rotate the propeller forces with the orientation from the start of the previous physics step, as
    gym-pybullet-drones' PyBullet does (it applies them to the URDF's zero-mass propeller links, whose cached frames
    lag the body by one step; see :mod:`asgard.sim.dynamics`). Off (the default, the model every committed result
    was made with): the forces act in the current body frame, as when they are applied to the base link."""
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    """The airframe."""
    gains: PIDGains = field(default_factory=PIDGains)
    """The velocity PID."""

    def __post_init__(self) -> None:
        for name in ("ctrl_hz", "physics_hz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ConfigError(f"SimConfig.{name}={value!r} must be a positive integer, Hz")
            check_positive(f"SimConfig.{name}", value)
        for name in ("damping", "ground", "reference_force_timing"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigError(f"SimConfig.{name}={getattr(self, name)!r} must be True or False")
        if self.physics_hz % self.ctrl_hz != 0:
            raise ConfigError(
                f"SimConfig.physics_hz={self.physics_hz} is not a multiple of ctrl_hz={self.ctrl_hz}; "
                f"allowed physics rates are k * {self.ctrl_hz} Hz for an integer k >= 1"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return self.physics_hz // self.ctrl_hz

    @property
    def ctrl_dt(self) -> float:
        """Control period, s."""
        return 1.0 / self.ctrl_hz

    @property
    def physics_dt(self) -> float:
        """Physics period, s."""
        return 1.0 / self.physics_hz


class Simulator:
    """Steps batched :class:`SimState` objects by one control step."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config or SimConfig()

    def hover_state(self, pos: np.ndarray, **kwargs: Any) -> SimState:
        """A state at ``pos`` (N, 3) with the motors at hover RPM (other fields as :meth:`SimState.create`)."""
        return SimState.create(pos, rpm=self.config.params.hover_rpm, **kwargs)

    def step(
        self,
        state: SimState,
        action: np.ndarray,
        *,
        on_nonfinite: Literal["raise", "flag"] = "raise",
    ) -> np.ndarray:
        """Advance ``state`` in place by one control step under velocity ``action`` (N, 4).

        Args:
            state: the drones to step (modified in place).
            action: [pitch, roll, thrust, gain] per drone; not clipped.
            on_nonfinite: ``"raise"`` rejects a NaN/inf action with :class:`ConfigError`; ``"flag"`` leaves
                those drones' state untouched and reports them, as does a state that turns non-finite
                (a blow-up), so one faulty drone never affects the others.

        Returns:
            (N,) bool fault mask: drones whose action or resulting state was not finite.
        """
        if on_nonfinite not in ("raise", "flag"):
            raise ConfigError(f"on_nonfinite={on_nonfinite!r}; allowed: 'raise', 'flag'")
        action = check_array("action", action, (state.n, 4), finite=on_nonfinite == "raise")
        bad_action = ~np.all(np.isfinite(action), axis=1)
        cfg = self.config
        before = state.copy() if on_nonfinite == "flag" else None
        if np.any(bad_action):
            action = np.where(bad_action[:, None], 0.0, action)
        with np.errstate(all="ignore"):
            target = velocity_target(action, cfg.params)
            rpm = velocity_pid(state, target, cfg.params, cfg.gains, cfg.ctrl_dt)
            self._substeps(state, rpm)
        fault = bad_action | ~state.finite()
        if np.any(fault):
            if before is None:
                raise FloatingPointError(f"simulation became non-finite for drones {np.flatnonzero(fault)[:8]}")
            state.reset(fault, before)
        return fault

    def step_rpm(self, state: SimState, rpm: np.ndarray) -> None:
        """Advance ``state`` by one control step with the motors held at ``rpm`` (N, 4) (no PID)."""
        rpm = check_array("rpm", rpm, (state.n, 4))
        self._substeps(state, rpm)

    def _substeps(self, state: SimState, rpm: np.ndarray) -> None:
        """Hold ``rpm`` over the control step's physics substeps; contact is reported for this step only."""
        cfg = self.config
        state.rpm[:] = rpm
        state.contact[:] = False
        integrate(state, motor_wrench(rpm, cfg.params), cfg.params, cfg.physics_dt, cfg.substeps,
                  damping=cfg.damping, ground=cfg.ground, reference_force_timing=cfg.reference_force_timing)
