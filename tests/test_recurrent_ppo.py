"""Recurrent PPO: the LSTM actor-critic, its sequence storage, the shared PPO on it, the preset, and its deployment
(evaluator controller, one-drone controller, artifact, ONNX, command line)."""

from __future__ import annotations

import statistics
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asgard.algos.ppo import PPOConfig
from asgard.algos.recurrent_ppo import RecurrentPPO
from asgard.algos.recurrent_storage import RecurrentStorage
from asgard.algos.state import load_module_tensors
from asgard.attacks import AttackSamplerConfig
from asgard.cli import app
from asgard.deploy import OnnxOnboard, export_onnx, load_onboard
from asgard.deploy.recurrent import (
    RecurrentBatchController,
    RecurrentOnboardController,
    RecurrentOnboardPipeline,
    RecurrentOnboardSpec,
)
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval import evaluate
from asgard.methods import TrainConfig, build, preset, recurrent_ppo, train
from asgard.methods.training import PRESETS, RECURRENT_METHOD
from asgard.nets import Activation, ActorCriticConfig
from asgard.nets.recurrent_actor_critic import RecurrentActorCritic, RecurrentConfig, RecurrentState
from asgard.runner import OnPolicyRunner, RunConfig, latest_checkpoint, read_checkpoint
from asgard.tasks import MissionConfig
from asgard.utils.config import with_changes
from asgard.utils.seeding import seed_everything
from test_deploy import fly_onnx_beside_torch, needs_cc
from toy_envs import PointMassEnv

torch.set_num_threads(1)

N_ENVS = 16
HEADS = ActorCriticConfig(actor_hidden=(32, 32), critic_hidden=(32, 32), actor_input="custom", critic_input="custom")


def toy_ppo(memory: RecurrentConfig | None = None, n_envs: int = N_ENVS, **ppo: object) -> RecurrentPPO:
    env_dims = PointMassEnv(num_envs=1)
    ac = RecurrentActorCritic(env_dims.obs_dim, env_dims.priv_dim, env_dims.act_dim, HEADS,
                              memory or RecurrentConfig(hidden=16, bptt_steps=8))
    cfg = PPOConfig(**{"n_steps": 32, "n_epochs": 2, "num_minibatches": 4, "lr": 1e-3, **ppo})
    return RecurrentPPO(ac, cfg, num_envs=n_envs)


def collect(alg: RecurrentPPO, env: PointMassEnv, obs: np.ndarray, info: dict) -> tuple[np.ndarray, dict]:
    """One rollout, as the runner collects it."""
    for _ in range(alg.num_steps):
        out = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        obs, reward, term, trunc, info = env.step(out.clean, alg.defence, out.context)
        alg.process_env_step(reward, term, trunc, info)
    alg.compute_returns(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
    return obs, info


# ----------------------------------------------------------------------------- state resets
def test_the_rollout_state_is_zeroed_exactly_for_the_envs_whose_episode_ended():
    seed_everything(0)
    alg = toy_ppo(n_envs=6)
    obs = torch.randn(6, 2)
    for _ in range(3):  # a state that is not zero anywhere
        alg.act(obs)
        alg.process_env_step(torch.zeros(6), torch.zeros(6, dtype=torch.bool), torch.zeros(6, dtype=torch.bool), {})
    alg.act(obs)
    before = RecurrentState(*(t.clone() for t in alg.state))
    assert all(bool((t != 0).all()) for t in before), "every env's state is non-zero after four steps"
    term = torch.tensor([True, False, False, True, False, False])
    trunc = torch.tensor([False, False, True, False, False, False])
    info = {"final_obs": torch.randn(6, 2), "final_privileged": torch.zeros(6, 1)}
    alg.process_env_step(torch.zeros(6), term, trunc, info)
    done = term | trunc
    for name, now, was in zip(RecurrentState._fields, alg.state, before, strict=True):
        assert bool((now[done] == 0).all()), f"{name}: the finished envs {done.nonzero().flatten().tolist()} start at 0"
        assert torch.equal(now[~done], was[~done]), f"{name}: the other envs keep their state bit for bit"


def test_the_evaluator_controller_zeroes_exactly_the_masked_drones_and_then_acts_as_a_fresh_one():
    ctrl = RecurrentBatchController(random_pipeline())
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(5, 20)).astype(np.float32)
    for _ in range(4):
        ctrl.act(obs)
    h, c = ctrl.h.clone(), ctrl.c.clone()
    mask = np.array([False, True, False, False, True])
    ctrl.reset(mask)
    assert bool((ctrl.h[mask] == 0).all() and (ctrl.c[mask] == 0).all()), "the masked drones' h, c are zero"
    assert torch.equal(ctrl.h[~mask], h[~mask]) and torch.equal(ctrl.c[~mask], c[~mask]), "the others keep theirs"
    assert not torch.equal(h[mask], torch.zeros_like(h[mask])), "they were not zero before"
    fresh = RecurrentBatchController(ctrl.pipeline)
    new_obs = rng.normal(size=(5, 20)).astype(np.float32)
    got, want = ctrl.act(new_obs).clean, fresh.act(new_obs).clean
    assert np.array_equal(got[mask], want[mask]), "a reset drone acts as one that starts its first episode"
    assert not np.allclose(got[~mask], want[~mask]), "the others still remember their episode"


