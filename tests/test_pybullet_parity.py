"""Parity of asgard's batched dynamics with PyBullet, the physics engine of gym-pybullet-drones' PYB mode.

PyBullet is driven the way the reference's PYB physics drives it (shared/reference/gym-pybullet-drones.md §2):
a DIRECT client, gravity -9.8, 240 Hz steps, Bullet's default multibody damping left on, the RPMs held for the 8
physics steps of a 30 Hz control step. The body is asgard's URDF (src/asgard/assets/cf2x.urdf), which has the
reference CF2X's links: the base link (mass, inertia, collision cylinder), four zero-mass propeller links whose
inertial origins are the propeller centres, and a zero-mass ``center_of_mass_link`` (link 4) at the origin;
it is loaded with URDF_USE_INERTIA_FROM_FILE. Two ways of applying the motor forces are checked:

* the reference's (``Bullet.step_reference``, as BaseAviary._physics): per propeller i a LINK_FRAME force
  (0, 0, kf rpm_i^2) at ``posObj`` (0, 0, 0) of link i, and the yaw torque km sum(spin_i rpm_i^2) about z on
  link 4 in LINK_FRAME. PyBullet rotates a LINK_FRAME force on a child link by the link's cached world transform,
  which Bullet refreshes at the start of each stepSimulation (and on load/reset), so the forces act in the frame
  the body had at the start of the previous step (``test_link_forces_use_the_frame_of_the_previous_step``).
  asgard with ``SimConfig.reference_force_timing`` reproduces it to round-off;
* on the base link (``Bullet.step``): the four forces at the propeller positions and the torque on link -1 in
  LINK_FRAME, which act in the current body frame: asgard's default model (``reference_force_timing`` off).

Frames: the URDF's inertial origin is the body origin, so PyBullet's LINK_FRAME for the base (its inertial
frame) is the body frame and ``posObj`` is the propeller position itself. ``test_external_wrench_frames`` pins
that convention down, so a PyBullet build that mixed the frames up would fail there with a clear message rather
than as a parity drift.

Measured (PyBullet 3.2.7, numpy 2.4): over the 5 seeds x 2 s of random RPMs below, the largest errors of either
pairing are about 3e-14 m in position, 3e-14 m/s in velocity, 3e-14 rad/s in angular velocity and 4e-13 deg in
attitude, i.e. round-off; the mismatched pairings differ by 0.1 m and more. Replaying the RPMs of a clean 40 s
waypoint flight, asgard with the reference's force timing and the reference stay within 5e-10 m; the RPMs of
asgard's default model make the reference's drone miss by 1e-3 m after 1 s and tumble within 10 s.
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
PROP_LINKS = ("prop0_link", "prop1_link", "prop2_link", "prop3_link")
"""The reference's propeller links, link indices 0..3 in this order (motors 0..3)."""
YAW_LINK = 4
"""The reference applies the yaw torque to link 4, ``center_of_mass_link``."""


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
        """One 240 Hz step with the motors at ``rpm`` (4,), every force and the yaw torque on the base link."""
        pb, cid = self.pb, self.cid
        rpm2 = rpm * rpm
        for i in range(4):
            force = [0.0, 0.0, PARAMS.kf * rpm2[i]]
            pb.applyExternalForce(self.body, -1, force, list(PARAMS.prop_positions[i]), pb.LINK_FRAME,
                                  physicsClientId=cid)
        yaw_torque = PARAMS.km * float(np.dot(PARAMS.prop_spin, rpm2))
        pb.applyExternalTorque(self.body, -1, [0.0, 0.0, yaw_torque], pb.LINK_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)

    def step_reference(self, rpm: np.ndarray) -> None:
        """One 240 Hz step as gym-pybullet-drones' PYB physics: propeller i's force at the origin of its link i,
        the yaw torque on link 4, both in LINK_FRAME."""
        pb, cid = self.pb, self.cid
        rpm2 = rpm * rpm
        for i in range(4):
            pb.applyExternalForce(self.body, i, [0.0, 0.0, PARAMS.kf * rpm2[i]], [0.0, 0.0, 0.0], pb.LINK_FRAME,
                                  physicsClientId=cid)
        yaw_torque = PARAMS.km * float(np.dot(PARAMS.prop_spin, rpm2))
        pb.applyExternalTorque(self.body, YAW_LINK, [0.0, 0.0, yaw_torque], pb.LINK_FRAME, physicsClientId=cid)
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
    """The packaged URDF: QuadrotorParams' mass, inertia and collision cylinder on the base link, and the
    reference's zero-mass links: propeller i's inertial origin at ``prop_positions[i]``, link 4 at the origin,
    each on a fixed joint at the base origin."""
    root = ET.parse(urdf_path()).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    assert list(links) == ["base_link", *PROP_LINKS, "center_of_mass_link"]
    link = links["base_link"]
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
    origins = {name: list(pos) for name, pos in zip(PROP_LINKS, PARAMS.prop_positions, strict=True)}
    origins["center_of_mass_link"] = [0.0, 0.0, 0.0]
    for name, origin in origins.items():
        inertial = links[name].find("inertial")
        assert [float(v) for v in inertial.find("origin").get("xyz").split()] == origin, name
        assert float(inertial.find("mass").get("value")) == 0.0, name
        assert all(float(v) == 0.0 for v in inertial.find("inertia").attrib.values()), name
        assert links[name].find("collision") is None, f"{name} must not collide"
    joints = root.findall("joint")
    assert [(j.get("type"), j.find("parent").get("link"), j.find("child").get("link")) for j in joints] == [
        ("fixed", "base_link", name) for name in origins]
    assert all(j.find("origin") is None for j in joints), "the joints sit at the base origin"


