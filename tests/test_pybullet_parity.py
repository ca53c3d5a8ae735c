"""Parity of asgard's batched dynamics with PyBullet, the physics engine of gym-pybullet-drones' PYB mode.

PyBullet is driven the way the reference's PYB physics drives it (shared/reference/gym-pybullet-drones.md §2):
a DIRECT client, gravity -9.8, 240 Hz steps, Bullet's default multibody damping left on, and per 240 Hz step
four propeller forces kf rpm_i^2 along body z at the propeller positions plus the yaw torque
km sum(spin_i rpm_i^2) about body z, the RPMs held for the 8 physics steps of a 30 Hz control step. The body
is asgard's own URDF (src/asgard/assets/cf2x.urdf), loaded with URDF_USE_INERTIA_FROM_FILE.

Frames: the URDF's inertial origin is the body origin, so PyBullet's LINK_FRAME for the base (its inertial
frame) is the body frame and ``posObj`` is the propeller position itself. LINK_FRAME forces and torques on
a multibody base are applied in the body frame in PyBullet 3.2.7; ``test_external_wrench_frames`` pins that
convention down, so a PyBullet build that mixed the frames up would fail there with a clear message rather
than as a parity drift.

Measured (PyBullet 3.2.7, numpy 2.4): over the 5 seeds x 2 s below, the largest errors are 2.2e-14 m in
position, 2.6e-14 m/s in velocity, 2.4e-14 rad/s in angular velocity and 4e-13 deg in attitude, i.e. round-off.
(With the damping coefficient as the double 0.04 instead of PyBullet's single-precision 0.04f they were
7e-8 m, 1.4e-7 m/s and 1.5e-6 deg; see asgard.sim.dynamics.DAMPING_LINEAR.)
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from importlib import resources

import numpy as np
import pytest

from asgard.sim import QuadrotorParams, SimConfig, SimState, Simulator
from asgard.sim.dynamics import motor_wrench, substep

PARAMS = QuadrotorParams()
PHYSICS_HZ = 240
CTRL_HZ = 30
SUBSTEPS = PHYSICS_HZ // CTRL_HZ


def urdf_path() -> str:
    """Path of the packaged URDF (installed as package data)."""
    path = resources.files("asgard") / "assets" / "cf2x.urdf"
    assert path.is_file(), f"missing package data {path}"
    return str(path)


@pytest.fixture(scope="module")
def pb():
    """The pybullet module (the tests that need it are skipped when it is not installed)."""
    return pytest.importorskip("pybullet")


class Bullet:
    """One CF2X in a DIRECT PyBullet client, stepped like gym-pybullet-drones' PYB physics (no ground plane)."""

    def __init__(self, pb, pos, quat=(0.0, 0.0, 0.0, 1.0), gravity: float = PARAMS.gravity) -> None:
        self.pb = pb
        self.cid = pb.connect(pb.DIRECT)
        pb.setGravity(0.0, 0.0, -gravity, physicsClientId=self.cid)
        pb.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=self.cid)
        self.body = pb.loadURDF(
            urdf_path(), list(pos), list(quat), flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.cid
        )

    def close(self) -> None:
        self.pb.disconnect(physicsClientId=self.cid)

    def set_velocity(self, vel, ang_vel_world) -> None:
        self.pb.resetBaseVelocity(self.body, list(vel), list(ang_vel_world), physicsClientId=self.cid)

    def step(self, rpm: np.ndarray) -> None:
        """One 240 Hz step with the motors at ``rpm`` (4,)."""
        pb, cid = self.pb, self.cid
        rpm2 = rpm * rpm
        for i in range(4):
            force = [0.0, 0.0, PARAMS.kf * rpm2[i]]
            pb.applyExternalForce(self.body, -1, force, list(PARAMS.prop_positions[i]), pb.LINK_FRAME,
                                  physicsClientId=cid)
        yaw_torque = PARAMS.km * float(np.dot(PARAMS.prop_spin, rpm2))
        pb.applyExternalTorque(self.body, -1, [0.0, 0.0, yaw_torque], pb.LINK_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)

    def read(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position, quaternion (x, y, z, w), linear velocity, world-frame angular velocity."""
        pos, quat = self.pb.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        vel, ang = self.pb.getBaseVelocity(self.body, physicsClientId=self.cid)
        return np.array(pos), np.array(quat), np.array(vel), np.array(ang)


def attitude_error_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle of the rotation taking unit quaternion q1 to q2 (both (x, y, z, w)), degrees."""
    x1, y1, z1, w1 = q1
    x2, y2, z2, w2 = q2
    # q1^-1 * q2, computed without acos so that tiny angles are resolved
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    v = np.array([
        w1 * x2 - x1 * w2 - y1 * z2 + z1 * y2,
        w1 * y2 - y1 * w2 - z1 * x2 + x1 * z2,
        w1 * z2 - z1 * w2 - x1 * y2 + y1 * x2,
    ])
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(v)), abs(w)))