def test_under_the_evaluator_each_episode_starts_from_a_zero_state():
    """A controller evaluated again, its state left by the first evaluation, flies the same episodes."""
    env = EnvConfig(num_envs=3, mission=MissionConfig(fixed=("straight-then-right", "square")),
                    attack=AttackSamplerConfig(p_attack=0.0, presets=()))
    ctrl = RecurrentBatchController(random_pipeline())
    first = evaluate(ctrl, env, episodes=3, seed=4, max_steps=120)
    assert bool((ctrl.h != 0).any()), "the first evaluation leaves a state behind"
    again = evaluate(ctrl, env, episodes=3, seed=4, max_steps=120)
    assert [r.episode_return for r in again] == [r.episode_return for r in first], "each episode starts from zero"


# ----------------------------------------------------------------------------- the two forms agree
def test_the_sequence_forward_of_the_update_recomputes_the_rollouts_log_probs_and_values():
    seed_everything(1)
    env = PointMassEnv(num_envs=N_ENVS, max_steps=11, bound=1.5)  # episodes end inside chunks, some by crashing
    alg = toy_ppo()
    obs, info = env.reset(seed=1)
    obs, info = collect(alg, env, obs, info)
    alg.storage.clear()  # the second rollout starts from the state the first left (chunks from non-zero states)
    collect(alg, env, obs, info)
    st = alg.storage
    inner = st.dones.view(st.num_chunks, st.bptt_steps, N_ENVS)[:, :-1]
    assert bool(inner.any()), "some episode ends inside a chunk"
    assert bool((st.chunk_states[0][0] != 0).any()), "the rollout's first chunks start from carried states"
    n = 0
    with torch.no_grad():
        for batch in st.minibatches(alg.cfg.num_minibatches):
            mean, values = alg._minibatch_forward(batch)
            log_prob = alg.ac.log_prob(batch.actions, mean)
            assert torch.allclose(log_prob, batch.old_log_probs, atol=1e-5, rtol=0), \
                f"log-probs: max gap {(log_prob - batch.old_log_probs).abs().max():.2e}"
            assert torch.allclose(values, batch.old_values, atol=1e-5, rtol=0), \
                f"values: max gap {(values - batch.old_values).abs().max():.2e}"
            n += batch.old_values.numel()
            if batch.dones[:-1].any():  # without the resets the same chunks would not match
                _, unreset = alg.ac.sequences(batch.obs.view(batch.seq_len, -1, 2), RecurrentState(*batch.state),
                                              torch.zeros_like(batch.dones))
                assert not torch.allclose(unreset, batch.old_values, atol=1e-3), "the done masks matter"
    assert n == st.num_steps * N_ENVS, "the minibatches cover the rollout once"


def test_storage_refuses_chunks_that_do_not_fit_and_a_chunk_without_its_state():
    with pytest.raises(ConfigError, match="bptt_steps=5"):
        RecurrentStorage(32, 4, 2, 1, 1, [(1, 8)], bptt_steps=5)
    with pytest.raises(ConfigError, match="num_minibatches=16"):
        toy_ppo(num_minibatches=16, n_envs=6)  # 6 * 32 = 192 samples split into 16, but 6 envs x 4 chunks = 24
    st = RecurrentStorage(8, 2, 2, 1, 1, [(1, 3)], bptt_steps=4)
    z = torch.zeros(2)
    with pytest.raises(RuntimeError, match="begin_chunk"):
        st.add_policy_step(torch.zeros(2, 2), torch.zeros(2, 1), torch.zeros(2, 1), torch.zeros(2, 1), z, z)
    st.begin_chunk([torch.ones(2, 1, 3)])
    st.add_policy_step(torch.zeros(2, 2), torch.zeros(2, 1), torch.zeros(2, 1), torch.zeros(2, 1), z, z)
    with pytest.raises(RuntimeError, match="chunks start every 4 steps"):
        st.begin_chunk([torch.ones(2, 1, 3)])


