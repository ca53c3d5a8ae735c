"""The adversarial-training methods (rarl, nr-ppo, pr-ppo) and the privileged-critic Baseline-RL preset.

What each method's mechanism must do, checked against values computed here from the stated formulas: the NR-MDP
received action is the (1 - alpha, alpha) mixture, the PR-MDP adversary's action is received with probability
alpha, the RARL bias stays within Table 1's bounds and the adversary's reward is the negated reward, the player
that does not learn in an iteration is left bit-identical, a run resumes exactly, and the trained protagonist is
evaluated like Baseline-RL (no adversary at test time).
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asgard.algos import OnPolicyAlgorithm
from asgard.algos.zero_sum import ZeroSumPPO
from asgard.attacks import AttackInjector, AttackWindow, windows_to_batch
from asgard.attacks.learned import AdversaryStep, LearnedAttackInjector, adversary_received
from asgard.cli import app
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.methods import preset
from asgard.methods.adversarial import TABLE1_ALL_BOUNDS, TABLE1_BOUNDS, AdversaryConfig
from asgard.methods.policy import load_policy
from asgard.methods.training import build
from asgard.nets import ActorCriticConfig
from asgard.runner import latest_checkpoint, read_checkpoint

torch.set_num_threads(1)

N_ENVS, N_STEPS = 16, 32


def tiny(method: str, tmp: Path, num_envs: int = N_ENVS, **adversary: object):
    """A resolved config of ``method`` with a tiny PPO (1 epoch), for ``num_envs`` envs."""
    cfg = preset(method, seed=0, timesteps=4 * N_STEPS * num_envs, out_dir=str(tmp), num_envs=num_envs,
                 progress=False, tensorboard=False, save_git=False, checkpoint_every=1)
    cfg = replace(cfg, ppo=replace(cfg.ppo, n_steps=N_STEPS, n_epochs=1, num_minibatches=2, normalize_reward=False),
                  adversary=replace(cfg.adversary, **adversary))
    return cfg.resolved()


def rollout(alg: ZeroSumPPO, env: WaypointEnv, steps: int, seed: int = 0):
    """Step ``alg`` in ``env``; yield per step the protagonist's clean action, the adversary's action (its clean
    action times the bound, as the attack point gets it) and the env's info."""
    obs, info = env.reset(seed=seed)
    for _ in range(steps):
        if alg.protagonist.storage.full:  # a rollout's worth: start the next (no update here)
            alg.protagonist.storage.clear()
            alg.adversary.storage.clear()
        t = alg.adversary.storage.step
        out = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        adv_action = alg.adversary.storage.clean_actions[t].double().numpy() * alg.bound
        obs, reward, term, trunc, info = env.step(out.clean, alg.defence, out.context)
        alg.process_env_step(reward, term, trunc, info)
        yield np.asarray(out.clean, dtype=np.float64), adv_action, info


# ---- the attack point ----
def test_each_kind_gives_the_stated_received_action():
    rng = np.random.default_rng(0)
    r, a = rng.normal(size=(6, 4)), rng.normal(size=(6, 4))
    take = np.array([True, False, True, False, False, True])
    np.testing.assert_array_equal(adversary_received(r, AdversaryStep("additive", a)), r + a)
    np.testing.assert_allclose(adversary_received(r, AdversaryStep("noisy", a, alpha=0.25)), 0.75 * r + 0.25 * a,
                               rtol=0, atol=1e-15)
    pr = adversary_received(r, AdversaryStep("probabilistic", a, alpha=0.5, take=take))
    np.testing.assert_array_equal(pr[take], a[take], "where the coin fell on the adversary, its action is received")
    np.testing.assert_array_equal(pr[~take], r[~take], "elsewhere the action arrives unchanged")
    for bad in ({"kind": "probabilistic", "alpha": 0.5}, {"kind": "noisy", "alpha": 1.5},
                {"kind": "additive", "take": take}):
        with pytest.raises(ConfigError):
            AdversaryStep(action=a, **bad)


def test_learned_attack_point_adds_the_adversary_after_the_scripted_window_and_only_for_one_step():
    hz = 30
    window = windows_to_batch([AttackWindow(channels=("pitch",), bias=(0.7, 0, 0, 0), start_s=0.0,
                                            duration_s=10.0)] * 2, hz)
    plain, learned = AttackInjector(2, hz), LearnedAttackInjector(2, hz)
    everything = np.ones(2, dtype=bool)
    plain.reset(everything, window)
    learned.reset(everything, window)
    clean, a = np.full((2, 4), 0.2), np.full((2, 4), -0.5)
    step = np.zeros(2, dtype=np.int64)
    learned.set_next(AdversaryStep("noisy", a, alpha=0.1))
    got = learned.apply(clean, step)
    scripted = clean + np.array([0.7, 0, 0, 0])
    np.testing.assert_allclose(got.received, 0.9 * scripted + 0.1 * a, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got.privileged, plain.apply(clean, step).privileged, "x_t: the scripted window")
    np.testing.assert_array_equal(learned.apply(clean, step).received, plain.apply(clean, step).received,
                                  "a step with no adversary handed over is the scripted attack point alone")