# ---- the URDF ------------------------------------------------------------------------------------------------


def test_urdf_matches_params() -> None:
    """The packaged URDF's mass, inertia and collision cylinder are QuadrotorParams' defaults."""
    root = ET.parse(urdf_path()).getroot()
    links = root.findall("link")
    assert len(links) == 1, "the model is one rigid base link"
    link = links[0]
    inertial = link.find("inertial")
    assert float(inertial.find("mass").get("value")) == PARAMS.mass
    assert [float(v) for v in inertial.find("origin").get("xyz").split()] == [0.0, 0.0, 0.0]
    inertia = inertial.find("inertia")
    assert float(inertia.get("ixx")) == PARAMS.ixx
    assert float(inertia.get("iyy")) == PARAMS.iyy
    assert float(inertia.get("izz")) == PARAMS.izz
    for off in ("ixy", "ixz", "iyz"):
        assert float(inertia.get(off)) == 0.0
    collisions = link.findall("collision")
    assert len(collisions) == 1
    assert [float(v) for v in collisions[0].find("origin").get("xyz").split()] == [0.0, 0.0, 0.0]
    cylinder = collisions[0].find("geometry/cylinder")
    assert float(cylinder.get("radius")) == PARAMS.collision_radius
    assert float(cylinder.get("length")) == PARAMS.collision_height


def test_urdf_loads_as_specified(pb) -> None:
    """PyBullet reads the file's mass and inertia (URDF_USE_INERTIA_FROM_FILE) and no other links."""
    sim = Bullet(pb, (0.0, 0.0, 1.0))
    try:
        info = pb.getDynamicsInfo(sim.body, -1, physicsClientId=sim.cid)
        assert info[0] == pytest.approx(PARAMS.mass, rel=1e-12)
        np.testing.assert_allclose(info[2], PARAMS.inertia, rtol=1e-12)
        assert pb.getNumJoints(sim.body, physicsClientId=sim.cid) == 0
    finally:
        sim.close()