# ----------------------------------------------------------------------------- learning, resume
def test_recurrent_ppo_raises_the_mean_return_on_the_point_mass_task(tmp_path: Path):
    """The point masses' wind is unobserved; within 25 iterations of 16 x 64 steps the mean episodic return rises
    from about -40 (random policy) by at least 20 and ends above -12 (as PPO's own test asks of the MLP)."""
    rows: list[dict[str, float]] = []
    seed_everything(0)
    env = PointMassEnv(num_envs=N_ENVS)
    ac = RecurrentActorCritic(env.obs_dim, env.priv_dim, env.act_dim, replace(HEADS, actor_hidden=(64, 64),
                              critic_hidden=(64, 64)), RecurrentConfig(hidden=32, bptt_steps=16))
    alg = RecurrentPPO(ac, PPOConfig(n_steps=64, n_epochs=5, num_minibatches=4, lr=1e-3, gamma=0.98), num_envs=N_ENVS)
    run = RunConfig(total_timesteps=64 * N_ENVS * 25, num_envs=N_ENVS, out_dir=str(tmp_path), progress=False,
                    tensorboard=False, checkpoint_every=0, save_git=False)
    OnPolicyRunner(env, alg, run, callbacks=(lambda r, row: rows.append(row),)).learn()
    first = rows[0]["train/episode_return"]
    last = statistics.mean(r["train/episode_return"] for r in rows[-3:])
    assert last >= first + 20.0, f"mean return should rise by >= 20: first {first:.1f}, last three {last:.1f}"
    assert last > -12.0, f"the trained policy should end above -12, got {last:.1f}"


def test_an_interrupted_and_resumed_run_ends_bit_identical(tmp_path: Path):
    def runner(out: Path, **kw: object) -> OnPolicyRunner:
        seed_everything(0)
        run = RunConfig(total_timesteps=32 * N_ENVS * 4, num_envs=N_ENVS, out_dir=str(out), progress=False,
                        tensorboard=False, checkpoint_every=1, save_git=False, **kw)
        return OnPolicyRunner(PointMassEnv(num_envs=N_ENVS, max_steps=13), toy_ppo(), run, callbacks=callbacks)

    def crash(r: OnPolicyRunner, row: dict) -> None:
        if r.iteration == 2:
            raise RuntimeError("simulated crash")

    callbacks: tuple = ()
    runner(tmp_path / "whole").learn()
    callbacks = (crash,)
    with pytest.raises(RuntimeError, match="simulated"):
        runner(tmp_path / "cut").learn()
    callbacks = ()
    runner(tmp_path / "cut", resume=True).learn()
    a, _ = read_checkpoint(latest_checkpoint(tmp_path / "whole" / "ppo_seed0" / "checkpoints"))
    b, _ = read_checkpoint(latest_checkpoint(tmp_path / "cut" / "ppo_seed0" / "checkpoints"))
    assert any(k.startswith("memory/") for k in a), "the rollout state is checkpointed"
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), "resumed = uninterrupted, bit for bit"


# ----------------------------------------------------------------------------- the preset
def test_recurrent_ppo_is_a_preset_with_an_lstm_and_no_privileged_information():
    cfg = recurrent_ppo()
    assert cfg == with_changes(TrainConfig(), PRESETS[RECURRENT_METHOD]) == preset(RECURRENT_METHOD)
    assert cfg.scenario == "attack-mix" and cfg.recurrent == RecurrentConfig()
    res = cfg.resolved()
    assert res.model.critic_input.value == "custom" and not res.model.normalize_privileged
    assert res.env.attack.presets, "trained under the attack mix"
    with pytest.raises(ConfigError, match="privileged_critic"):
        preset(RECURRENT_METHOD, privileged_critic=True)
    with pytest.raises(ConfigError, match="recurrent"):
        replace(TrainConfig(), recurrent=RecurrentConfig())  # baseline-rl with an LSTM config
    with pytest.raises(ConfigError, match="recurrent"):
        replace(cfg, recurrent=None)
    small = replace(cfg, run=RunConfig(num_envs=4), env=replace(cfg.env, num_envs=4)).resolved()
    _, alg, _ = build(small)
    assert isinstance(alg, RecurrentPPO) and alg.ac.priv_dim == 11, "x_t is stored for its shape, never read"
    assert alg.storage.bptt_steps == 32 and alg.defence is None, "BPTT chunks of 32 steps, no monitor"


