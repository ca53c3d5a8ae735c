"""Rigid-body dynamics of N quadrotors, one physics substep at a time (the reference's PYB physics).

Forces: per-propeller thrust kf rpm^2 along body z applied at the propeller positions (hence the roll/pitch
torques r x f), the yaw reaction torque km sum(spin_i rpm_i^2), gravity, and optionally PyBullet's default
multibody damping (linear and angular acceleration -(0.04 + 0.04 |v|) v). Integration is semi-implicit Euler
in Bullet's order: velocities from the accelerations, then position from the new velocity and orientation by
the exponential map of the new body rate. A ground plane keeps the bottom of the collision cylinder at z >= 0.

Force timing (``reference_force_timing``). gym-pybullet-drones applies each propeller's force to its own
zero-mass child link of the CF2X URDF (``applyExternalForce(linkIndex=i, LINK_FRAME)``) and the yaw torque to
link 4. PyBullet turns a LINK_FRAME force on a child link into a world vector with the link's cached world
transform, and Bullet refreshes that cache only in ``btMultiBody::forwardKinematics``: at the start of every
``stepSimulation`` (from the pose before the step) and when a body is loaded or reset. Forces applied between
two steps are therefore rotated by the orientation from the start of the previous step, R(q_prev), while the
body is at R(q). Bullet's articulated-body pass then takes the world force into the body frame with the current
orientation and applies it at the links' current positions. Per step, with d = R(q)^T R(q_prev) e_z (the stale
thrust axis seen in the body frame) and the motor wrench (tau_x, tau_y, tau_z) of the forces along e_z:
    force  = R(q_prev) e_z thrust                       (world frame)
    torque = sum_i r_i x (f_i d) + tau_z d = (tau_x d_z + tau_z d_x, tau_y d_z + tau_z d_y,
             tau_z d_z - tau_x d_x - tau_y d_y)            (body frame)
which is the plain model when q_prev = q. Off, the forces act in the current body frame, as they do when they
are applied to the base link (asgard's historical model). The thrust axis then leads the reference's by one
physics step (1/240 s): after one 30 Hz control step of a roll command from hover the reference's horizontal
velocity is 2/3 of the plain model's (56/84, the sums of the tilt over the substeps), and the RPMs of a clean
waypoint flight of the plain model, replayed in the reference, leave that flight's path by 1 mm within 1 s.
"""

from __future__ import annotations

import threading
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
    reference_force_timing: bool = False,
) -> None:
    """Advance ``state`` in place by one physics step of ``dt`` seconds under a constant motor wrench."""
    integrate(state, wrench, params, dt, 1, damping=damping, ground=ground,
              reference_force_timing=reference_force_timing)


def integrate(
    state: SimState,
    wrench: MotorWrench,
    params: QuadrotorParams,
    dt: float,
    steps: int,
    *,
    damping: bool = True,
    ground: bool = True,
    reference_force_timing: bool = False,
) -> None:
    """Advance ``state`` in place by ``steps`` physics steps of ``dt`` seconds under a constant motor wrench.

    Bit for bit the same as calling :func:`substep` ``steps`` times; the state is moved into the working
    layout only once, so this is the faster way to do a control step's substeps. ``reference_force_timing``
    rotates the forces with the orientation from the start of the previous step (``state.quat_prev``), as the
    reference's PyBullet does (module docstring); ``state.quat_prev`` is kept up to date either way.
    """
    ws = _workspace(state.n)
    ws.load(state, wrench, params, reference_force_timing)
    for k in range(steps):
        ws.step(float(dt), params, damping, ground, state.contact, reference_force_timing, k == steps - 1)
    ws.store(state)


# ---- the working layout -------------------------------------------------------------------------------------
#
# Per physics step the math is, in this order (all body-frame rates, R = R(q), J = diag(inertia)):
#     a     = R e_z thrust / m - g e_z  [- (k + k |v|) v]        R e_z = (2(xz + wy), 2(yz - wx), 1 - 2(xx + yy))
#     alpha = (tau - w x (J w)) / J     [- (k + k |w|) w]
#     v += dt a;  w += dt alpha;  p += dt v
#     q <- normalise(q * dq),  dq = (w sin(|w| dt/2) / |w|, cos(|w| dt/2))   (Taylor form of sin(x)/x if small)
#     ground: z >= collision_height / 2, vz >= 0 there, contact flagged.
# With the reference's force timing, R e_z in a is R(q_prev) e_z and tau is the torque of the module docstring,
# from d = z axis of r = conj(q) * q_prev; q_prev <- q before q is updated (every step with that timing, else at
# the last step of the call only, so a stored state always holds it).
# It is evaluated with preallocated in-place numpy operations on a component-first layout, in the same
# floating-point order as those formulas (so results are bit-identical to the plain (N, 3) code it replaced):
# * every component is a contiguous row, so each operation is one ufunc call on contiguous memory, and
#   operations that are the same for several rows (damping of v and w, the velocity updates) are one call;
# * vectors whose cross products are needed are stored as five rows (x, y, z, x, y): the cyclic shifts
#   (y, z, x) and (z, x, y) are then the views [1:4] and [2:5];
# * sums over components are written out left to right (the order of numpy's sum(axis=1) used before);
# * only the body z axis of R is formed.
# Everything is elementwise: a drone's result never depends on the batch it is in. The scratch buffers are
# cached per batch size and per thread (they hold nothing between calls).

