"""A model-based disturbance observer: estimate the action bias from the drone's velocity response, subtract it.

The reference defence of the classical control answer to an actuator disturbance. Its plant model is asgard's
own actuator path (:mod:`asgard.sim.control`): an action ``a = [pitch, roll, thrust, gain]`` commands the
velocity ``v*(a) = speed_limit |a3| unit(a0, a1, a2)`` (capped at the airframe's max speed), and the velocity PID's
force loop ``m dv/dt = d_force (v* - v)`` (gravity is compensated exactly) makes each velocity axis a first-order
lag with time constant ``tau = m / d_force`` (0.135 s horizontally, 0.054 s vertically for the CF2X). Per control
step of ``dt`` the model predicts ``v_t = v_{t-1} + alpha (v*(r_{t-1}) - v_{t-1})``, ``alpha = 1 - exp(-dt / tau)``,
from a *reference* command r_{t-1}; the observed v_t differs from it by ``alpha (v*(e_{t-1}) - v*(r_{t-1}))``,
where e_{t-1} is what actually reached the actuators. The observer turns that velocity mismatch into an action
estimate through the pseudo-inverse of the Jacobian of v* at e_{t-1} (along-track error -> gain channel,
cross-track error -> direction channels), integrates it with time constant ``time_constant_s`` and executes
``received - estimate`` with the gain channel clipped to [-1, 1]: the policy never commands a gain outside it
(:data:`asgard.nets.ACTION_BOUND`), so a larger executed speed is the estimate's error, never the policy's intent;
where the clip acts, the gain's estimate is set back to ``received - executed`` (anti-windup by back-calculation),
so it never stands for a speed the policy cannot ask for. The direction channels are not clipped: only their
direction reaches v*, and clipping them to the box would turn the direction (it stalled the estimate of a pitch bias
of 4 at 3 in the tests). The first-order model ignores the attitude loop (the horizontal force needs a tilt
first: the measured step response rises in about 0.27 s and overshoots by a third), so in turns, stops and the
take-off it misreads the response; that misfit, not the bias, is what a clean flight's executed action differs by
(measured on the scripted controller over random missions: 0.02 per channel on average, 0.12 at most, with the
default 2 s time constant; 0.03 and 0.2 with 1 s).

Why the clip (measured 2026-12-18 on the paper-scale seed-0 ASGARD student, 24 clean missions): without it the
observer crashed 12 % of clean flights (over_tilt). That policy flies with its gain at the bound 1 most of the time;
in turns the first-order model's misfit reads as a bias that lowers the gain, the estimate ran negative, the executed
gain rose to 4 (four times the policy's top speed), the misfit grew with the speed and the attitude, and the
estimate wound up until the drone tipped over. The clip keeps the executed gain at the policy's 1 there: no crash
in the same 24 missions, clean or under Table 1's pitch, thrust and gain draws.

What it can see is set by ``ObserverConfig.reference`` (docs/threat-models.md):

* ``stored``: r_{t-1} is the pipeline's stored previous command, the ``a_{t-1}`` of the observation (the policy's
  clean action under ``paper``). The mismatch is then the effective bias ``received - clean`` and the estimate
  converges to it. Under ``echo`` the stored command is the received one, so the mismatch vanishes and the
  observer sees no attack; under ``blind-monitor`` the stored command is hidden and this reference is refused.
* ``received``: r_{t-1} is the received command itself (all a blind monitor has). The mismatch is then only what
  happens between the observer and the plant (an actuator fault, a disturbance downstream): an attack written
  upstream of the observer, which is every attack of asgard's attack point, leaves the response exactly as the
  received command predicts, so the estimate stays at zero. This is the measured reason the classical observer is
  no answer to ``blind-monitor``: the bias is not observable from the physical response without a model of what
  the policy meant to command.

Two parts of a bias are unobservable in the velocity and are never estimated: the part of a direction-channel bias
along the executed direction (only the direction of (a0, a1, a2) reaches v*, not its norm) and the sign of the
gain channel (v* depends on |a3|). The estimate's component along the executed direction decays with the same
time constant (the minimum-norm estimate), so under a bias along the flight direction the executed action differs
from the clean one by a positive multiple of its direction: the same commanded velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asgard.defences.protocol import DefenceContext
from asgard.errors import ConfigError, check_positive, check_rows
from asgard.layout import OBS, STATE
from asgard.nets.actor_critic import ACTION_BOUND
from asgard.sim.simulator import SimConfig

__all__ = ["OBSERVER_REFERENCES", "DisturbanceObserver", "ObserverConfig"]

OBSERVER_REFERENCES: tuple[str, ...] = ("stored", "received")
"""Which command the observer compares the response with (see the module docstring)."""


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of the disturbance observer (module docstring)."""

    reference: str = "stored"
    """``stored``: the pipeline's stored previous command (the observation's a_{t-1}; refused under
    ``blind-monitor``); ``received``: the received command (all a blind monitor reads)."""
    time_constant_s: float = 2.0
    """Time constant of the estimate's low-pass (the integrator of the velocity mismatch), s: a constant bias is
    estimated to within e^-1 of its observable part after about this long (a few plant lags tau longer)."""
    min_speed_mps: float = 0.02
    """Below this commanded speed the direction of v* is not measurable: the direction channels' estimate is held,
    m/s."""

    def __post_init__(self) -> None:
        if self.reference not in OBSERVER_REFERENCES:
            raise ConfigError(f"ObserverConfig.reference={self.reference!r} is unknown; allowed: "
                              f"{list(OBSERVER_REFERENCES)}")
        check_positive("ObserverConfig.time_constant_s", self.time_constant_s)
        check_positive("ObserverConfig.min_speed_mps", self.min_speed_mps)


