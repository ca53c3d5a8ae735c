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
from asgard.sim.state import SimState

# PyBullet's defaults are the single-precision literal 0.04f (0.03999999910593033 as a double): measured with
# the PyBullet parity test, one step of a body moving at 1 m/s loses exactly dt * 0.04f * (1 + 1) m/s. Using the
# double 0.04 instead left a 2e-8 relative error per step (about 5e-8 m after 2 s), harmless but not exact.
DAMPING_LINEAR = float(np.float32(0.04))
"""PyBullet's default multibody linear damping coefficient (both the constant and the |v| term), 1/s."""
DAMPING_ANGULAR = float(np.float32(0.04))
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
    integrate(state, wrench, params, dt, 1, damping=damping, ground=ground)


def integrate(
    state: SimState,
    wrench: MotorWrench,
    params: QuadrotorParams,
    dt: float,
    steps: int,
    *,
    damping: bool = True,
    ground: bool = True,
) -> None:
    """Advance ``state`` in place by ``steps`` physics steps of ``dt`` seconds under a constant motor wrench.

    Bit for bit the same as calling :func:`substep` ``steps`` times, but the state is converted to the
    component-first working layout only once.
    """
    _Integrator(state, wrench, params, dt, damping=damping, ground=ground).run(steps)


class _Integrator:
    """Working copy of a state in a component-first layout, advanced by preallocated in-place operations.

    Speed notes (none changes a result bit; tests/test_pybullet_parity.py checks PyBullet parity, and the
    operation order below is that of the plain formulas in the comments):

    * components are contiguous rows of (3, N) arrays, so every operation is one ufunc call on contiguous
      memory with ``out=`` buffers (no temporaries); only body z (the third column of R) is computed;
    * vectors whose cross products are needed are stored as 5 rows (x, y, z, x, y), so the cyclic shifts
      (y, z, x) and (z, x, y) are the views [1:4] and [2:5];
    * sums over components are written out left to right, which is the order numpy's ``sum(axis=1)`` of
      the former code used (checked bitwise);
    * multiplying by 2 is exact, so 2 (x z + w y) is computed as (2x) z + (2y) w.
    Everything stays elementwise: a drone's result never depends on the batch it is in.
    """

    def __init__(
        self,
        state: SimState,
        wrench: MotorWrench,
        params: QuadrotorParams,
        dt: float,
        *,
        damping: bool,
        ground: bool,
    ) -> None:
        n = state.n
        self.state = state
        self.params = params
        self.dt = float(dt)
        self.damping = damping
        self.ground = ground
        self.pos = state.pos.T.copy()  # (3, N)
        self.vel = state.vel.T.copy()  # (3, N)
        self.w5 = np.empty((5, n))  # body rates, rows (x, y, z, x, y)
        self.w5[:3] = state.ang_vel.T
        self.w5[3:] = self.w5[:2]
        self.qv5 = np.empty((5, n))  # quaternion vector part, rows (x, y, z, x, y)
        self.qv5[:3] = state.quat[:, :3].T
        self.qv5[3:] = self.qv5[:2]
        self.qw = state.quat[:, 3].copy()  # (N,) scalar part
        self.thrust_per_mass = wrench.thrust / params.mass  # (N,)
        self.torque = wrench.torque.T.copy()  # (3, N)
        inertia = params.inertia
        self.inertia3 = inertia[:, None].copy()  # (3, 1)
        self.inertia5 = inertia[[0, 1, 2, 0, 1], None].copy()  # (5, 1)
        # scratch buffers
        self.acc = np.empty((3, n))
        self.ang_acc = np.empty((3, n))
        self.iw5 = np.empty((5, n))
        self.bv5 = np.empty((5, n))
        self.t3 = np.empty((3, n))
        self.nv = np.empty((3, n))
        self.nw = np.empty(n)
        self.s = np.empty(n)
        self.s2 = np.empty(n)
        self.x2 = np.empty(n)
        self.y2 = np.empty(n)

    def run(self, steps: int) -> None:
        """Do ``steps`` substeps, then write the result back into the state (in place)."""
        for _ in range(steps):
            self._step()
        st = self.state
        st.pos[:] = self.pos.T
        st.vel[:] = self.vel.T
        st.ang_vel[:] = self.w5[:3].T
        st.quat[:, :3] = self.qv5[:3].T
        st.quat[:, 3] = self.qw

    def _step(self) -> None:
        mul, add, sub, sqrt = np.multiply, np.add, np.subtract, np.sqrt
        dt = self.dt
        prm = self.params
        acc, ang_acc, t3, s, s2 = self.acc, self.ang_acc, self.t3, self.s, self.s2
        pos, vel, w5, qv5, qw = self.pos, self.vel, self.w5, self.qv5, self.qw
        w3 = w5[:3]
        qx, qy, qz = qv5[0], qv5[1], qv5[2]
        x2, y2 = self.x2, self.y2
        # linear acceleration: R e_z thrust / m - g e_z, with R e_z = (2(xz + wy), 2(yz - wx), 1 - 2(xx + yy))
        add(qx, qx, out=x2)
        add(qy, qy, out=y2)
        mul(x2, qz, out=acc[0])
        mul(y2, qw, out=s)
        acc[0] += s
        mul(y2, qz, out=acc[1])
        mul(x2, qw, out=s)
        acc[1] -= s
        mul(x2, qx, out=acc[2])
        mul(y2, qy, out=s)
        acc[2] += s
        sub(1.0, acc[2], out=acc[2])
        acc *= self.thrust_per_mass
        acc[2] -= prm.gravity
        # Euler's equations: (tau - w x (J w)) / J, body frame
        iw5 = self.iw5
        mul(w5, self.inertia5, out=iw5)
        mul(w5[1:4], iw5[2:5], out=t3)
        mul(w5[2:5], iw5[1:4], out=ang_acc)
        sub(t3, ang_acc, out=t3)  # w x (J w)
        sub(self.torque, t3, out=ang_acc)
        ang_acc /= self.inertia3
        if self.damping:
            # a -= (k + k |v|) v, the same for the body rates
            for vec, out, k in ((vel, acc, DAMPING_LINEAR), (w3, ang_acc, DAMPING_ANGULAR)):
                mul(vec, vec, out=t3)
                add(t3[0], t3[1], out=s)
                s += t3[2]
                sqrt(s, out=s)
                s *= k
                s += k
                mul(vec, s, out=t3)
                out -= t3
        # semi-implicit Euler: velocities first, then the position from the new velocity
        acc *= dt
        vel += acc
        ang_acc *= dt
        w3 += ang_acc
        w5[3:] = w5[:2]
        mul(vel, dt, out=t3)
        pos += t3
        # orientation: q <- q * exp(w dt / 2) with the new body rate (rotations.integrate_quat, inlined)
        mul(w3, w3, out=t3)
        add(t3[0], t3[1], out=s)
        s += t3[2]
        speed = sqrt(s, out=s)
        half = 0.5 * dt
        mul(speed, half, out=s2)  # half angle
        bw = np.cos(s2)
        sin_half = np.sin(s2, out=s2)
        small = speed < 1e-3
        if small.any():
            scale = np.where(small, half - (dt**3 / 48.0) * speed * speed, sin_half / np.where(small, 1.0, speed))
        else:
            scale = np.divide(sin_half, speed, out=s2)
        bv5 = self.bv5
        mul(w5, scale, out=bv5)
        # Hamilton product (a = q, b = dq): v = a_w b_v + b_w a_v + a_v x b_v, w = a_w b_w - a_v . b_v
        nv, nw = self.nv, self.nw
        mul(bv5[:3], qw, out=nv)
        mul(qv5[:3], bw, out=t3)
        nv += t3
        mul(qv5[1:4], bv5[2:5], out=t3)
        nv += t3
        mul(qv5[2:5], bv5[1:4], out=t3)
        nv -= t3
        mul(qw, bw, out=nw)
        mul(qv5[:3], bv5[:3], out=t3)
        nw -= t3[0]
        nw -= t3[1]
        nw -= t3[2]
        # renormalise
        mul(nv, nv, out=t3)
        add(t3[0], t3[1], out=s)
        s += t3[2]
        mul(nw, nw, out=s2)
        s += s2
        sqrt(s, out=s)
        np.divide(nv, s, out=qv5[:3])
        np.divide(nw, s, out=qw)
        qv5[3:] = qv5[:2]
        if self.ground:
            floor = 0.5 * prm.collision_height
            below = pos[2] < floor
            if below.any():
                pos[2, below] = floor
                vel[2, below] = np.maximum(vel[2, below], 0.0)
                self.state.contact |= below