def test_external_wrench_frames(pb) -> None:
    """LINK_FRAME force (at an offset) and torque on the base act in the body frame, WORLD_FRAME in the world.

    One step from rest without gravity or damping effects (zero initial velocity): the angular velocity
    change is R J^-1 tau_body dt.
    """
    quat = pb.getQuaternionFromEuler([0.3, -0.5, 1.1])
    R = np.array(pb.getMatrixFromQuaternion(quat)).reshape(3, 3)
    J = np.diag(PARAMS.inertia)
    dt = 1.0 / PHYSICS_HZ
    sim = Bullet(pb, (0.0, 0.0, 3.0), quat, gravity=0.0)
    try:
        tau = np.array([1e-6, 2e-6, -3e-6])
        for frame, tau_body in ((pb.LINK_FRAME, tau), (pb.WORLD_FRAME, R.T @ tau)):
            pb.resetBasePositionAndOrientation(sim.body, [0.0, 0.0, 3.0], quat, physicsClientId=sim.cid)
            sim.set_velocity((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            pb.applyExternalTorque(sim.body, -1, tau.tolist(), frame, physicsClientId=sim.cid)
            pb.stepSimulation(physicsClientId=sim.cid)
            np.testing.assert_allclose(sim.read()[3], R @ np.linalg.solve(J, tau_body) * dt, rtol=1e-9, atol=0,
                                       err_msg=f"applyExternalTorque frame {frame} is not the documented frame")
        # a body-z force at a propeller position: torque r x f in the body frame
        pb.resetBasePositionAndOrientation(sim.body, [0.0, 0.0, 3.0], quat, physicsClientId=sim.cid)
        sim.set_velocity((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        r, f = np.array(PARAMS.prop_positions[0]), np.array([0.0, 0.0, 1e-3])
        pb.applyExternalForce(sim.body, -1, f.tolist(), r.tolist(), pb.LINK_FRAME, physicsClientId=sim.cid)
        pb.stepSimulation(physicsClientId=sim.cid)
        _, _, vel, ang = sim.read()
        np.testing.assert_allclose(vel, R @ f / PARAMS.mass * dt, rtol=1e-9, atol=0)
        np.testing.assert_allclose(ang, R @ np.linalg.solve(J, np.cross(r, f)) * dt, rtol=1e-9, atol=0)
    finally:
        sim.close()


# ---- parity under random motor commands ----------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_random_rpm_parity(pb, seed: int) -> None:
    """2 s of random per-motor RPMs within hover +-5 % (new every control step): PyBullet and asgard agree.

    The drone tumbles (body rates reach several rad/s) and falls several metres, so it starts at z = 20 m to
    stay clear of asgard's ground plane (PyBullet has none here). Checked at every 240 Hz step: position
    within 1 cm, attitude within 1 degree, linear velocity within 1 cm/s, angular velocity within 0.01 rad/s;
    and ``Simulator.step_rpm`` equals the substep-by-substep path at every control step.
    """
    rng = np.random.default_rng(seed)
    start = np.array([0.0, 0.0, 20.0])
    config = SimConfig(ctrl_hz=CTRL_HZ, physics_hz=PHYSICS_HZ)
    simulator = Simulator(config)
    ours = simulator.hover_state(start[None])  # advanced substep by substep
    stepped = ours.copy()  # advanced by Simulator.step_rpm
    bullet = Bullet(pb, start)
    worst = {"pos": 0.0, "att": 0.0, "vel": 0.0, "ang": 0.0}
    try:
        for _ in range(2 * CTRL_HZ):
            rpm = PARAMS.hover_rpm * (1.0 + 0.05 * rng.uniform(-1.0, 1.0, size=4))
            wrench = motor_wrench(rpm[None], PARAMS)
            for _ in range(SUBSTEPS):
                bullet.step(rpm)
                substep(ours, wrench, PARAMS, config.physics_dt, damping=config.damping, ground=config.ground)
                pos, quat, vel, ang = bullet.read()
                worst["pos"] = max(worst["pos"], float(np.linalg.norm(pos - ours.pos[0])))
                worst["att"] = max(worst["att"], attitude_error_deg(quat, ours.quat[0]))
                worst["vel"] = max(worst["vel"], float(np.linalg.norm(vel - ours.vel[0])))
                worst["ang"] = max(worst["ang"], float(np.linalg.norm(ang - ours.ang_vel_world()[0])))
            simulator.step_rpm(stepped, rpm[None])
            for name in ("pos", "quat", "vel", "ang_vel"):
                np.testing.assert_array_equal(getattr(stepped, name), getattr(ours, name))
        assert not ours.contact.any() and ours.pos[0, 2] > 1.0, "the drone must stay clear of the ground"
        assert np.linalg.norm(ours.ang_vel[0]) > 1.0, "the run should exercise rotation"
    finally:
        bullet.close()
    print(f"seed {seed}: worst errors {worst}")
    assert worst["pos"] < 0.01, worst
    assert worst["att"] < 1.0, worst
    assert worst["vel"] < 0.01, worst
    assert worst["ang"] < 0.01, worst


# ---- Bullet's default damping (the reference's measured facts) -----------------------------------------------


def _damped(initial_vel: tuple[float, float, float], initial_rate: tuple[float, float, float]) -> SimState:
    """State after 1 s at hover RPM (30 control steps), level start at z = 5 m."""
    simulator = Simulator()
    state = simulator.hover_state(np.array([[0.0, 0.0, 5.0]]), vel=np.array([initial_vel]),
                                  ang_vel=np.array([initial_rate]))
    hover = np.full((1, 4), PARAMS.hover_rpm)
    for _ in range(simulator.config.ctrl_hz):
        simulator.step_rpm(state, hover)
    return state


def test_linear_damping_matches_reference() -> None:
    """1 m/s lateral velocity, thrust cancelling gravity: 0.92452 m/s after 1 s (reference, PYB mode)."""
    state = _damped((1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert state.vel[0, 0] == pytest.approx(0.92452, abs=1e-3)
    assert abs(state.vel[0, 1]) < 1e-12 and abs(state.vel[0, 2]) < 1e-6


def test_angular_damping_matches_reference() -> None:
    """5 rad/s yaw spin, hover RPM (zero yaw torque): about 4.0158 rad/s after 1 s (reference, PYB mode)."""
    state = _damped((0.0, 0.0, 0.0), (0.0, 0.0, 5.0))
    assert state.ang_vel[0, 2] == pytest.approx(4.0158, abs=1e-2)
    np.testing.assert_allclose(state.ang_vel[0, :2], 0.0, atol=1e-12)


def test_damping_matches_pybullet(pb) -> None:
    """The same two decays in PyBullet itself agree with asgard's to round-off."""
    for vel, rate in (((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.0, 0.0, 0.0), (0.0, 0.0, 5.0))):
        bullet = Bullet(pb, (0.0, 0.0, 5.0))
        try:
            bullet.set_velocity(vel, rate)  # level start: body and world frames coincide
            for _ in range(PHYSICS_HZ):
                bullet.step(np.full(4, PARAMS.hover_rpm))
            _, _, v, w = bullet.read()
        finally:
            bullet.close()
        state = _damped(vel, rate)
        np.testing.assert_allclose(v, state.vel[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(w, state.ang_vel_world()[0], rtol=0, atol=1e-9)