class DisturbanceObserver:
    """The disturbance observer as a :class:`~asgard.defences.Defence` (batched, memory per env).

    It reads the sensed velocity (``context.obs``'s state columns), the received action and, with
    ``reference="stored"``, the observation's previous command; nothing else (no latent).

    Args:
        config: observer settings.
        sim: the simulator whose actuator path it models (rates, airframe, PID gains); default ``SimConfig()``.
    """

    def __init__(self, config: ObserverConfig | None = None, sim: SimConfig | None = None) -> None:
        self.config = cfg = config or ObserverConfig()
        sim = sim or SimConfig()
        p = sim.params
        dt = 1.0 / sim.ctrl_hz
        tau = p.mass / np.asarray(sim.gains.d_force, dtype=np.float64)  # (3,) velocity lag per axis, s
        self.alpha = 1.0 - np.exp(-dt / tau)
        """``(3,)`` the model's per-step velocity response fraction per axis."""
        self.rate = 1.0 - np.exp(-dt / cfg.time_constant_s)
        """Per-step fraction of the mismatch taken into the estimate."""
        self.speed_limit, self.max_speed = p.speed_limit, p.max_speed
        self.estimate = np.zeros((0, 4))
        """``(N, 4)`` the current bias estimate, action units (executed = received - estimate)."""
        self._prev_vel = np.zeros((0, 3))
        self._prev_executed = np.zeros((0, 4))
        self._prev_received = np.zeros((0, 4))
        self._valid = np.zeros(0, dtype=bool)  # a previous step of this episode exists

    def _allocate(self, n: int) -> None:
        if self.estimate.shape[0] != n:
            self.estimate = np.zeros((n, 4))
            self._prev_vel = np.zeros((n, 3))
            self._prev_executed = np.zeros((n, 4))
            self._prev_received = np.zeros((n, 4))
            self._valid = np.zeros(n, dtype=bool)

    def reset(self, mask: np.ndarray) -> None:
        """Forget the estimate and the previous step of the envs in ``mask`` ``(N,)``."""
        mask = np.asarray(mask, dtype=bool)
        self._allocate(mask.shape[0])
        self.estimate[mask] = 0.0
        self._valid[mask] = False

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the envs ``rows`` (indices; a repeated one is copied) and their estimates, in that order."""
        rows = check_rows("DisturbanceObserver.take_rows", rows, self.estimate.shape[0])
        for name in ("estimate", "_prev_vel", "_prev_executed", "_prev_received", "_valid"):
            setattr(self, name, getattr(self, name)[rows])

    def target_velocity(self, action: np.ndarray) -> np.ndarray:
        """``(N, 3)`` v*(a) of actions ``(N, 4)``, m/s (:func:`asgard.sim.control.velocity_target`'s formula)."""
        d = action[:, :3]
        norm = np.linalg.norm(d, axis=1)
        unit = d / np.where(norm > 0.0, norm, 1.0)[:, None]
        return unit * np.minimum(self.speed_limit * np.abs(action[:, 3]), self.max_speed)[:, None]

    def _action_step(self, executed: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """``(N, 4)`` the action change that explains the velocity-target error ``dv (N, 3)`` at ``executed``
        (pseudo-inverse of dv*/da), with the unobservable along-direction part of the estimate decayed."""
        d = executed[:, :3]
        norm = np.linalg.norm(d, axis=1)
        unit = d / np.where(norm > 0.0, norm, 1.0)[:, None]
        speed = np.minimum(self.speed_limit * np.abs(executed[:, 3]), self.max_speed)
        along = np.sum(unit * dv, axis=1)
        step = np.zeros_like(executed)
        moving = (speed >= self.config.min_speed_mps) & (norm > 0.0)
        cross = dv - along[:, None] * unit
        step[:, :3] = np.where(moving[:, None], (norm / np.where(moving, speed, 1.0))[:, None] * cross, 0.0)
        est_along = np.sum(self.estimate[:, :3] * unit, axis=1)
        step[:, :3] -= np.where(moving[:, None], est_along[:, None] * unit, 0.0)  # minimum-norm: decay what v* hides
        uncapped = self.speed_limit * np.abs(executed[:, 3]) < self.max_speed
        gain_slope = self.speed_limit * np.where(executed[:, 3] >= 0.0, 1.0, -1.0)  # dv*/da3 along the direction
        step[:, 3] = np.where(uncapped & (norm > 0.0), along / gain_slope, 0.0)
        return step

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """Update the estimate from the velocity response to the previous step, then execute ``received -
        estimate`` with the gain clipped to [-1, 1] and its estimate set back where the clip acts (module
        docstring)."""
        received = np.asarray(received, dtype=np.float64)
        n = received.shape[0]
        self._allocate(n)
        vel = np.asarray(STATE.get(OBS.get(context.obs, "state"), "vel"), dtype=np.float64)  # (N, 3) m/s
        if self.config.reference == "stored":
            reference = np.asarray(OBS.get(context.obs, "prev_action"), dtype=np.float64)
            if not np.all(np.isfinite(reference[self._valid])):
                raise ConfigError("DisturbanceObserver(reference='stored'): the context hides the pipeline's stored "
                                  "previous command (a blind-monitor context); use reference='received'")
        else:
            reference = self._prev_received
        upd = self._valid
        if upd.any():
            predicted = self._prev_vel + self.alpha * (self.target_velocity(reference) - self._prev_vel)
            dv = (vel - predicted) / self.alpha  # v*(e_{t-1}) - v*(r_{t-1}) + model error, m/s
            step = self._action_step(self._prev_executed, dv)
            self.estimate = np.where(upd[:, None], self.estimate + self.rate * step, self.estimate)
        executed = received - self.estimate
        raw_gain = executed[:, 3].copy()
        executed[:, 3] = np.clip(raw_gain, -ACTION_BOUND, ACTION_BOUND)  # the speed the policy can command
        self.estimate[:, 3] = np.where(executed[:, 3] != raw_gain, received[:, 3] - executed[:, 3],
                                       self.estimate[:, 3])  # anti-windup
        self._prev_vel = vel.copy()
        self._prev_executed = executed.copy()
        self._prev_received = received.copy()
        self._valid = np.ones(n, dtype=bool)
        return executed