def test_urdf_loads_as_specified(pb) -> None:
    """PyBullet reads the file's mass and inertia (URDF_USE_INERTIA_FROM_FILE), and its five fixed zero-mass links
    in the reference's order."""
    sim = Bullet(pb, (0.0, 0.0, 1.0))
    try:
        info = pb.getDynamicsInfo(sim.body, -1, physicsClientId=sim.cid)
        assert info[0] == pytest.approx(PARAMS.mass, rel=1e-12)
        np.testing.assert_allclose(info[2], PARAMS.inertia, rtol=1e-12)
        assert pb.getNumJoints(sim.body, physicsClientId=sim.cid) == 5
        for j, name in enumerate((*PROP_LINKS, "center_of_mass_link")):
            joint = pb.getJointInfo(sim.body, j, physicsClientId=sim.cid)
            assert joint[2] == pb.JOINT_FIXED and joint[12].decode() == name and joint[16] == -1
            assert pb.getDynamicsInfo(sim.body, j, physicsClientId=sim.cid)[0] == 0.0, f"{name} has mass"
        for i, pos in enumerate(PARAMS.prop_positions):  # a link's world position is its inertial origin
            np.testing.assert_allclose(pb.getLinkState(sim.body, i, physicsClientId=sim.cid)[0],
                                       np.add(pos, (0.0, 0.0, 1.0)), rtol=0, atol=1e-12)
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


# ---- how PyBullet applies a force to a child link -----------------------------------------------------------