def test_other_methods_keep_their_config_records(tmp_path: Path):
    """Baseline-RL's config.json has no ``recurrent`` entry: runs made before the field keep resuming."""
    import json

    cfg = preset("baseline-rl", timesteps=64, num_envs=2, out_dir=str(tmp_path), progress=False, tensorboard=False)
    cfg = replace(cfg, ppo=replace(cfg.ppo, n_steps=32, num_minibatches=2))
    run = train(cfg)
    assert "recurrent" not in json.loads((run / "config.json").read_text())["train"]


# ----------------------------------------------------------------------------- deployment
def random_pipeline(seed: int = 0, layers: int = 1) -> RecurrentOnboardPipeline:
    torch.manual_seed(seed)
    spec = RecurrentOnboardSpec(memory=RecurrentConfig(hidden=24, layers=layers), actor_hidden=(32, 32),
                                actor_activation=Activation.TANH)
    pipeline = RecurrentOnboardPipeline(spec)
    with torch.no_grad():
        for p in pipeline.actor.parameters():  # O(1) activations, unlike the orthogonal 0.01 output layer
            p.copy_(torch.randn_like(p) / p.shape[-1] ** 0.5 if p.ndim == 2 else torch.randn_like(p) * 0.1)
        pipeline.obs_normalizer.mean.copy_(torch.randn(20, dtype=torch.float64))
        pipeline.obs_normalizer.var.copy_(torch.rand(20, dtype=torch.float64) + 0.5)
    return pipeline


def test_onnx_step_equals_pytorch_over_a_whole_episode(tmp_path: Path):
    ctrl = RecurrentOnboardController(random_pipeline(), source="random")
    path = export_onnx(ctrl, tmp_path / "recurrent.onnx")
    import onnx

    onnx.checker.check_model(onnx.load(str(path)))
    ort = OnnxOnboard(path)
    assert [i.name for i in ort.session.get_inputs()] == ["state", "target_rel", "final", "attack_bias", "h", "c",
                                                          "prev_action"], "its state: h, c and the previous action"
    env = WaypointEnv(EnvConfig(num_envs=1, mission=MissionConfig(fixed=("square",)),
                                attack=AttackSamplerConfig(p_attack=0.0, presets=())))
    def ours() -> dict[str, np.ndarray]:
        return {"h": ctrl.hidden[0].numpy(), "c": ctrl.hidden[1].numpy(), "prev_action": ctrl.prev_action[None]}

    t, obs = fly_onnx_beside_torch(ctrl, ort, env, 600, ours, np.random.default_rng(0))
    assert t >= 200, f"the episode must run well past one BPTT chunk ({t + 1} steps)"
    ctrl.reset()
    ort.reset()
    s, g = obs[0, :12], obs[0, 12:15]
    assert np.abs(ctrl.step(s, g) - ort.step(s, g)).max() <= 1e-5, "both reset to the same zero state"


@needs_cc
def test_the_c_step_equals_pytorch_over_a_whole_episode(tmp_path: Path):
    """Recurrent PPO's exported C step (normaliser, a two-layer LSTM, actor) flies an episode beside the PyTorch
    controller."""
    from asgard.deploy import CompiledOnboard, export_c

    ctrl = RecurrentOnboardController(random_pipeline(layers=2), source="random")
    export_c(ctrl, tmp_path)
    compiled = CompiledOnboard(tmp_path)
    assert set(compiled.state) == {"h", "c", "prev_action"}, "its state: h, c and the previous action"
    assert compiled.hidden_shape == (2, 24)
    env = WaypointEnv(EnvConfig(num_envs=1, mission=MissionConfig(fixed=("square",)),
                                attack=AttackSamplerConfig(p_attack=0.0, presets=())))
    t, _ = fly_onnx_beside_torch(ctrl, compiled, env, 600, lambda: {
        "h": ctrl.hidden[0].transpose(0, 1).numpy(), "c": ctrl.hidden[1].transpose(0, 1).numpy(),
        "prev_action": ctrl.prev_action[None]}, np.random.default_rng(0))
    assert t >= 200, f"the episode must run well past one BPTT chunk ({t + 1} steps)"


