"""Evaluation metrics and the batched episode runner."""

from __future__ import annotations

import numpy as np
import pytest

from asgard.attacks import AttackWindow
from asgard.controllers import ScriptedController
from asgard.defences import DefenceContext, PolicyOutput
from asgard.envs import EnvConfig
from asgard.eval import closest_final_approach, distance_to_path, evaluate, pooled_restore_ratio, summarize
from asgard.tasks import MissionConfig

Scripted = ScriptedController


def test_distance_to_path_by_hand():
    path = np.array([[[0.0, 0, 0], [10, 0, 0], [10, 10, 0]]] * 4)
    pos = np.array([[5.0, 2, 0], [12, 5, 0], [-3, -4, 0], [10, 10, 1]])
    d = distance_to_path(pos, path)
    assert np.allclose(d, [2.0, 2.0, 5.0, 1.0]), f"distances {d}"


def test_closest_final_approach_counts_only_while_the_final_waypoint_is_the_target_and_not_at_a_crash():
    final = np.zeros((3, 3))
    closest = np.full(3, np.inf)
    pos = np.array([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    closest = closest_final_approach(closest, pos, final, np.array([True, False, True]), np.array([False, False, True]))
    assert closest[0] == pytest.approx(5.0) and np.isinf(closest[1]) and np.isinf(closest[2]), \
        "earlier waypoint still the target: not counted; the crash step's position: not counted"
    closest = closest_final_approach(closest, pos * 0.5, final, np.ones(3, dtype=bool), np.zeros(3, dtype=bool))
    assert closest == pytest.approx([2.5, 0.5, 1.0])
    farther = closest_final_approach(closest, pos * 2, final, np.ones(3, dtype=bool), np.zeros(3, dtype=bool))
    assert farther == pytest.approx([2.5, 0.5, 1.0]), "the closest approach never grows"


def test_pooled_restore_ratio_weights_episodes_by_their_bias_by_hand():
    # residuals 0.5 x 1 and 0.1 x 9 over a bias of 10; the unattacked episode (NaN, 0) does not count
    assert pooled_restore_ratio([0.5, 0.1, float("nan")], [1.0, 9.0, 0.0]) == pytest.approx(0.14)
    assert np.isnan(pooled_restore_ratio([float("nan")], [0.0])), "no attacked step: NaN"
    with pytest.raises(ValueError, match="2 ratios but 1 bias sums"):
        pooled_restore_ratio([0.1, 0.2], [1.0])


def test_scripted_controller_evaluation_succeeds_clean_and_drifts_under_roll():
    fixed = MissionConfig(fixed=("straight-then-right",))
    clean = summarize(evaluate(Scripted(), EnvConfig(mission=fixed), episodes=2, seed=0))
    assert clean["success_rate"] == 1.0 and clean["crash_rate"] == 0.0, f"clean {clean}"
    assert clean["drift_all_m"] < 0.3, f"clean drift {clean['drift_all_m']:.3f} m"
    roll = AttackWindow(channels=("roll",), bias=(0.0, 1.0, 0.0, 0.0), start_s=10.0, duration_s=60.0)
    rec = evaluate(Scripted(), EnvConfig(mission=fixed, attack_window=roll), episodes=2, seed=0)
    s = summarize(rec)
    assert rec[0].attack_label == 2, "roll attack class"
    assert s["drift_attack_m"] > clean["drift_all_m"] + 0.3, f"roll bias must push the drone off the path: {s}"
    assert s["restore_ratio"] == 1.0, "no defence: the executed action is the corrupted one"
    for r in rec:  # |b| = 1 on one channel for every attacked step: from 10 s to the window's or the episode's end
        steps = (min(r.length_s, 70.0) - 10.0) * 30
        assert r.attack_bias_sum == pytest.approx(steps, abs=1.01), f"{r.attack_bias_sum} over {steps:.0f} steps"
    assert s["passthrough_err"] == 0.0, "no defence leaves clean steps untouched"


def test_crash_is_recorded_with_its_kind():
    # a thrust bias of -5 drives the drone into the ground
    fixed = MissionConfig(fixed=("straight-then-right",))
    down = AttackWindow(channels=("thrust",), bias=(0.0, 0.0, -5.0, 0.0), start_s=1.0, duration_s=30.0)
    rec = evaluate(Scripted(), EnvConfig(mission=fixed, attack_window=down), episodes=1, seed=0)[0]
    assert rec.crash and rec.crash_kind == "ground" and not rec.success, f"record {rec}"
    assert rec.length_s == pytest.approx(1.0 + 1.0 / 0.25 * 0.8, abs=1.5), f"hit the ground after {rec.length_s} s"


class _Sideways:
    """Commands full speed along +y, whatever it observes."""

    defence = None

    def reset(self, mask: np.ndarray) -> None:
        """No memory."""

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        return PolicyOutput(np.tile([0.0, 1.0, 0.0, 1.0], (len(obs), 1)), DefenceContext(obs=obs))


def test_drift_of_a_known_sideways_flight():
    # the first leg runs along +x from the start; flying +y at the 0.25 m/s speed limit for 10 s takes the drone
    # 2.5 m off the path (less the PID's spin-up), so the mean distance to the path is about 1.25 m
    fixed = MissionConfig(fixed=("straight-then-right",))
    rec = evaluate(_Sideways(), EnvConfig(mission=fixed), episodes=1, seed=0, max_steps=300)[0]
    assert rec.timeout and not rec.crash and not rec.success, f"record {rec}"
    assert 1.1 < rec.drift_all_m < 1.3, f"mean drift {rec.drift_all_m:.3f} m"
    assert 2.3 < rec.max_drift_m < 2.55, f"largest drift {rec.max_drift_m:.3f} m"


def test_evaluate_seeds_concatenates_batches_and_refuses_none():
    from asgard.errors import ConfigError
    from asgard.eval import evaluate_seeds

    fixed = MissionConfig(fixed=("straight-then-right",))
    rec = evaluate_seeds(_Sideways(), EnvConfig(mission=fixed), episodes=2, seeds=[0, 1], max_steps=30)
    assert [r.seed for r in rec] == [0, 0, 1, 1] and [r.episode for r in rec] == [0, 1, 0, 1]
    with pytest.raises(ConfigError, match="seeds"):
        evaluate_seeds(_Sideways(), EnvConfig(mission=fixed), episodes=2, seeds=[])


def test_an_episode_cut_by_the_step_cap_records_what_it_flew():
    from asgard.envs import WaypointEnv

    fixed = MissionConfig(fixed=("straight-then-right",))
    rec = evaluate(_Sideways(), EnvConfig(mission=fixed), episodes=2, seed=0, max_steps=150)
    env = WaypointEnv(EnvConfig(num_envs=2, mission=fixed))
    obs, _ = env.reset(seed=0)
    rewards = np.zeros(2)
    for _ in range(150):
        obs, reward, term, trunc, _ = env.step(_Sideways().act(obs).clean)
        assert not (term | trunc).any(), "the flight must outlast the cap"
        rewards += reward
    for r, total in zip(rec, rewards, strict=True):
        assert r.timeout and not r.crash and r.length_s == pytest.approx(150 / 30), f"record {r}"
        assert r.episode_return == pytest.approx(total) and r.episode_return != 0.0, "the return of the steps flown"
        assert r.waypoints_reached == 0, "flying sideways reaches no waypoint"
