"""The paper's actuator path: the four action channels -> target velocity -> DSL velocity PID -> motor RPMs.

Action channels (gym-pybullet-drones ``ActionType.VEL``): a = [pitch, roll, thrust, gain]. Channels 0-2 give
a direction (normalised; a zero vector means "stop"), channel 3 the speed: target velocity =
speed_limit * |a3| * unit(a0, a1, a2), capped at the airframe's max speed. The PID is a batched port of
gym-pybullet-drones' ``DSLPIDControl`` in velocity mode (target position = current position, target yaw =
current yaw), so its position error and position integrator are identically zero and are not carried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asgard.sim.params import QuadrotorParams
from asgard.sim.rotations import cross, quat_to_rot, quat_to_rpy, wrap_angle
from asgard.sim.state import SimState

CHANNELS: tuple[str, str, str, str] = ("pitch", "roll", "thrust", "gain")
"""Names of the four action channels, in order."""


@dataclass(frozen=True)
class PIDGains:
    """Gains and PWM constants of the DSL PID (gym-pybullet-drones ``DSLPIDControl``)."""

    d_force: tuple[float, float, float] = (0.2, 0.2, 0.5)
    """Velocity-error gains of the force loop (its D term; the P and I terms act on a zero position error), N s/m."""
    p_torque: tuple[float, float, float] = (70000.0, 70000.0, 60000.0)
    """Rotation-error gains, PWM units per rad."""
    i_torque: tuple[float, float, float] = (0.0, 0.0, 500.0)
    """Rotation-error integral gains, PWM units per (rad s)."""
    d_torque: tuple[float, float, float] = (20000.0, 20000.0, 12000.0)
    """Euler-rate error gains, PWM units per (rad/s)."""
    pwm2rpm_scale: float = 0.2685
    """rpm = pwm2rpm_scale * pwm + pwm2rpm_const, rpm per PWM unit."""
    pwm2rpm_const: float = 4070.3
    """Offset of the PWM-to-RPM map, rpm."""
    min_pwm: float = 20000.0
    """Lowest motor PWM command, PWM units."""
    max_pwm: float = 65535.0
    """Highest motor PWM command, PWM units."""
    int_rot_limit: float = 1500.0
    """Clip on every attitude-integrator component, rad s."""
    int_rot_limit_xy: float = 1.0
    """Tighter clip on the roll and pitch integrator components, rad s."""
    torque_limit: float = 3200.0
    """Clip on each torque command, PWM units."""
    mixer: tuple[tuple[float, float, float], ...] = (
        (-0.5, -0.5, -1.0),
        (-0.5, 0.5, 1.0),
        (0.5, 0.5, -1.0),
        (0.5, -0.5, 1.0),
    )
    """CF2X mixer: motor i PWM += mixer[i] . (roll, pitch, yaw) torque command."""


def velocity_target(action: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """Target velocity (N, 3), m/s, of velocity actions (N, 4) = [pitch, roll, thrust, gain].

    The direction is unit(a0, a1, a2) (zero if all three are zero); the speed is speed_limit * |a3|, capped at
    the airframe's max speed. The action is not clipped: an attacked value outside [-1, 1] changes the
    direction and speed as the formula says.
    """
    d = action[:, :3]
    norm = np.sqrt(np.sum(d * d, axis=1))
    unit = d / np.where(norm > 0.0, norm, 1.0)[:, None]
    speed = np.minimum(params.speed_limit * np.abs(action[:, 3]), params.max_speed)
    return unit * speed[:, None]


def velocity_pid(
    state: SimState, target_vel: np.ndarray, params: QuadrotorParams, gains: PIDGains, dt: float
) -> np.ndarray:
    """One call of the DSL velocity PID for every drone; updates the PID memory in ``state`` in place.

    Args:
        state: current state (its ``pid_int_rot`` and ``pid_last_rpy`` are advanced).
        target_vel: (N, 3) target velocity, m/s.
        params: the airframe.
        gains: PID gains and PWM constants.
        dt: control period, s.

    Returns:
        (N, 4) motor speeds, rpm.
    """
    R = quat_to_rot(state.quat)
    rpy = quat_to_rpy(state.quat)
    # force loop: position error is zero in velocity mode, so only the velocity term and gravity remain
    force = np.asarray(gains.d_force) * (target_vel - state.vel)  # (N, 3), N
    force[:, 2] += params.weight
    body_z = R[:, :, 2]
    scalar_thrust = np.maximum(0.0, np.sum(force * body_z, axis=1))
    thrust_pwm = (np.sqrt(scalar_thrust / (4.0 * params.kf)) - gains.pwm2rpm_const) / gains.pwm2rpm_scale
    # desired attitude: body z along the force, heading kept at the current yaw
    z_d = force / np.maximum(np.sqrt(np.sum(force * force, axis=1)), 1e-12)[:, None]
    x_c = np.zeros_like(z_d)
    x_c[:, 0] = np.cos(rpy[:, 2])
    x_c[:, 1] = np.sin(rpy[:, 2])
    y_d = cross(z_d, x_c)
    y_d /= np.maximum(np.sqrt(np.sum(y_d * y_d, axis=1)), 1e-12)[:, None]
    x_d = cross(y_d, z_d)
    R_d = np.stack([x_d, y_d, z_d], axis=2)  # columns x_d, y_d, z_d
    # attitude loop: e_R = vee(R_d^T R - R^T R_d)
    M = np.einsum("nki,nkj->nij", R_d, R)  # R_d^T R
    e_rot = np.empty((R.shape[0], 3))
    e_rot[:, 0] = M[:, 2, 1] - M[:, 1, 2]
    e_rot[:, 1] = M[:, 0, 2] - M[:, 2, 0]
    e_rot[:, 2] = M[:, 1, 0] - M[:, 0, 1]
    rate_err = -wrap_angle(rpy - state.pid_last_rpy) / dt  # target Euler rates are zero
    state.pid_last_rpy[:] = rpy
    integ = state.pid_int_rot
    integ -= e_rot * dt
    np.clip(integ, -gains.int_rot_limit, gains.int_rot_limit, out=integ)
    np.clip(integ[:, :2], -gains.int_rot_limit_xy, gains.int_rot_limit_xy, out=integ[:, :2])
    torque = -np.asarray(gains.p_torque) * e_rot + np.asarray(gains.d_torque) * rate_err
    torque += np.asarray(gains.i_torque) * integ
    np.clip(torque, -gains.torque_limit, gains.torque_limit, out=torque)
    mixer = np.asarray(gains.mixer)
    pwm = thrust_pwm[:, None] + (
        torque[:, 0:1] * mixer[:, 0] + torque[:, 1:2] * mixer[:, 1] + torque[:, 2:3] * mixer[:, 2]
    )
    np.clip(pwm, gains.min_pwm, gains.max_pwm, out=pwm)
    return gains.pwm2rpm_scale * pwm + gains.pwm2rpm_const
