"""The batched waypoint env: attack injection, clean next state, crashes, seeding, gymnasium API."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from asgard.attacks import AttackSamplerConfig, AttackWindow
from asgard.controllers import ScriptedController
from asgard.envs import EnvConfig, WaypointEnv, WaypointGymEnv, WaypointVectorEnv
from asgard.errors import ConfigError
from asgard.tasks import FIXED_MISSIONS, CrashKind, MissionConfig

CHANNELS = ("pitch", "roll", "thrust", "gain")


def window(channel: str, bias: float, start_s: float = 1.0, duration_s: float = 2.0) -> AttackWindow:
    b = [0.0, 0.0, 0.0, 0.0]
    b[CHANNELS.index(channel)] = bias
    return AttackWindow(channels=(channel,), bias=tuple(b), start_s=start_s, duration_s=duration_s)


def fixed_env(n: int = 2, **kwargs) -> WaypointEnv:
    return WaypointEnv(EnvConfig(num_envs=n, mission=MissionConfig(fixed=("straight-then-right",)), **kwargs))


def test_no_attack_executes_policy_action():
    env = fixed_env()
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-1, 1, (2, 4))
        obs, *_, info = env.step(a)
        assert np.array_equal(info["executed_action"], a), "no attack: executed action must equal the policy's"
        assert not info["attack_active"].any(), "no attack configured, yet an attack is active"


@pytest.mark.parametrize("channel", CHANNELS)
def test_attack_changes_exactly_its_channel_by_the_bias(channel):
    env = fixed_env(attack_window=window(channel, 0.7, start_s=1.0, duration_s=2.0))
    env.reset(seed=0)
    c = CHANNELS.index(channel)
    rng = np.random.default_rng(1)
    active_steps = 0
    for t in range(120):
        a = rng.uniform(-1, 1, (2, 4))
        *_, info = env.step(a)
        diff = info["executed_action"] - a
        if 30 <= t < 90:
            active_steps += 1
            assert np.allclose(diff[:, c], 0.7, rtol=0, atol=1e-12), f"step {t}: channel {channel} bias {diff[:, c]}"
            others = np.delete(diff, c, axis=1)
            assert np.all(others == 0.0), f"step {t}: other channels changed {others}"
        else:
            assert np.all(diff == 0.0), f"step {t}: action changed outside the window"
    assert active_steps == 60


def test_all_attack_changes_all_four_channels():
    w = AttackWindow(channels=("all",), bias=(0.5, -0.4, 0.3, -0.2), start_s=0.0, duration_s=1.0)
    env = fixed_env(attack_window=w)
    env.reset(seed=0)
    a = np.full((2, 4), 0.1)
    *_, info = env.step(a)
    assert np.allclose(info["executed_action"] - a, [0.5, -0.4, 0.3, -0.2]), "all four channels get their bias"
    assert np.all(info["attack_label"] == 5), "a multi-channel attack has class 5"


def test_privileged_info_and_labels_follow_the_injector():
    env = fixed_env(n=1, attack_window=window("thrust", -2.0, start_s=0.5, duration_s=1.0))
    _, info0 = env.reset(seed=0)
    priv_next = info0["privileged"]
    for t in range(60):
        *_, info = env.step(np.zeros((1, 4)))
        x = info["step_privileged"][0]
        assert np.array_equal(x, priv_next[0]), f"step {t}: x_t announced before the step differs from the one used"
        active = 15 <= t < 45
        assert bool(info["attack_active"][0]) == active, f"step {t}: active flag"
        assert x[2] == pytest.approx(-2.0 if active else 0.0), f"step {t}: bias on thrust in x_t"
        assert x[4] == float(active), f"step {t}: active entry of x_t"
        assert info["attack_label"][0] == (3 if active else 0), f"step {t}: thrust attack class is 3"
        assert np.allclose(info["received_action"][0] - 0.0, info["attack_bias"][0]), f"step {t}: bias reported"
        priv_next = info["privileged"]


def test_clean_next_state_equals_unattacked_twin():
    attack = window("pitch", -3.0, start_s=1.0, duration_s=3.0)
    a_env = fixed_env(n=1, attack_window=attack, clean_next_state=True)
    b_env = fixed_env(n=1)
    a_env.reset(seed=3)
    b_env.reset(seed=3)
    ctrl = ScriptedController()
    obs = b_env.task.observe(b_env.state)
    for t in range(31):  # the attack starts at step 30
        act = ctrl.act(obs).clean
        _, _, _, _, ia = a_env.step(act)
        obs, _, _, _, ib = b_env.step(act)
        b_next = b_env.state.kinematics()
        assert np.allclose(ia["clean_next_state"], b_next, atol=1e-6), f"step {t}: clean next state != twin's"
    assert ia["attack_active"][0], "the attack must be on at the compared step"
    moved = np.abs(a_env.state.kinematics() - b_next).max()
    assert moved > 1e-4, "under attack the reached state must differ from the clean next state"


def test_computing_the_clean_next_state_leaves_the_real_flight_bit_identical():
    attack = window("thrust", -2.0, start_s=0.5, duration_s=3.0)
    with_clean = fixed_env(n=4, attack_window=attack, clean_next_state=True)
    without = fixed_env(n=4, attack_window=attack)
    with_clean.reset(seed=1)
    without.reset(seed=1)
    rng = np.random.default_rng(0)
    for t in range(60):
        act = rng.uniform(-1, 1, (4, 4))
        if t == 20:
            act[2] = np.nan  # a numerical fault in one env ends that episode only, in both
        oa, ra, ta, _, ia = with_clean.step(act)
        ob, rb, tb, _, ib = without.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb) and np.array_equal(ta, tb), f"step {t} differs"
        if t == 20:
            assert ta.tolist() == [False, False, True, False], "only the faulty env ends"
    assert ia["attack_active"].all(), "the attack was on, so the clean and the real step differed"


def _crash_after(env: WaypointEnv, edit, action=None) -> int:
    env.reset(seed=0)
    edit(env.state)
    _, _, term, _, info = env.step(np.zeros((env.num_envs, 4)) if action is None else action)
    assert term[0], "the constructed case must end the episode"
    return int(info["episode"]["crash_kind"][0])


def test_each_crash_kind_is_detected():
    env = fixed_env(n=1)

    def ground(s):
        s.pos[0, 2] = 0.03
        s.vel[0, 2] = -3.0

    def outside(s):
        s.pos[0, 1] = 40.0

    def tilt(s):
        s.quat[0] = [np.sin(np.deg2rad(35)), 0.0, 0.0, np.cos(np.deg2rad(35))]  # 70 deg roll

    assert _crash_after(env, ground) == CrashKind.GROUND
    assert _crash_after(env, outside) == CrashKind.OUT_OF_VOLUME
    assert _crash_after(env, tilt) == CrashKind.OVER_TILT


def test_nan_action_crashes_only_that_env():
    env = fixed_env(n=3)
    env.reset(seed=0)
    a = np.zeros((3, 4))
    a[1, 0] = np.nan
    obs, reward, term, trunc, info = env.step(a)
    assert term.tolist() == [False, True, False], f"terminated {term}"
    assert info["episode"]["crash_kind"][1] == CrashKind.NUMERICAL, "NaN action is a numerical crash"
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward)), "NaN leaked into obs or reward"
    assert env.task.step_count[1] == 0, "the crashed env restarted"


def test_scripted_controller_completes_fixed_missions_clean():
    names = tuple(FIXED_MISSIONS)
    env = WaypointEnv(EnvConfig(num_envs=len(names), mission=MissionConfig(fixed=names)))
    obs, _ = env.reset(seed=0)
    ctrl = ScriptedController()
    result = {}
    for _ in range(20000):
        obs, _, term, trunc, info = env.step(ctrl.act(obs).clean)
        if "episode" in info:
            ep = info["episode"]
            for i in np.flatnonzero(ep["done"]):
                result.setdefault(names[i], bool(ep["success"][i]))
        if len(result) == len(names):
            break
    assert all(result.values()) and len(result) == len(names), f"scripted controller outcomes {result}"


def test_pitch_attack_bites_the_scripted_controller():
    attack = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=10.0, duration_s=60.0)
    clean, attacked = fixed_env(n=1), fixed_env(n=1, attack_window=attack)
    ctrl = ScriptedController()
    drift = {}
    for name, env in (("clean", clean), ("attacked", attacked)):
        obs, _ = env.reset(seed=0)
        path_y = []
        for _ in range(30 * 70):
            obs, _, term, trunc, info = env.step(ctrl.act(obs).clean)
            path_y.append(info["position"][0, 1])
            if term[0] or trunc[0]:
                break
        drift[name] = (np.max(np.abs(path_y)), bool(term[0]), info)
    assert drift["clean"][0] < 0.3, f"clean flight leaves the straight leg by {drift['clean'][0]:.2f} m"
    progress_attacked = attacked.state.pos[0, 0] if not drift["attacked"][1] else -np.inf
    progress_clean = clean.state.pos[0, 0]
    assert progress_attacked < progress_clean - 5.0, (
        f"a -3 pitch bias must stall progress along x: clean x={progress_clean:.1f}, attacked x={progress_attacked:.1f}"
    )


def test_same_seed_same_episodes():
    cfg = EnvConfig(num_envs=4, attack=AttackSamplerConfig(p_attack=0.5, presets=("pitch", "gain")))

    def run(seed):
        env = WaypointEnv(cfg)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        out = [obs]
        for _ in range(50):
            obs, r, *_ = env.step(rng.uniform(-1, 1, (4, 4)))
            out += [obs, r]
        return np.concatenate([o.ravel() for o in out]), env.injector.windows.bias.copy()

    a, wa = run(11)
    b, wb = run(11)
    c, wc = run(12)
    assert np.array_equal(a, b) and np.array_equal(wa, wb), "same seed must replay the same episodes"
    assert not np.array_equal(a, c), "a different seed must give different episodes"


def test_gymnasium_checker_passes_and_is_registered():
    check_env(WaypointGymEnv(), skip_render_check=True)
    env = gym.make("asgard/Waypoint-v0", attack="pitch")
    obs, info = env.reset(seed=0)
    assert obs.shape == (20,) and obs.dtype == np.float32
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and "tracking_error" in info


def test_vector_env_matches_batched_env():
    cfg = EnvConfig(num_envs=3)
    venv, env = WaypointVectorEnv(cfg), WaypointEnv(cfg)
    o1, _ = venv.reset(seed=5)
    o2, _ = env.reset(seed=5)
    assert np.array_equal(o1, o2)
    a = np.full((3, 4), 0.3)
    assert np.array_equal(venv.step(a)[0], env.step(a)[0]), "VectorEnv must step like the batched env"
    assert venv.observation_space.shape == (3, 20) and venv.action_space.shape == (3, 4)


def test_bad_inputs_are_config_errors():
    with pytest.raises(ConfigError, match="num_envs"):
        EnvConfig(num_envs=0)
    env = fixed_env()
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action has shape"):
        env.step(np.zeros((3, 4)))
    with pytest.raises(ConfigError, match="unknown"):
        EnvConfig(mission=MissionConfig(fixed=("nowhere",)))
    # gain attacks last up to 150 s: missions must be long enough for them
    short = replace(MissionConfig(), num_waypoints=1, leg_length_m=(5.0, 6.0), min_nominal_s=0.0)
    env = WaypointEnv(EnvConfig(num_envs=2, mission=short, attack=AttackSamplerConfig(p_attack=1.0, presets=("gain",))))
    with pytest.raises(ConfigError, match="duration"):
        env.reset(seed=0)


def test_state_dict_round_trip_continues_identically():
    cfg = EnvConfig(num_envs=4, attack=AttackSamplerConfig(p_attack=1.0, presets=("pitch", "roll-ramp")))
    a, b = WaypointEnv(cfg), WaypointEnv(cfg)
    a.reset(seed=1)
    b.reset(seed=99)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a.step(rng.uniform(-1, 1, (4, 4)))
    b.load_state_dict(a.state_dict())
    for t in range(300):
        act = rng.uniform(-1, 1, (4, 4))
        oa, ra, ta, _, ia = a.step(act)
        ob, rb, tb, _, ib = b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb), f"step {t}: restored env diverged"
        assert np.array_equal(ia["privileged"], ib["privileged"]), f"step {t}: attack state diverged"
    with pytest.raises(ConfigError, match="envs"):
        WaypointEnv(EnvConfig(num_envs=2)).load_state_dict(a.state_dict())


def test_state_dict_from_before_quat_prev_resumes_without_reference_force_timing():
    """An env state saved before SimState.quat_prev existed resumes bit for bit with the plain force timing (which
    never reads the field) and is refused with the reference's (which would need it)."""
    cfg = EnvConfig(num_envs=3)
    a, b = WaypointEnv(cfg), WaypointEnv(cfg)
    a.reset(seed=1)
    b.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a.step(rng.uniform(-1, 1, (3, 4)))
    old = a.state_dict()
    del old["sim"]["quat_prev"]
    b.load_state_dict(old)
    for t in range(60):
        act = rng.uniform(-1, 1, (3, 4))
        assert np.array_equal(a.step(act)[0], b.step(act)[0]), f"step {t}: restored env diverged"
    on = WaypointEnv(replace(cfg, sim=replace(cfg.sim, reference_force_timing=True)))
    on.reset(seed=1)
    with pytest.raises(ConfigError, match="quat_prev"):
        on.load_state_dict(old)


