"""Physics and API checks of the batched CF2X simulator (issue: foundation and simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asgard.errors import ConfigError
from asgard.sim import QuadrotorParams, SimConfig, SimState, Simulator
from asgard.utils.config import from_plain

CTRL_HZ = 30


def fly(sim: Simulator, state: SimState, action: np.ndarray, seconds: float) -> list[SimState]:
    """Step a constant action for ``seconds``; return the state after every control step."""
    out = []
    for _ in range(round(seconds * sim.config.ctrl_hz)):
        sim.step(state, action)
        out.append(state.copy())
    return out


def test_derived_constants_match_reference_values():
    p = QuadrotorParams()
    # values measured from the running reference env (shared/reference, section 1)
    assert p.hover_rpm == pytest.approx(14468.43, abs=0.01), "hover RPM"
    assert p.max_rpm == pytest.approx(21702.64, abs=0.01), "max RPM (1.5 x hover)"
    assert p.max_thrust == pytest.approx(0.59535, rel=1e-5), "max thrust"
    assert p.speed_limit == pytest.approx(0.25, rel=1e-12), "velocity-action speed limit, m/s"


def test_pid_at_rest_commands_hover_rpm():
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0]]))
    sim.step(state, np.zeros((1, 4)))
    assert np.allclose(state.rpm, 14468.43, atol=0.01), f"hover PID output {state.rpm}"


def test_zero_action_holds_position_for_10s():
    sim = Simulator()
    start = np.array([[0.3, -0.2, 1.0]])
    state = sim.hover_state(start)
    traj = fly(sim, state, np.zeros((1, 4)), 10.0)
    err = max(np.linalg.norm(s.pos - start) for s in traj)
    assert err < 0.01, f"zero action drifted {err:.4f} m in 10 s (allowed 1 cm)"


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_full_command_reaches_speed_limit(axis):
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0]]))
    action = np.zeros((1, 4))
    action[0, axis] = 1.0
    action[0, 3] = 1.0
    traj = fly(sim, state, action, 1.5)
    speeds = np.array([s.vel[0, axis] for s in traj])
    reached = np.flatnonzero(np.abs(speeds - 0.25) <= 0.15 * 0.25)
    assert reached.size > 0, f"axis {axis}: never within 15 % of 0.25 m/s in 1.5 s (max {speeds.max():.3f})"
    if axis < 2:
        dz = max(abs(s.pos[0, 2] - 1.0) for s in traj)
        assert dz < 0.05, f"axis {axis}: altitude moved {dz:.3f} m (allowed 5 cm)"


def test_motors_off_free_fall_is_g():
    cfg = SimConfig(damping=False)
    sim = Simulator(cfg)
    state = SimState.create(np.array([[0.0, 0.0, 5.0]]))
    v0 = state.vel[0, 2]
    sim.step_rpm(state, np.zeros((1, 4)))
    acc = (state.vel[0, 2] - v0) / cfg.ctrl_dt
    assert acc == pytest.approx(-9.8, rel=1e-3), f"vertical acceleration {acc} with motors off"
    # with PyBullet damping on, the first physics step from rest still sees exactly -g (damping ~ v = 0)
    sim = Simulator(SimConfig(ctrl_hz=240, physics_hz=240))
    state = SimState.create(np.array([[0.0, 0.0, 5.0]]))
    sim.step_rpm(state, np.zeros((1, 4)))
    acc = state.vel[0, 2] * 240
    assert acc == pytest.approx(-9.8, rel=1e-3), f"first-step acceleration {acc} with damping on"


def test_yaw_torque_sign():
    """Motors 1 and 3 spin so that their reaction torque is +z: speeding them up yaws the drone CCW (+yaw)."""
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 2.0]]))
    h = sim.config.params.hover_rpm
    rpm = np.array([[h, 1.02 * h, h, 1.02 * h], [1.02 * h, h, 1.02 * h, h]])
    for _ in range(3):
        sim.step_rpm(state, rpm)
    assert state.ang_vel[0, 2] > 0.0, "raising motors 1 and 3 must give a positive yaw rate"
    assert state.ang_vel[1, 2] < 0.0, "raising motors 0 and 2 must give a negative yaw rate"
    assert np.all(np.abs(state.ang_vel[:, :2]) < 1e-9), "a balanced yaw input must not roll or pitch"


# CF2X layout, x forward, y left, z up: motor 0 front-right, 1 back-right, 2 back-left, 3 front-left.
# A motor on the right (y < 0) lifts the right side: roll rate < 0 (roll is positive right-side-down).
# A motor at the front (x > 0) lifts the nose: pitch rate < 0 (pitch is positive nose-down).
LAYOUT_SIGNS = {0: (-1, -1), 1: (-1, +1), 2: (+1, +1), 3: (+1, -1)}


@pytest.mark.parametrize("motor", [0, 1, 2, 3])
def test_motor_order(motor):
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 2.0]]))
    rpm = np.full((1, 4), sim.config.params.hover_rpm)
    rpm[0, motor] *= 1.01
    for _ in range(2):
        sim.step_rpm(state, rpm)
    roll_sign, pitch_sign = LAYOUT_SIGNS[motor]
    rpy = state.rpy()[0]
    assert np.sign(state.ang_vel[0, 0]) == roll_sign, f"motor {motor}: roll rate {state.ang_vel[0, 0]}"
    assert np.sign(state.ang_vel[0, 1]) == pitch_sign, f"motor {motor}: pitch rate {state.ang_vel[0, 1]}"
    assert np.sign(rpy[0]) == roll_sign and np.sign(rpy[1]) == pitch_sign, f"motor {motor}: attitude {rpy}"


@pytest.mark.parametrize("reference_force_timing", [False, True])
def test_drone_alone_equals_drone_in_batch(reference_force_timing: bool):
    sim = Simulator(SimConfig(reference_force_timing=reference_force_timing))
    rng = np.random.default_rng(0)
    n = 256
    pos = rng.uniform(-1, 1, (n, 3)) + [0, 0, 2]
    big = sim.hover_state(pos)
    k = 137
    alone = sim.hover_state(pos[k : k + 1])
    for _ in range(90):
        action = rng.uniform(-1, 1, (n, 4))
        sim.step(big, action)
        sim.step(alone, action[k : k + 1])
    for name in ("pos", "quat", "vel", "ang_vel", "rpm", "quat_prev"):
        a, b = getattr(alone, name)[0], getattr(big, name)[k]
        assert np.array_equal(a, b), f"{name} differs between alone and batched: {a} vs {b}"


def test_masked_reset_changes_only_masked_drones():
    sim = Simulator()
    rng = np.random.default_rng(1)
    state = sim.hover_state(rng.uniform(0, 1, (8, 3)) + [0, 0, 1])
    for _ in range(10):
        sim.step(state, rng.uniform(-1, 1, (8, 4)))
    before = state.copy()
    mask = np.array([True, False, False, True, False, True, False, False])
    fresh = sim.hover_state(np.zeros((3, 3)) + [0, 0, 1])
    state.reset(mask, fresh)
    for name in ("pos", "quat", "vel", "ang_vel", "rpm", "pid_int_rot", "pid_last_rpy", "quat_prev"):
        a, b = getattr(state, name), getattr(before, name)
        assert np.array_equal(a[~mask], b[~mask]), f"{name}: unmasked drones changed"
        assert np.array_equal(a[mask], getattr(fresh, name)), f"{name}: masked drones not reset"


def test_copy_is_independent():
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0]]))
    twin = state.copy()
    sim.step(twin, np.array([[1.0, 0.0, 0.0, 1.0]]))
    assert np.array_equal(state.pos, [[0.0, 0.0, 1.0]]), "stepping a copy moved the original"
    assert twin.pos[0, 0] > 0.0, "the copy must move"


def test_ground_plane_reports_contact():
    sim = Simulator()
    state = SimState.create(np.array([[0.0, 0.0, 0.2], [0.0, 0.0, 20.0]]))
    hit = False
    for _ in range(30):
        sim.step_rpm(state, np.zeros((2, 4)))
        hit |= bool(state.contact[0])
        assert state.pos[0, 2] >= 0.5 * sim.config.params.collision_height - 1e-12, "fell through the ground"
    assert hit, "a falling drone must report ground contact"
    assert not state.contact[1], "a drone still in the air reports contact"


def test_nan_action_flagged_for_that_drone_only():
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]))
    ref = state.copy()
    action = np.array([[np.nan, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]])
    fault = sim.step(state, action, on_nonfinite="flag")
    sim.step(ref, np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.0]]))
    assert fault.tolist() == [True, False], f"fault mask {fault}"
    assert np.all(np.isfinite(state.pos)), "NaN leaked into the state"
    assert np.array_equal(state.pos[1], ref.pos[1]), "the healthy drone was affected by its neighbour's NaN"
    with pytest.raises(ConfigError, match="action"):
        sim.step(state, action)


def test_blow_up_is_flagged_not_raised():
    sim = Simulator()
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]))
    state.ang_vel[0] = [1e308, 1e308, 1e308]  # overflows on the next step
    fault = sim.step(state, np.zeros((2, 4)), on_nonfinite="flag")
    assert fault.tolist() == [True, False], f"fault mask {fault}"
    assert np.all(state.finite()), "a blown-up drone must be left at its last finite state"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"ctrl_hz": 0}, "ctrl_hz"),
        ({"ctrl_hz": -30}, "ctrl_hz"),
        ({"physics_hz": -240}, "physics_hz"),
        ({"ctrl_hz": 30, "physics_hz": 250}, "physics_hz"),
        ({"ctrl_hz": 30.5}, "ctrl_hz"),
        ({"reference_force_timing": 1}, "reference_force_timing"),
        ({"damping": "yes"}, "damping"),
    ],
)
def test_bad_rates_are_config_errors(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        SimConfig(**kwargs)


def test_unknown_parameter_names_are_config_errors():
    with pytest.raises(ConfigError, match=r"unknown field.*masss.*allowed fields"):
        from_plain(QuadrotorParams, {"masss": 0.03})
    with pytest.raises(ConfigError, match="unknown field"):
        from_plain(SimConfig, {"ctrl_rate": 30})
    with pytest.raises(ConfigError, match="mass"):
        QuadrotorParams(mass=-1.0)
    assert from_plain(SimConfig, {"params": {"mass": 0.03}}).params.mass == 0.03


def test_bad_shapes_and_nonfinite_state_are_config_errors():
    sim = Simulator()
    with pytest.raises(ConfigError, match=r"pos has shape \(3,\)"):
        SimState.create(np.zeros(3))
    with pytest.raises(ConfigError, match="vel holds NaN"):
        SimState.create(np.zeros((2, 3)), vel=np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]]))
    state = sim.hover_state(np.zeros((2, 3)) + 1)
    with pytest.raises(ConfigError, match=r"action has shape \(2, 3\)"):
        sim.step(state, np.zeros((2, 3)))
    with pytest.raises(ConfigError, match="reset mask"):
        state.reset(np.array([1, 0]), state)


def test_rates_are_configurable():
    sim = Simulator(SimConfig(ctrl_hz=48, physics_hz=240))
    assert sim.config.substeps == 5
    state = sim.hover_state(np.array([[0.0, 0.0, 1.0]]))
    traj = fly(sim, state, np.array([[0.0, 0.0, 1.0, 1.0]]), 1.0)
    assert len(traj) == 48
    assert traj[-1].vel[0, 2] == pytest.approx(0.25, rel=0.1), "48 Hz control still tracks the z command"
    assert math.isclose(sim.config.ctrl_dt * 48, 1.0)


# ---- the reference's force timing (SimConfig.reference_force_timing, see asgard.sim.dynamics) ----------------


@pytest.mark.parametrize("reference_force_timing", [False, True])
def test_quat_prev_is_the_pose_at_the_start_of_the_last_physics_step(reference_force_timing: bool):
    """After a control step, ``quat_prev`` is the orientation after its second-to-last substep (both modes)."""
    from asgard.sim.dynamics import motor_wrench, substep

    cfg = SimConfig(reference_force_timing=reference_force_timing)
    sim = Simulator(cfg)
    state = sim.hover_state(np.array([[0.0, 0.0, 2.0]]), ang_vel=np.array([[1.0, -2.0, 0.5]]))
    assert np.array_equal(state.quat_prev, state.quat), "a fresh state's previous pose is its pose"
    by_substep = state.copy()
    rpm = np.array([[1.01, 0.99, 1.0, 1.0]]) * cfg.params.hover_rpm
    sim.step_rpm(state, rpm)
    for _ in range(cfg.substeps - 1):
        substep(by_substep, motor_wrench(rpm, cfg.params), cfg.params, cfg.physics_dt,
                reference_force_timing=reference_force_timing)
    before_last = by_substep.quat.copy()
    substep(by_substep, motor_wrench(rpm, cfg.params), cfg.params, cfg.physics_dt,
            reference_force_timing=reference_force_timing)
    assert np.array_equal(state.quat_prev, before_last)
    assert np.array_equal(state.quat, by_substep.quat) and np.array_equal(state.vel, by_substep.vel)
    assert not np.array_equal(state.quat_prev, state.quat), "the body rotated during the step"


def test_reference_force_timing_gives_two_thirds_of_the_horizontal_velocity():
    """A roll torque from level hover at rest: one control step (8 substeps) later the horizontal velocity with
    the thrust axis one physics step late is 2/3 of the plain model's.

    By hand, small angles, constant angular acceleration from rest, semi-implicit Euler: after substep k the roll
    angle is alpha dt^2 k (k + 1) / 2, and substep k accelerates sideways by g times the angle the thrust axis
    has then: angle_k (plain) or angle_{k-1} (late). After 8 substeps v is proportional to
    sum_{k<8} k (k + 1) / 2 = 84 (plain) and sum_{k<7} k (k + 1) / 2 = 56 (late): 56 / 84 = 2/3.
    """
    h = QuadrotorParams().hover_rpm
    rpm = np.array([[0.999 * h, 0.999 * h, 1.001 * h, 1.001 * h]])  # motors 2, 3 (y > 0) faster: roll torque
    vy = {}
    for timing in (False, True):
        sim = Simulator(SimConfig(reference_force_timing=timing))
        state = sim.hover_state(np.array([[0.0, 0.0, 2.0]]))
        sim.step_rpm(state, rpm)
        vy[timing] = state.vel[0, 1]
        assert abs(state.vel[0, 0]) < 1e-12 * abs(vy[timing]), "a pure roll torque moves the drone along y only"
    assert vy[False] < 0.0, "rolling right-side-down (roll > 0) tilts the thrust toward -y"
    assert vy[True] / vy[False] == pytest.approx(2.0 / 3.0, abs=2e-3)


def test_reference_force_timing_changes_nothing_without_rotation():
    """Equal motors from level rest (a vertical climb, no rotation): both force timings give the same bits."""
    h = QuadrotorParams().hover_rpm
    out = []
    for timing in (False, True):
        sim = Simulator(SimConfig(reference_force_timing=timing))
        state = sim.hover_state(np.array([[0.0, 0.0, 2.0]]), vel=np.array([[0.3, -0.2, 0.1]]))
        for _ in range(30):
            sim.step_rpm(state, np.full((1, 4), 1.02 * h))
        out.append(state)
    for name in ("pos", "quat", "vel", "ang_vel", "quat_prev"):
        assert np.array_equal(getattr(out[0], name), getattr(out[1], name)), name
