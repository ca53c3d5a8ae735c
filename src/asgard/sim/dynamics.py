"""Rigid-body dynamics of N quadrotors, one physics substep at a time (the reference's PYB physics).

Forces: per-propeller thrust kf rpm^2 along body z applied at the propeller positions (hence the roll/pitch
torques r x f), the yaw reaction torque km sum(spin_i rpm_i^2), gravity, and optionally PyBullet's default
multibody damping (linear and angular acceleration -(0.04 + 0.04 |v|) v). Integration is semi-implicit Euler
in Bullet's order: velocities from the accelerations, then position from the new velocity and orientation by
the exponential map of the new body rate. A ground plane keeps the bottom of the collision cylinder at z >= 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asgard.sim.params import QuadrotorParams
from asgard.sim.rotations import cross, integrate_quat, quat_to_rot
from asgard.sim.state import SimState

DAMPING_LINEAR = 0.04
"""PyBullet's default multibody linear damping coefficient (both the constant and the |v| term), 1/s."""
DAMPING_ANGULAR = 0.04
"""PyBullet's default multibody angular damping coefficient (both terms), 1/s."""


@dataclass(frozen=True)
class MotorWrench:
    """Body-frame wrench of the motors for the RPMs held over one control step."""

    thrust: np.ndarray
    """(N,) total thrust along body z, N."""
    torque: np.ndarray
    """(N, 3) body-frame torque, N m."""


def motor_wrench(rpm: np.ndarray, params: QuadrotorParams) -> MotorWrench:
    """Thrust and torque of the four propellers at ``rpm`` (N, 4)."""
    rpm2 = rpm * rpm
    f = params.kf * rpm2  # (N, 4) per-propeller force, N
    pos = np.asarray(params.prop_positions)  # (4, 3)
    spin = np.asarray(params.prop_spin, dtype=float)  # (4,)
    torque = np.empty((rpm.shape[0], 3))
    # r_i x (0, 0, f_i) = (y_i f_i, -x_i f_i, 0); summed term by term to stay batch independent
    torque[:, 0] = f[:, 0] * pos[0, 1] + f[:, 1] * pos[1, 1] + f[:, 2] * pos[2, 1] + f[:, 3] * pos[3, 1]
    torque[:, 1] = -(f[:, 0] * pos[0, 0] + f[:, 1] * pos[1, 0] + f[:, 2] * pos[2, 0] + f[:, 3] * pos[3, 0])
    torque[:, 2] = params.km * (
        spin[0] * rpm2[:, 0] + spin[1] * rpm2[:, 1] + spin[2] * rpm2[:, 2] + spin[3] * rpm2[:, 3]
    )
    thrust = f[:, 0] + f[:, 1] + f[:, 2] + f[:, 3]
    return MotorWrench(thrust=thrust, torque=torque)


def substep(
    state: SimState,
    wrench: MotorWrench,
    params: QuadrotorParams,
    dt: float,
    *,
    damping: bool = True,
    ground: bool = True,
) -> None:
    """Advance ``state`` in place by one physics step of ``dt`` seconds under a constant motor wrench."""
    R = quat_to_rot(state.quat)
    acc = R[:, :, 2] * (wrench.thrust / params.mass)[:, None]  # (N, 3), m/s^2
    acc[:, 2] -= params.gravity
    inertia = params.inertia
    w = state.ang_vel  # (N, 3) body frame
    ang_acc = (wrench.torque - cross(w, w * inertia)) / inertia  # Euler's equations, rad/s^2
    if damping:
        v = state.vel
        acc -= (DAMPING_LINEAR + DAMPING_LINEAR * np.sqrt(np.sum(v * v, axis=1)))[:, None] * v
        ang_acc -= (DAMPING_ANGULAR + DAMPING_ANGULAR * np.sqrt(np.sum(w * w, axis=1)))[:, None] * w
    state.vel += dt * acc
    state.ang_vel += dt * ang_acc
    state.pos += dt * state.vel
    state.quat[:] = integrate_quat(state.quat, state.ang_vel, dt)
    if ground:
        floor = 0.5 * params.collision_height
        below = state.pos[:, 2] < floor
        if np.any(below):
            state.pos[below, 2] = floor
            state.vel[below, 2] = np.maximum(state.vel[below, 2], 0.0)
            state.contact |= below