def test_the_one_drone_controller_and_the_evaluator_fly_one_function():
    pipeline = random_pipeline(3)
    env = EnvConfig(num_envs=1, mission=MissionConfig(fixed=("square",)), attack=AttackSamplerConfig(p_attack=0.0,
                                                                                                       presets=()))
    seen: list[np.ndarray] = []
    evaluate(RecurrentBatchController(pipeline), env, episodes=1, seed=0, max_steps=150,
             on_step=lambda step, obs, info, rec: seen.append(info["clean_action"][0].copy()))
    one = RecurrentOnboardController(pipeline)
    flown = WaypointEnv(env)
    obs, _ = flown.reset(seed=0)
    for t, want in enumerate(seen):
        got = one.step(obs[0, :12], obs[0, 12:15], final=bool(obs[0, -1]))
        assert np.array_equal(got, want), f"step {t}: one drone {got} vs the evaluator {want}"
        obs, *_ = flown.step(got[None], None, None)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("recurrent")
    cfg = recurrent_ppo(timesteps=2 * 8 * 32, num_envs=8, out_dir=str(root), progress=False, tensorboard=False)
    cfg = replace(cfg, ppo=replace(cfg.ppo, n_steps=32, num_minibatches=4), recurrent=RecurrentConfig(bptt_steps=16))
    return train(cfg)


def test_the_deployed_pipeline_acts_as_the_trained_actor(tiny_run: Path):
    from asgard.methods.training import load_train_config

    cfg = load_train_config(tiny_run)
    ac = RecurrentActorCritic(20, 11, 4, cfg.model, cfg.recurrent)
    tensors, _ = read_checkpoint(latest_checkpoint(tiny_run / "checkpoints"))
    load_module_tensors(ac, tensors, "model/", "test")
    ac.eval()
    deployed = load_onboard(tiny_run).batched()
    env = WaypointEnv(replace(cfg.env, num_envs=4))
    obs, _ = env.reset(seed=2)
    state = ac.zero_state(4)
    deployed.reset(np.ones(4, dtype=bool))
    for t in range(60):
        with torch.no_grad():
            _, mean, _, state = ac.step(ac.normalize(torch.from_numpy(obs), torch.zeros(4, 11))[0], state)
        out = deployed.act(obs)
        assert np.allclose(out.clean, ac.bound(mean).numpy(), atol=1e-6), f"step {t}: deployed vs trained actor"
        obs, _, term, trunc, _ = env.step(out.clean, None, out.context)
        done = term | trunc
        state = state.reset(torch.from_numpy(done))
        deployed.reset(done)


def test_cli_trains_evaluates_flies_and_exports_a_recurrent_ppo_run(tmp_path: Path, tiny_run: Path):
    runner = CliRunner()
    res = runner.invoke(app, ["train", "recurrent-ppo", "--scenario", "attack-mix", "--timesteps", "256",
                              "--num-envs", "4", "--out", str(tmp_path), "--no-progress", "--set", "ppo.n_steps=64",
                              "--set", "ppo.num_minibatches=2", "--set", "recurrent.hidden=8"])
    assert res.exit_code == 0, res.output
    run = tmp_path / "recurrent-ppo_attack-mix_seed0"
    assert any((run / "checkpoints").glob("*.safetensors")), "a recurrent-ppo run"
    res = runner.invoke(app, ["eval", str(tiny_run), "--missions", "3", "--attack", "pitch"])
    assert res.exit_code == 0 and "success_rate" in res.output, res.output
    res = runner.invoke(app, ["export", str(tiny_run), "--onnx", str(tmp_path / "r.onnx"), "--artifact",
                              str(tmp_path / "art")])
    assert res.exit_code == 0 and "recurrent-ppo" in res.output, res.output
    assert (tmp_path / "r.onnx").is_file() and (tmp_path / "art" / "onboard.json").is_file(), "exported files"
    flights = []
    for source in (tiny_run, tmp_path / "art"):
        res = runner.invoke(app, ["fly", str(source), "--mission", "square", "--attack", "pitch", "--seconds", "3"])
        assert res.exit_code == 0 and "outcome" in res.output, res.output
        flights.append(res.output.split("\n", 1)[1])
    assert flights[0] == flights[1], "the run and its artifact fly the same flight"