def test_progress_term_is_the_decrease_of_the_distance_to_go():
    from asgard.tasks import Mission

    m = Mission("L", (0.0, 0.0, 1.0), ((3.0, 0.0, 1.0), (3.0, 4.0, 1.0)))
    env = WaypointEnv(EnvConfig(num_envs=1, missions=(m,)))
    env.reset(seed=0)
    togo0 = 3.0 + 4.0  # to the first waypoint, then the 4 m leg
    assert env.task.prev_togo[0] == pytest.approx(togo0), "distance to go at the start"
    *_, info = env.step(np.array([[1.0, 0.0, 0.0, 1.0]]))
    x = info["position"][0]
    want = 100.0 * (togo0 - (np.linalg.norm([3.0, 0.0, 1.0] - x) + 4.0))
    assert info["reward_terms"]["progress"][0] == pytest.approx(want, rel=1e-9), "progress = w * decrease"
    # teleport next to the first waypoint: the switch to the second one keeps the distance to go continuous
    env.state.pos[0] = [2.5, 0.0, 1.0]
    env.task.prev_togo[0] = env.task.distance_to_go(env.state.pos)[0]
    *_, info = env.step(np.array([[1.0, 0.0, 0.0, 1.0]]))
    assert env.task.target_idx[0] == 1, "within 1 m of the first waypoint the target advances"
    x = info["position"][0]
    before = 0.5 + 4.0  # 0.5 m to the first waypoint, then the 4 m leg
    after = np.linalg.norm(np.array([3.0, 4.0, 1.0]) - x)  # straight to the second waypoint (corner cut)
    assert info["reward_terms"]["progress"][0] == pytest.approx(100.0 * (before - after), rel=1e-9), "at the switch"
    assert 0 < before - after <= 2 * 1.0, "a switch can only shorten the way by cutting the corner (<= 2 radii)"