def test_the_env_refuses_an_injector_of_another_size():
    with pytest.raises(ConfigError, match="injector"):
        WaypointEnv(EnvConfig(num_envs=4), injector=LearnedAttackInjector(3, 30))


# ---- the methods' mechanisms, through the algorithm and the env ----
def test_nr_mdp_received_and_executed_action_is_the_stated_mixture(tmp_path: Path):
    cfg = tiny("nr-ppo", tmp_path, alpha=0.3, bound=(1.0, 0.5, 1.0, 2.0))
    env, alg, _ = build(cfg)
    for clean, adv, info in rollout(alg, env, 40):
        want = 0.7 * clean + 0.3 * adv
        np.testing.assert_allclose(info["received_action"], want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(info["executed_action"], info["received_action"], "no defence: it executes")
    assert np.abs(adv).max() > 0.0, "the adversary acted"


def test_pr_mdp_receives_the_adversarys_action_with_probability_alpha(tmp_path: Path):
    alpha, steps = 0.1, 200
    cfg = tiny("pr-ppo", tmp_path, num_envs=64, alpha=alpha)
    env, alg, _ = build(cfg)
    taken, total = 0, 0
    for clean, adv, info in rollout(alg, env, steps):
        received = info["executed_action"]
        is_adv = np.all(received == adv, axis=1)
        is_own = np.all(received == clean, axis=1)
        assert np.all(is_adv ^ is_own), "each step executes either the adversary's action or the policy's, whole"
        taken += int(is_adv.sum())
        total += len(is_adv)
    rate = taken / total  # 12 800 draws: std sqrt(0.1 * 0.9 / 12800) = 0.0027
    assert abs(rate - alpha) < 0.01, f"adversary's share of the steps {rate:.4f}, expected {alpha} +- 0.01"


def test_rarl_bias_stays_within_table1_bounds_and_its_reward_is_the_negated_reward(tmp_path: Path):
    assert TABLE1_BOUNDS == (4.0, 1.0, 5.0, 15.0), "Table 1's pitch, roll, thrust and gain ranges"
    assert TABLE1_ALL_BOUNDS == (1.0,) * 4, "Table 1's range of the attack on all four channels"
    assert preset("rarl").adversary.bound == (0.5,) * 4, "the rarl preset bounds its adversary by half of Table 1's"
    # the single-channel ranges (unequal per channel), and a wide adversary whose raw samples leave [-1, 1]
    cfg = tiny("rarl", tmp_path, bound=TABLE1_BOUNDS, model=ActorCriticConfig(init_log_std=1.0))
    env, alg, _ = build(cfg)
    deltas = []
    for clean, _, info in list(rollout(alg, env, N_STEPS)):
        deltas.append(info["received_action"] - clean)
    delta = np.concatenate(deltas)
    bound = np.array(TABLE1_BOUNDS)
    assert np.all(np.abs(delta) <= bound + 1e-9), f"bias beyond Table 1: max {np.abs(delta).max(axis=0)}"
    assert np.all(np.abs(delta).max(axis=0) > 0.99 * bound), "the bound is reached (the clip binds), per channel"
    pro, adv = alg.protagonist.storage, alg.adversary.storage
    assert pro.full and adv.full
    plain = ~pro.time_outs  # a time-out adds each player's own bootstrap value
    assert plain.sum() > 0.9 * plain.numel()
    torch.testing.assert_close(adv.rewards[plain], -pro.rewards[plain], rtol=0, atol=0)
    assert torch.equal(adv.dones, pro.dones), "both players see the same episode ends"


def _tensors(alg_part) -> dict[str, torch.Tensor]:
    tensors, _ = alg_part.save()
    return {k: v.clone() for k, v in tensors.items() if not k.startswith("optim/")}


def test_alternating_updates_leave_the_other_player_bit_identical(tmp_path: Path):
    cfg = tiny("rarl", tmp_path, protagonist_iterations=2, adversary_iterations=1)
    cfg = replace(cfg, ppo=replace(cfg.ppo, normalize_reward=True))  # the reward scaler must freeze too
    _, alg, runner = build(cfg)
    assert isinstance(alg, OnPolicyAlgorithm), "the shared runner drives the pair as one algorithm"
    snaps = []

    def snapshot(r, row):
        snaps.append((_tensors(alg.protagonist), _tensors(alg.adversary), row["adversary/learned"]))

    runner.callbacks.append(snapshot)
    before = (_tensors(alg.protagonist), _tensors(alg.adversary))
    runner.learn()
    assert [s[2] for s in snaps] == [0.0, 0.0, 1.0, 0.0], "schedule: protagonist twice, adversary once, repeat"
    prev = before
    for it, (pro, adv, adversary_learned) in enumerate(snaps, 1):
        frozen, learner = (prev[0], pro), (prev[1], adv)
        if not adversary_learned:
            frozen, learner = learner, frozen
        for key, value in frozen[0].items():
            assert torch.equal(value, frozen[1][key]), f"iteration {it}: the frozen player's {key} changed"
        changed = [k for k in learner[0] if not torch.equal(learner[0][k], learner[1][k])]
        assert any(k.startswith("model/actor.") for k in changed), f"iteration {it}: the learner's actor moved"
        prev = (pro, adv)
    with open(runner.run_dir / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows[2]["loss/policy"] == "nan" and rows[2]["adversary/loss/policy"] != "nan"
    assert rows[0]["adversary/loss/policy"] == "nan" and rows[0]["loss/policy"] != "nan"


def test_a_zero_sum_run_resumes_exactly(tmp_path: Path):
    full_cfg = tiny("pr-ppo", tmp_path / "full", protagonist_iterations=1, adversary_iterations=1)
    _, full_alg, full = build(full_cfg)
    full.learn()

    class StopError(RuntimeError):
        pass

    def stop_after_2(r, row):
        if r.iteration == 2:
            raise StopError

    cfg = tiny("pr-ppo", tmp_path / "cut", protagonist_iterations=1, adversary_iterations=1)
    _, _, cut = build(cfg)
    cut.callbacks.append(stop_after_2)
    with pytest.raises(StopError):
        cut.learn()
    _, res_alg, resumed = build(replace(cfg, run=replace(cfg.run, resume=True)))
    resumed.learn()
    a, _ = read_checkpoint(latest_checkpoint(full.checkpoint_dir))
    b, _ = read_checkpoint(latest_checkpoint(resumed.checkpoint_dir))
    assert a.keys() == b.keys() and any(k.startswith("adversary/model/") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs between the resumed and the uninterrupted run"


# ---- presets, evaluation, the command line ----
def test_presets_carry_the_papers_settings():
    rarl, nr, pr = (preset(m) for m in ("rarl", "nr-ppo", "pr-ppo"))
    assert (rarl.adversary.protagonist_iterations, rarl.adversary.adversary_iterations) == (1, 1)
    for cfg in (nr, pr):
        assert cfg.adversary.alpha == 0.1 and cfg.adversary.bound == (1.0,) * 4
        assert (cfg.adversary.protagonist_iterations, cfg.adversary.adversary_iterations) == (10, 1)
    for cfg in (rarl, nr, pr):
        assert cfg.scenario == "nominal" and cfg.resolved().model.actor_input.value == "obs"
    priv = preset("baseline-rl-privcritic").resolved()
    assert priv.method == "baseline-rl" and priv.scenario == "attack-mix" and priv.privileged_critic
    assert priv.model.critic_input.value == "obs+privileged" and priv.model.actor_input.value == "obs"
    assert priv.run.run_name == "baseline-rl_attack-mix_privcritic_seed0"
    assert not preset("baseline-rl-privcritic", privileged_critic=False).privileged_critic
    for bad in ({"bound": (1.0, 1.0, 1.0)}, {"bound": (1.0, -1.0, 1.0, 1.0)}, {"alpha": -0.1},
                {"protagonist_iterations": 0}):
        with pytest.raises(ConfigError, match="AdversaryConfig"):
            AdversaryConfig(**bad)


@pytest.mark.parametrize("method", ["rarl", "nr-ppo", "pr-ppo", "baseline-rl-privcritic"])
def test_cli_trains_each_preset_and_evaluates_its_policy_without_an_adversary(tmp_path: Path, method: str):
    runner = CliRunner()
    res = runner.invoke(app, ["train", method, "--timesteps", "512", "--num-envs", "8", "--out", str(tmp_path),
                              "--no-progress", "--set", "ppo.n_steps=32", "--set", "ppo.n_epochs=1",
                              "--set", "run.tensorboard=false", "--set", "run.save_git=false"])
    assert res.exit_code == 0, res.output
    run_dir = Path(res.output.strip().split("run directory: ")[-1])
    controller, cfg = load_policy(run_dir)
    tensors, _ = read_checkpoint(latest_checkpoint(run_dir / "checkpoints"))
    for k, v in controller.model.state_dict().items():
        assert torch.equal(v, tensors[f"model/{k}"]), f"the deployed policy is the protagonist ({k})"
    res = runner.invoke(app, ["eval", str(run_dir), "--missions", "2", "--attack", "pitch", "--out",
                              str(tmp_path / "ev")])
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "ev" / "summary.json").read_text())["episodes"] == 2.0