def test_link_forces_use_the_frame_of_the_previous_step(pb) -> None:
    """A LINK_FRAME force on a propeller link acts along the link's axes as they were at the start of the previous
    stepSimulation (Bullet's cached link transform), a base-link force along the current ones; loading or placing
    the body refreshes the cache. No gravity, zero linear velocity: one step changes v by (world force) dt / m.
    """
    dt = 1.0 / PHYSICS_HZ
    f = np.array([0.0, 0.0, 1e-3])
    q_load = pb.getQuaternionFromEuler([0.3, -0.5, 1.1])

    def rot(q) -> np.ndarray:
        return np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)

    def kick(sim: Bullet, link: int) -> np.ndarray:
        """Velocity change of one step with ``f`` on ``link`` at its origin, from zero linear velocity."""
        _, _, v0, _ = sim.read()
        assert np.all(v0 == 0.0)
        pos = [0.0, 0.0, 0.0] if link >= 0 else list(PARAMS.prop_positions[0])
        pb.applyExternalForce(sim.body, link, f.tolist(), pos, pb.LINK_FRAME, physicsClientId=sim.cid)
        pb.stepSimulation(physicsClientId=sim.cid)
        return sim.read()[2]

    for link in (0, -1):
        sim = Bullet(pb, (0.0, 0.0, 3.0), q_load, gravity=0.0)
        try:
            # first step after loading: the cache is the loaded pose, which is also the current one
            np.testing.assert_allclose(kick(sim, link), rot(q_load) @ f / PARAMS.mass * dt, rtol=1e-9, atol=0)
            # spin, then one step without force: the body z axis turns by about 0.02 rad from q_start to q_now
            pb.resetBasePositionAndOrientation(sim.body, [0.0, 0.0, 3.0], q_load, physicsClientId=sim.cid)
            sim.set_velocity((0.0, 0.0, 0.0), (4.0, -5.0, 3.0))
            q_start = sim.read()[1]
            pb.stepSimulation(physicsClientId=sim.cid)
            q_now = sim.read()[1]
            late, current = rot(q_start) @ f, rot(q_now) @ f
            assert np.linalg.norm(late - current) > 0.01 * np.linalg.norm(f)
            expected = late if link >= 0 else current
            np.testing.assert_allclose(kick(sim, link), expected / PARAMS.mass * dt, rtol=1e-9, atol=0,
                                       err_msg=f"link {link}: not the frame of the "
                                               f"{'previous' if link >= 0 else 'current'} step")
            # placing the body refreshes the cache
            q_placed = pb.getQuaternionFromEuler([-0.7, 0.2, 0.4])
            pb.resetBasePositionAndOrientation(sim.body, [0.0, 0.0, 3.0], q_placed, physicsClientId=sim.cid)
            sim.set_velocity((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            np.testing.assert_allclose(kick(sim, link), rot(q_placed) @ f / PARAMS.mass * dt, rtol=1e-9, atol=0)
        finally:
            sim.close()


# ---- parity under random motor commands ----------------------------------------------------------------------


def _random_rpm_errors(pb, seed: int, reference_stepping: bool) -> dict[bool, dict[str, float]]:
    """2 s of random per-motor RPMs within hover +-5 % (new every control step) from a random tilt, PyBullet
    stepped the reference's way (``reference_stepping``) or on the base link; the largest errors of asgard with
    and without ``reference_force_timing`` (the keys), checked at every 240 Hz step.

    The drone tumbles (body rates reach several rad/s) and falls several metres, so it starts at z = 20 m to
    stay clear of asgard's ground plane (PyBullet has none here). ``Simulator.step_rpm`` must equal the
    substep-by-substep path at every control step.
    """
    rng = np.random.default_rng(seed)
    start = np.array([0.0, 0.0, 20.0])
    rpy = rng.uniform(-0.3, 0.3, size=3)
    configs = {timing: SimConfig(ctrl_hz=CTRL_HZ, physics_hz=PHYSICS_HZ, reference_force_timing=timing)
               for timing in (False, True)}
    ours = {t: Simulator(c).hover_state(start[None], rpy=rpy[None]) for t, c in configs.items()}  # by substep
    stepped = {t: s.copy() for t, s in ours.items()}  # advanced by Simulator.step_rpm
    bullet = Bullet(pb, start, pb.getQuaternionFromEuler(rpy.tolist()))
    step = bullet.step_reference if reference_stepping else bullet.step
    worst = {t: {"pos": 0.0, "att": 0.0, "vel": 0.0, "ang": 0.0} for t in configs}
    try:
        for _ in range(2 * CTRL_HZ):
            rpm = PARAMS.hover_rpm * (1.0 + 0.05 * rng.uniform(-1.0, 1.0, size=4))
            wrench = motor_wrench(rpm[None], PARAMS)
            for _ in range(SUBSTEPS):
                step(rpm)
                pos, quat, vel, ang = bullet.read()
                for t, c in configs.items():
                    s, w = ours[t], worst[t]
                    substep(s, wrench, PARAMS, c.physics_dt, damping=c.damping, ground=c.ground,
                            reference_force_timing=t)
                    w["pos"] = max(w["pos"], float(np.linalg.norm(pos - s.pos[0])))
                    w["att"] = max(w["att"], attitude_error_deg(quat, s.quat[0]))
                    w["vel"] = max(w["vel"], float(np.linalg.norm(vel - s.vel[0])))
                    w["ang"] = max(w["ang"], float(np.linalg.norm(ang - s.ang_vel_world()[0])))
            for t, c in configs.items():
                Simulator(c).step_rpm(stepped[t], rpm[None])
                for name in ("pos", "quat", "vel", "ang_vel", "quat_prev"):
                    np.testing.assert_array_equal(getattr(stepped[t], name), getattr(ours[t], name))
        for s in ours.values():
            assert not s.contact.any() and s.pos[0, 2] > 1.0, "the drone must stay clear of the ground"
            assert np.linalg.norm(s.ang_vel[0]) > 1.0, "the run should exercise rotation"
    finally:
        bullet.close()
    return worst


def _assert_round_off(worst: dict[str, float]) -> None:
    assert worst["pos"] < 1e-9 and worst["vel"] < 1e-9 and worst["ang"] < 1e-9, worst
    assert worst["att"] < 1e-7, worst


@pytest.mark.parametrize("seed", range(5))
def test_random_rpm_parity_forces_on_the_base_link(pb, seed: int) -> None:
    """Forces on the base link: asgard's default model agrees to round-off, the reference's timing does not."""
    worst = _random_rpm_errors(pb, seed, reference_stepping=False)
    print(f"seed {seed}: worst errors, base-link forces: {worst}")
    _assert_round_off(worst[False])
    assert worst[True]["pos"] > 1e-3, worst[True]


@pytest.mark.parametrize("seed", range(5))
def test_random_rpm_parity_reference_force_application(pb, seed: int) -> None:
    """Forces on the propeller links as the reference applies them: asgard with ``reference_force_timing``
    agrees to round-off, its default model does not."""
    worst = _random_rpm_errors(pb, seed, reference_stepping=True)
    print(f"seed {seed}: worst errors, reference force application: {worst}")
    _assert_round_off(worst[True])
    assert worst[False]["pos"] > 1e-3, worst[False]


# ---- a clean waypoint flight ---------------------------------------------------------------------------------

WAYPOINTS = np.array([[4.0, 0.0, 1.0], [4.0, 4.0, 2.0], [0.0, 4.0, 1.5], [0.0, 0.0, 1.0]])
"""A clean flight: legs of 4 m with two turns and climbs, flown by the scripted controller's rule."""


def _fly(config: SimConfig, seconds: float) -> tuple[np.ndarray, np.ndarray, int]:
    """asgard flying :data:`WAYPOINTS` from (0, 0, 1) at hover: the scripted controller's velocity action
    (unit direction to the waypoint, gain min(1, 2 distance)), the next waypoint within 0.2 m. Returns the RPMs
    (steps, 4) and the position and velocity (steps, 6) after every control step, and the waypoints reached."""
    sim = Simulator(config)
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0]]))
    target, rpms, traj = 0, [], []
    for _ in range(round(seconds * config.ctrl_hz)):
        rel = WAYPOINTS[target] - state.pos[0]
        dist = float(np.linalg.norm(rel))
        if dist < 0.2 and target < len(WAYPOINTS) - 1:
            target += 1
        sim.step(state, np.append(rel / max(dist, 1e-9), min(1.0, 2.0 * dist))[None])
        rpms.append(state.rpm[0].copy())
        traj.append(np.concatenate([state.pos[0], state.vel[0]]))
    return np.array(rpms), np.array(traj), target