def test_observation_flags_the_final_waypoint():
    from asgard.tasks import Mission

    m = Mission("two", (0.0, 0.0, 1.0), ((0.5, 0.0, 1.0), (6.0, 0.0, 1.0)))
    env = WaypointEnv(EnvConfig(num_envs=1, missions=(m,)))
    obs, _ = env.reset(seed=0)
    assert obs[0, 19] == 0.0, "the first of two waypoints is not the final one"
    obs, *_ = env.step(np.zeros((1, 4)))  # within 1 m of the first waypoint: the target advances
    assert env.task.target_idx[0] == 1 and obs[0, 19] == 1.0, "flag set once the target is the last waypoint"


def test_hidden_xy_makes_the_observation_invariant_to_a_horizontal_shift_of_the_mission():
    from asgard.tasks import Mission, TaskConfig

    wps = ((3.0, 0.0, 1.5), (3.0, 4.0, 2.0), (-1.0, 4.0, 1.0))
    here = Mission("here", (0.0, 0.0, 1.0), wps)
    far = Mission("far", (30.0, -20.0, 1.0), tuple((x + 30.0, y - 20.0, z) for x, y, z in wps))
    rng = np.random.default_rng(1)
    actions = np.repeat(rng.uniform(-1, 1, (90, 1, 4)), 2, axis=1)  # the same commands for both drones
    flown = {}
    for shown in (True, False):
        env = WaypointEnv(EnvConfig(num_envs=2, missions=(here, far), task=TaskConfig(observe_xy=shown)))
        obs, _ = env.reset(seed=0)
        seen = [obs]
        for a in actions:
            obs, *_ = env.step(a)
            seen.append(obs)
        flown[shown] = np.stack(seen)  # (T, 2, 20)
    hidden, world = flown[False], flown[True]
    assert np.all(hidden[:, :, 0:2] == 0.0), "x, y hidden: both 0 at every step"
    np.testing.assert_array_equal(hidden[:, :, 2:], world[:, :, 2:], err_msg="only x and y differ")
    assert np.abs(world[:, 1, 0:2] - world[:, 0, 0:2] - [30.0, -20.0]).max() < 1e-3, "shown: the shift is in x, y"
    # the same actions from shifted starts fly the same relative flight (to float32 rounding of the positions)
    np.testing.assert_allclose(hidden[:, 1], hidden[:, 0], atol=2e-4)


def test_observe_xy_must_be_a_bool():
    from asgard.tasks import TaskConfig

    with pytest.raises(ConfigError, match="observe_xy"):
        TaskConfig(observe_xy=0)