_CACHE = threading.local()
_CACHE_SIZES = 4
"""Batch sizes whose workspaces (about 450 bytes per drone) are kept per thread; more clears the cache."""


def _workspace(n: int) -> _Workspace:
    cache: dict[int, _Workspace] | None = getattr(_CACHE, "ws", None)
    if cache is None:
        cache = _CACHE.ws = {}
    ws = cache.get(n)
    if ws is None:
        if len(cache) >= _CACHE_SIZES:
            cache.clear()
        ws = cache[n] = _Workspace(n)
    return ws


class _Workspace:
    """Buffers and fixed views for N drones; see the comment above."""

    def __init__(self, n: int) -> None:
        # kinematics: rows p(3), v(3), w(3), w_x, w_y
        self.kin = kin = np.empty((11, n))
        self.pos, self.vel, self.w3, self.w5 = kin[0:3], kin[3:6], kin[6:9], kin[6:11]
        self.vz = kin[5]
        self.vw = kin[3:9]  # v and w, the rows damped and integrated together
        self.vw2 = kin[3:9].reshape(2, 3, n)
        self.w_src, self.w_dup = kin[6:8], kin[9:11]
        # orientation: rows w, x, y, z, x, y (scalar part first, then the 5-row vector part)
        self.q6 = q6 = np.empty((6, n))
        self.q4, self.qw, self.qv3 = q6[0:4], q6[0], q6[1:4]
        self.qz, self.qxy = q6[3], q6[1:3]
        self.q_src, self.q_dup = q6[1:3], q6[4:6]
        self.qv_cyc1, self.qv_cyc2 = q6[2:5], q6[3:6]
        # orientation at the start of the previous step, same layout
        self.p6 = p6 = np.empty((6, n))
        self.pw, self.pv3, self.pz, self.pxy = p6[0], p6[1:4], p6[3], p6[1:3]
        self.p_src, self.p_dup = p6[1:3], p6[4:6]
        self.pv_cyc1, self.pv_cyc2 = p6[2:5], p6[3:6]
        # reference force timing: r = conj(q) * q_prev (rows w, x, y, z), d = its z axis, the effective torque
        self.r4 = r4 = np.empty((4, n))
        self.rw, self.rv3, self.rz, self.rxy = r4[0], r4[1:4], r4[3], r4[1:3]
        self.d3 = d3 = np.empty((3, n))
        self.d0, self.d1, self.d2, self.d01 = d3[0], d3[1], d3[2], d3[0:2]
        self.torque_eff = te = np.empty((3, n))
        self.te01, self.te2 = te[0:2], te[2]
        # accelerations: rows linear(3), angular(3)
        self.acc6 = acc6 = np.empty((6, n))
        self.acc, self.ang = acc6[0:3], acc6[3:6]
        self.acc0, self.acc1, self.acc2, self.acc01 = acc6[0], acc6[1], acc6[2], acc6[0:2]
        self.thrust_per_mass = np.empty(n)
        self.torque = np.empty((3, n))
        self.torque01, self.torque_z = self.torque[0:2], self.torque[2]
        # scratch
        self.iw5 = iw5 = np.empty((5, n))
        self.iw_cyc1, self.iw_cyc2 = iw5[1:4], iw5[2:5]
        self.w_cyc1, self.w_cyc2 = kin[7:10], kin[8:11]
        self.bv5 = bv5 = np.empty((5, n))
        self.bv3, self.bv_cyc1, self.bv_cyc2 = bv5[0:3], bv5[1:4], bv5[2:5]
        self.nq4 = nq4 = np.empty((4, n))
        self.nw, self.nv = nq4[0], nq4[1:4]
        self.t6 = t6 = np.empty((6, n))
        self.t3, self.t4 = t6[0:3], t6[0:4]
        self.t6_0, self.t6_1, self.t6_2 = t6[0::3], t6[1::3], t6[2::3]  # (v_i^2, w_i^2) pairs
        self.t3_0, self.t3_1, self.t3_2, self.t3_3 = t6[0], t6[1], t6[2], t6[3]
        self.t6_2x3 = t6.reshape(2, 3, n)
        self.t2 = t2 = np.empty((2, n))
        self.t2_0, self.t2_1 = t2[0], t2[1]
        self.s2 = np.empty((2, n))
        self.s2_3d = self.s2[:, None, :]
        self.s = np.empty(n)
        self.ha = np.empty(n)
        self.bw = np.empty(n)
        self.small = np.empty(n, dtype=bool)
        self.below = np.empty(n, dtype=bool)
        self.constants_key: tuple[QuadrotorParams, float, float] | None = None
        for view, base in ((self.vw2, kin), (self.t6_2x3, t6), (self.s2_3d, self.s2)):
            assert np.shares_memory(view, base), "workspace views must not be copies"

    def load(self, state: SimState, wrench: MotorWrench, params: QuadrotorParams, with_prev: bool) -> None:
        """Copy the state (``quat_prev`` only ``with_prev``: nothing else reads it) and the wrench in; set the
        parameter-dependent constants."""
        self.pos[:] = state.pos.T
        self.vel[:] = state.vel.T
        self.w3[:] = state.ang_vel.T
        self.w_dup[:] = self.w_src
        self.qv3[:] = state.quat[:, :3].T
        self.qw[:] = state.quat[:, 3]
        self.q_dup[:] = self.q_src
        if with_prev:
            self.pv3[:] = state.quat_prev[:, :3].T
            self.pw[:] = state.quat_prev[:, 3]
            self.p_dup[:] = self.p_src
        np.divide(wrench.thrust, params.mass, out=self.thrust_per_mass)
        self.torque[:] = wrench.torque.T
        key = self.constants_key
        if key is None or key[0] is not params or key[1] != DAMPING_LINEAR or key[2] != DAMPING_ANGULAR:
            inertia = params.inertia
            self.inertia3 = inertia[:, None].copy()
            self.inertia5 = inertia[[0, 1, 2, 0, 1], None].copy()
            self.damping_k = np.array([[DAMPING_LINEAR], [DAMPING_ANGULAR]])
            self.constants_key = (params, DAMPING_LINEAR, DAMPING_ANGULAR)

    def store(self, state: SimState) -> None:
        """Copy the result back into ``state`` (in place)."""
        state.pos[:] = self.pos.T
        state.vel[:] = self.vel.T
        state.ang_vel[:] = self.w3.T
        state.quat[:, :3] = self.qv3.T
        state.quat[:, 3] = self.qw
        state.quat_prev[:, :3] = self.pv3.T
        state.quat_prev[:, 3] = self.pw

    def step(self, dt: float, params: QuadrotorParams, damping: bool, ground: bool, contact: np.ndarray,
             reference_force_timing: bool, last: bool) -> None:
        """One physics step of the loaded drones (the formulas in the comment above); ``last``: the last step
        before :meth:`store` (q_prev, which only the reference's force timing reads, is then kept either way)."""
        mul, add, sub, div = np.multiply, np.add, np.subtract, np.divide
        acc6, t2, t3, s = self.acc6, self.t2, self.t3, self.s
        # a = R e_z thrust / m - g e_z, R = R(q), or R(q_prev) with the reference's force timing
        axy, az, aw = (self.pxy, self.pz, self.pw) if reference_force_timing else (self.qxy, self.qz, self.qw)
        mul(axy, az, out=self.acc01)  # (x z, y z)
        mul(axy, aw, out=t2)  # (x w, y w)
        self.acc0 += self.t2_1  # x z + w y
        self.acc1 -= self.t2_0  # y z - w x
        self.acc01 *= 2.0
        mul(axy, axy, out=t2)  # (x x, y y)
        add(self.t2_0, self.t2_1, out=self.acc2)
        self.acc2 *= 2.0
        sub(1.0, self.acc2, out=self.acc2)
        self.acc *= self.thrust_per_mass
        self.acc2 -= params.gravity
        torque = self._reference_torque() if reference_force_timing else self.torque
        # alpha = (tau - w x (J w)) / J
        mul(self.w5, self.inertia5, out=self.iw5)
        mul(self.w_cyc1, self.iw_cyc2, out=t3)
        mul(self.w_cyc2, self.iw_cyc1, out=self.ang)
        sub(t3, self.ang, out=t3)
        sub(torque, t3, out=self.ang)
        self.ang /= self.inertia3
        if damping:  # (a, alpha) -= (k + k |(v, w)|) (v, w), both in one go
            mul(self.vw, self.vw, out=self.t6)
            s2 = self.s2
            add(self.t6_0, self.t6_1, out=s2)
            s2 += self.t6_2
            np.sqrt(s2, out=s2)
            s2 *= self.damping_k
            s2 += self.damping_k
            mul(self.vw2, self.s2_3d, out=self.t6_2x3)
            acc6 -= self.t6
        # semi-implicit Euler
        acc6 *= dt
        self.vw += acc6
        self.w_dup[:] = self.w_src
        mul(self.vel, dt, out=t3)
        self.pos += t3
        # q <- normalise(q * dq)
        mul(self.w3, self.w3, out=t3)
        add(self.t3_0, self.t3_1, out=s)
        s += self.t3_2
        speed = np.sqrt(s, out=s)
        half = 0.5 * dt
        ha = mul(speed, half, out=self.ha)
        bw = np.cos(ha, out=self.bw)
        np.sin(ha, out=ha)
        small = np.less(speed, 1e-3, out=self.small)
        if small.any():
            scale = np.where(small, half - (dt**3 / 48.0) * speed * speed, ha / np.where(small, 1.0, speed))
        else:
            scale = div(ha, speed, out=ha)
        mul(self.w5, scale, out=self.bv5)
        qw, nv, nw = self.qw, self.nv, self.nw
        mul(self.bv3, qw, out=nv)  # a_w b_v
        mul(self.qv3, bw, out=t3)
        nv += t3  # + b_w a_v
        mul(self.qv_cyc1, self.bv_cyc2, out=t3)
        nv += t3  # + (a_y b_z, a_z b_x, a_x b_y)
        mul(self.qv_cyc2, self.bv_cyc1, out=t3)
        nv -= t3  # - (a_z b_y, a_x b_z, a_y b_x)
        mul(qw, bw, out=nw)
        mul(self.qv3, self.bv3, out=t3)
        nw -= self.t3_0
        nw -= self.t3_1
        nw -= self.t3_2
        t4 = self.t4
        mul(self.nq4, self.nq4, out=t4)  # rows w^2, x^2, y^2, z^2
        add(self.t3_1, self.t3_2, out=s)
        s += self.t3_3
        s += self.t3_0  # ((x^2 + y^2) + z^2) + w^2
        np.sqrt(s, out=s)
        if reference_force_timing or last:
            self.p6[:] = self.q6  # the pose this step started from: the next step's q_prev
        div(self.nq4, s, out=self.q4)
        self.q_dup[:] = self.q_src
        if ground:
            floor = 0.5 * params.collision_height
            below = np.less(self.pos[2], floor, out=self.below)
            if below.any():
                self.pos[2, below] = floor
                vz = self.vz
                vz[below] = np.maximum(vz[below], 0.0)
                contact |= below

    def _reference_torque(self) -> np.ndarray:
        """(3, N) body torque of the motor forces rotated by R(q)^T R(q_prev) (module docstring)."""
        mul, t2, t3 = np.multiply, self.t2, self.t3
        # r = conj(q) * q_prev: r_v = q_w p_v - p_w q_v - q_v x p_v, r_w = q_w p_w + q_v . p_v
        rv = self.rv3
        mul(self.pv3, self.qw, out=rv)
        mul(self.qv3, self.pw, out=t3)
        rv -= t3
        mul(self.qv_cyc1, self.pv_cyc2, out=t3)
        rv -= t3
        mul(self.qv_cyc2, self.pv_cyc1, out=t3)
        rv += t3
        mul(self.qw, self.pw, out=self.rw)
        mul(self.qv3, self.pv3, out=t3)
        self.rw += self.t3_0
        self.rw += self.t3_1
        self.rw += self.t3_2
        # d = R(r) e_z = (2(x z + w y), 2(y z - w x), 1 - 2(x x + y y)) of r
        mul(self.rxy, self.rz, out=self.d01)
        mul(self.rxy, self.rw, out=t2)
        self.d0 += self.t2_1
        self.d1 -= self.t2_0
        self.d01 *= 2.0
        mul(self.rxy, self.rxy, out=t2)
        np.add(self.t2_0, self.t2_1, out=self.d2)
        self.d2 *= 2.0
        np.subtract(1.0, self.d2, out=self.d2)
        # (tau_x d_z + tau_z d_x, tau_y d_z + tau_z d_y, tau_z d_z - tau_x d_x - tau_y d_y)
        mul(self.torque01, self.d2, out=self.te01)
        mul(self.d01, self.torque_z, out=t2)
        self.te01 += t2
        mul(self.torque_z, self.d2, out=self.te2)
        mul(self.torque01, self.d01, out=t2)
        self.te2 -= self.t2_0
        self.te2 -= self.t2_1
        return self.torque_eff