def _replay_reference(pb, rpms: np.ndarray) -> np.ndarray:
    """The reference's drone under the same RPM sequence: position and velocity after every control step."""
    bullet = Bullet(pb, (0.0, 0.0, 1.0))
    out = []
    try:
        for rpm in rpms:
            for _ in range(SUBSTEPS):
                bullet.step_reference(rpm)
            pos, _, vel, _ = bullet.read()
            out.append(np.concatenate([pos, vel]))
    finally:
        bullet.close()
    return np.array(out)


@pytest.mark.parametrize("seconds", [8.0, pytest.param(40.0, marks=pytest.mark.slow)])
def test_clean_flight_parity(pb, seconds: float) -> None:
    """asgard's closed-loop flight (velocity action -> DSL PID -> RPMs) with the reference's force timing, its
    RPMs replayed in PyBullet the reference's way: the two trajectories agree at every control step (measured
    4e-10 m after 40 s). The RPMs of asgard's default model, replayed the same way, leave its trajectory by more
    than 1 mm within the flight (measured 1.1e-3 m after 1 s; the replayed drone then tumbles).

    RPMs are replayed rather than each side closing its own loop because this closed loop is chaotic: in asgard
    alone, moving the start by 1e-12 m moves the trajectory by about 0.1 m within 5 s, so two closed loops would
    differ by that much whatever the physics.
    """
    rpms, ours, reached = _fly(SimConfig(reference_force_timing=True), seconds)
    assert reached >= (2 if seconds >= 40.0 else 0) and np.linalg.norm(ours[-1, :3] - [0.0, 0.0, 1.0]) > 1.5
    ref = _replay_reference(pb, rpms)
    err = np.abs(ref - ours).max(axis=0)
    print(f"{seconds} s clean flight: largest position error {err[:3].max():.2e} m, velocity {err[3:].max():.2e} m/s")
    assert err.max() < 1e-7, err
    rpms_plain, plain, _ = _fly(SimConfig(), seconds)
    drift = np.linalg.norm(_replay_reference(pb, rpms_plain)[:, :3] - plain[:, :3], axis=1)
    assert drift.max() > 1e-3, drift.max()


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
