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

from asgard.layout import CHANNELS as LAYOUT_CHANNELS
from asgard.sim.params import QuadrotorParams
from asgard.sim.rotations import wrap_angle
from asgard.sim.state import SimState

CHANNELS = LAYOUT_CHANNELS
"""Names of the four action channels, in order (defined with the array layouts, :mod:`asgard.layout`)."""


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
    # Component-first layout: every quantity is a (3, N) block of contiguous rows, so each operation is one
    # ufunc call. The formulas and their floating-point order are those of the straightforward (N, 3) form
    # (rotations.quat_to_rot / quat_to_rpy / cross, R_d^T R by einsum, sums over components left to right as
    # numpy's sum(axis=1) adds them), so the result is bit for bit that of the form this replaced, only faster.
    n = state.n
    x, y, z, w = state.quat.T.copy()
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    # rotation matrix R (body to world), stored by column: cols[j, k] = R[k, j]; rows 3, 4 repeat columns 0, 1
    cols = np.empty((5, 3, n))
    c0, c1, c2 = cols[0], cols[1], cols[2]
    c0[0] = 1.0 - 2.0 * (yy + zz)
    c1[0] = 2.0 * (xy - wz)
    c2[0] = 2.0 * (xz + wy)
    c0[1] = 2.0 * (xy + wz)
    c1[1] = 1.0 - 2.0 * (xx + zz)
    c2[1] = 2.0 * (yz - wx)
    c0[2] = 2.0 * (xz - wy)
    c1[2] = 2.0 * (yz + wx)
    c2[2] = 1.0 - 2.0 * (xx + yy)
    cols[3:] = cols[:2]
    # roll, pitch, yaw as quat_to_rpy: atan2(2(wx + yz), 1 - 2(xx + yy)), asin(2(wy - zx)), atan2(2(wz + xy), ...)
    rpy = np.empty((3, n))
    np.arctan2(c1[2], c2[2], out=rpy[0])
    np.arcsin(np.clip(2.0 * (wy - xz), -1.0, 1.0), out=rpy[1])
    np.arctan2(c0[1], c0[0], out=rpy[2])
    # force loop: position error is zero in velocity mode, so only the velocity term and gravity remain
    force = np.asarray(gains.d_force)[:, None] * (target_vel.T - state.vel.T)  # (3, N), N
    force[2] += params.weight
    f0, f1, f2 = force
    scalar_thrust = np.maximum(0.0, (f0 * c2[0] + f1 * c2[1]) + f2 * c2[2])  # projection on body z
    thrust_pwm = (np.sqrt(scalar_thrust / (4.0 * params.kf)) - gains.pwm2rpm_const) / gains.pwm2rpm_scale
    # desired attitude R_d = [x_d y_d z_d]: body z along the force, heading kept at the current yaw;
    # dirs[i] is column i of R_d, rows 3, 4 repeat columns 0, 1
    dirs = np.empty((5, 3, n))
    x_d, y_d, z_d = dirs[0], dirs[1], dirs[2]
    np.divide(force, np.maximum(np.sqrt((f0 * f0 + f1 * f1) + f2 * f2), 1e-12), out=z_d)
    cy, sy = np.cos(rpy[2]), np.sin(rpy[2])
    # y_d = z_d x (cos yaw, sin yaw, 0), written out as rotations.cross evaluates it
    y_d[0] = z_d[1] * 0.0 - z_d[2] * sy
    y_d[1] = z_d[2] * cy - z_d[0] * 0.0
    y_d[2] = z_d[0] * sy - z_d[1] * cy
    y_d /= np.maximum(np.sqrt((y_d[0] * y_d[0] + y_d[1] * y_d[1]) + y_d[2] * y_d[2]), 1e-12)
    x_d[0] = y_d[1] * z_d[2] - y_d[2] * z_d[1]  # x_d = y_d x z_d
    x_d[1] = y_d[2] * z_d[0] - y_d[0] * z_d[2]
    x_d[2] = y_d[0] * z_d[1] - y_d[1] * z_d[0]
    dirs[3:] = dirs[:2]
    # attitude loop: e_R = vee(R_d^T R - R^T R_d); only the six entries (R_d^T R)_ij = d_i . c_j that vee
    # needs are formed: e_R = (z_d.c1 - y_d.c2, x_d.c2 - z_d.c0, y_d.c0 - x_d.c1)
    plus = dirs[2:5] * cols[1:4]  # z_d*c1, x_d*c2, y_d*c0
    minus = dirs[1:4] * cols[2:5]  # y_d*c2, z_d*c0, x_d*c1
    e_rot = ((plus[:, 0] + plus[:, 1]) + plus[:, 2]) - ((minus[:, 0] + minus[:, 1]) + minus[:, 2])  # (3, N)
    rate_err = -wrap_angle(rpy - state.pid_last_rpy.T) / dt  # target Euler rates are zero
    state.pid_last_rpy[:] = rpy.T
    integ = state.pid_int_rot
    integ -= (e_rot * dt).T
    np.clip(integ, -gains.int_rot_limit, gains.int_rot_limit, out=integ)
    np.clip(integ[:, :2], -gains.int_rot_limit_xy, gains.int_rot_limit_xy, out=integ[:, :2])
    torque = -np.asarray(gains.p_torque)[:, None] * e_rot + np.asarray(gains.d_torque)[:, None] * rate_err
    torque += np.asarray(gains.i_torque)[:, None] * integ.T
    np.clip(torque, -gains.torque_limit, gains.torque_limit, out=torque)
    mixer = np.asarray(gains.mixer)  # (4, 3)
    pwm = thrust_pwm + (mixer[:, 0:1] * torque[0] + mixer[:, 1:2] * torque[1] + mixer[:, 2:3] * torque[2])  # (4, N)
    np.clip(pwm, gains.min_pwm, gains.max_pwm, out=pwm)
    pwm *= gains.pwm2rpm_scale
    pwm += gains.pwm2rpm_const
    return pwm.T.copy()
