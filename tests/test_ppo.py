"""PPO pieces: GAE and the clipped loss against hand-computed numbers, the normaliser against NumPy, the
actor-critic's inputs and distribution, and the hooks (aux losses, action filter, extras)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from asgard.algos import PPO, Batch, PPOConfig, RolloutStorage, RunningNormalizer, compute_gae
from asgard.algos.losses import clipped_surrogate, value_loss
from asgard.defences import DefenceContext
from asgard.errors import ConfigError
from asgard.nets import ActorCritic, ActorCriticConfig, InputGroup, gaussian_entropy, gaussian_log_prob
from asgard.utils import seed_everything
from asgard.utils.config import from_plain
from toy_envs import PointMassEnv

torch.set_num_threads(1)

# ---------------------------------------------------------------- GAE by hand
GAMMA, LAM = 0.9, 0.8
# env 0 terminates at t=1; env 1 is truncated at t=2 with V(final_obs) = 10.
REWARDS = [[1.0, 1.0], [2.0, 1.0], [3.0, 1.0], [4.0, 1.0]]
VALUES = [[0.5, 1.0], [1.0, 2.0], [1.5, 3.0], [2.0, 4.0]]
TERMINATED = [[False, False], [True, False], [False, False], [False, False]]
TRUNCATED = [[False, False], [False, False], [False, True], [False, False]]
LAST_VALUES = [3.0, 5.0]
V_FINAL_OBS_ENV1 = 10.0
# Worked out from delta_t = r_t + g V_{t+1} (1 - d_t) - V_t, A_t = delta_t + g l (1 - d_t) A_{t+1}, g l = 0.72:
# env 0: A3 = 4 + .9*3 - 2 = 4.7;  A2 = 3 + .9*2 - 1.5 + .72*4.7 = 6.684;  A1 = 2 - 1 = 1.0 (terminated);
#        A0 = 1 + .9*1 - .5 + .72*1.0 = 2.12
# env 1: r2 becomes 1 + .9*10 = 10 (time-limit bootstrap).  A3 = 1 + .9*5 - 4 = 1.5;  A2 = 10 - 3 = 7.0;
#        A1 = 1 + .9*3 - 2 + .72*7 = 6.74;  A0 = 1 + .9*2 - 1 + .72*6.74 = 6.6528
EXPECTED_ADV = [[2.12, 6.6528], [1.0, 6.74], [6.684, 7.0], [4.7, 1.5]]
EXPECTED_RET = [[2.62, 7.6528], [2.0, 8.74], [8.184, 10.0], [6.7, 5.5]]


def test_gae_matches_hand_computed_values_with_termination_and_truncation() -> None:
    rewards = torch.tensor(REWARDS, dtype=torch.float64)
    rewards[2, 1] += GAMMA * V_FINAL_OBS_ENV1  # the bootstrap PPO adds on a truncated step
    dones = torch.tensor(TERMINATED) | torch.tensor(TRUNCATED)
    adv, ret = compute_gae(
        rewards, torch.tensor(VALUES, dtype=torch.float64), dones, torch.tensor(LAST_VALUES, dtype=torch.float64),
        GAMMA, LAM,
    )
    assert torch.allclose(adv, torch.tensor(EXPECTED_ADV, dtype=torch.float64), atol=1e-12), f"advantages {adv}"
    assert torch.allclose(ret, torch.tensor(EXPECTED_RET, dtype=torch.float64), atol=1e-12), f"returns {ret}"


def test_storage_adds_truncation_bootstrap_but_not_termination_bootstrap() -> None:
    st = RolloutStorage(4, 2, obs_dim=1, priv_dim=0, act_dim=1)
    for t in range(4):
        st.add_policy_step(
            torch.zeros(2, 1), torch.zeros(2, 0), torch.zeros(2, 1), torch.zeros(2, 1), torch.zeros(2),
            torch.tensor(VALUES[t]),
        )
        term, trunc = torch.tensor(TERMINATED[t]), torch.tensor(TRUNCATED[t])
        boot = torch.where(trunc & ~term, GAMMA * V_FINAL_OBS_ENV1, 0.0)
        st.add_env_step(torch.tensor(REWARDS[t]), term, trunc, boot)
    assert st.full, "storage should be full after num_steps steps"
    assert st.time_outs[2, 1] and st.time_outs.sum() == 1, f"time-limit flags wrong: {st.time_outs}"
    assert st.dones[1, 0] and st.dones[2, 1] and st.dones.sum() == 2, f"done flags wrong: {st.dones}"
    st.compute_returns(torch.tensor(LAST_VALUES), GAMMA, LAM, normalize_advantage=False)
    assert torch.allclose(st.advantages, torch.tensor(EXPECTED_ADV), atol=1e-5), f"advantages {st.advantages}"
    assert torch.allclose(st.returns, torch.tensor(EXPECTED_RET), atol=1e-5), f"returns {st.returns}"


def _make_ppo(num_envs: int = 4, seed: int = 0, ac_cfg: ActorCriticConfig | None = None, **kw) -> PPO:
    seed_everything(seed)
    ac = ActorCritic(2, 1, 1, ac_cfg or ActorCriticConfig(critic_input="obs+privileged"))
    ppo_kw = {k: kw.pop(k) for k in list(kw) if k in PPOConfig.__dataclass_fields__}
    cfg = PPOConfig(**{"n_steps": 8, "num_minibatches": 2, "n_epochs": 2, **ppo_kw})
    return PPO(ac, cfg, num_envs=num_envs, **kw)


def test_process_env_step_bootstraps_from_value_of_final_obs_only_on_pure_truncation() -> None:
    ppo = _make_ppo(num_envs=3, gamma=0.9)
    obs = torch.randn(3, 2)
    priv = torch.randn(3, 1)
    ppo.act(obs, priv)
    final_obs = np.array([[5.0, 1.0], [0.3, -0.2], [2.0, 2.0]], dtype=np.float32)
    final_priv = np.array([[0.1], [0.4], [-0.3]], dtype=np.float32)
    reward = np.array([1.0, 2.0, 3.0], dtype=np.float32)
    terminated = np.array([False, False, True])
    truncated = np.array([False, True, True])  # env 1: time limit; env 2: crashed at the time limit
    ppo.process_env_step(reward, terminated, truncated, {"final_obs": final_obs, "final_privileged": final_priv})
    with torch.no_grad():
        fo, fp = ppo.ac.normalize(torch.from_numpy(final_obs), torch.from_numpy(final_priv))
        v = ppo.ac.value(fo, fp)
    expected = torch.tensor([1.0, 2.0 + 0.9 * float(v[1]), 3.0])
    assert torch.allclose(ppo.storage.rewards[0], expected), f"rewards {ppo.storage.rewards[0]} != {expected}"
    assert ppo.storage.time_outs[0].tolist() == [False, True, False], "only the pure truncation is a time-out"
    assert ppo.storage.dones[0].tolist() == [False, True, True], "both kinds of end are dones"


# ---------------------------------------------------------------- losses by hand
def test_clipped_surrogate_matches_hand_computation() -> None:
    ratios = torch.tensor([0.5, 1.0, 1.5, 1.1], dtype=torch.float64)
    log_probs = torch.log(ratios).requires_grad_(True)
    old = torch.zeros(4, dtype=torch.float64)
    adv = torch.tensor([1.0, -1.0, 2.0, -2.0], dtype=torch.float64)
    loss, clip_frac, kl = clipped_surrogate(log_probs, old, adv, clip=0.2)
    # min(r A, clip(r) A): 0.5 (unclipped), -1, min(3.0, 2.4) = 2.4 (clipped), min(-2.2, -2.2) = -2.2
    assert math.isclose(loss.item(), -(0.5 - 1.0 + 2.4 - 2.2) / 4, rel_tol=1e-12), f"loss {loss.item()}"
    assert math.isclose(float(clip_frac), 0.5, rel_tol=1e-12), f"clip fraction {float(clip_frac)}"
    # k3 KL: mean((r - 1) - log r) = (0.193147 + 0 + 0.094535 + 0.004690) / 4
    expected_kl = ((-0.5 - math.log(0.5)) + 0.0 + (0.5 - math.log(1.5)) + (0.1 - math.log(1.1))) / 4
    assert math.isclose(float(kl), expected_kl, rel_tol=1e-12), f"approx KL {float(kl)} != {expected_kl}"
    loss.backward()
    # d/d logp of -mean(r A) is -r A / 4 where the unclipped term is the minimum, 0 where the clip is active.
    expected_grad = torch.tensor([-0.125, 0.25, 0.0, 0.55], dtype=torch.float64)
    assert torch.allclose(log_probs.grad, expected_grad), f"gradient {log_probs.grad} != {expected_grad}"


def test_value_loss_with_and_without_clipping_matches_hand_computation() -> None:
    values, old, returns = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 2.0]), torch.tensor([1.5, 0.0])
    # unclipped errors 0.25, 4; clipped values [0.5, 2.0] give errors 1.0, 4 -> max = [1.0, 4]
    assert math.isclose(float(value_loss(values, old, returns, None)), 2.125), "plain MSE should be 2.125"
    assert math.isclose(float(value_loss(values, old, returns, 0.5)), 2.5), "clipped value loss should be 2.5"


# ---------------------------------------------------------------- normaliser
def test_normalizer_matches_numpy_over_a_stream_of_batches() -> None:
    rng = np.random.default_rng(3)
    batches = [rng.normal(loc=[3.0, -2.0, 0.5], scale=[0.1, 5.0, 1.0], size=(n, 3)) for n in (1, 7, 64, 3, 200)]
    norm = RunningNormalizer(3, clip=None)
    for b in batches:
        norm.update(torch.from_numpy(b).float())
    allx = np.concatenate([b.astype(np.float32).astype(np.float64) for b in batches])
    assert np.allclose(norm.mean.numpy(), allx.mean(axis=0), rtol=1e-10, atol=1e-10), "running mean != numpy mean"
    assert np.allclose(norm.var.numpy(), allx.var(axis=0), rtol=1e-9, atol=1e-12), "running var != numpy var"
    assert float(norm.count) == len(allx), "count should be the number of samples seen"
    x = torch.from_numpy(allx[:5]).float()
    expected = (allx[:5] - allx.mean(axis=0)) / np.sqrt(allx.var(axis=0) + 1e-8)
    assert np.allclose(norm(x).numpy(), expected, atol=1e-5), "normalised output != (x - mean) / std"
    clipped = RunningNormalizer(3, clip=0.5)
    clipped.load_state_dict(norm.state_dict())
    assert float(clipped(x).abs().max()) <= 0.5, "clip should bound the normalised values"
    names = set(norm.state_dict())
    assert names == {"mean", "var", "count"}, f"normaliser state should be tensors mean/var/count, got {names}"


def test_disabled_normalizer_is_identity_and_keeps_its_keys() -> None:
    norm = RunningNormalizer(2, enabled=False)
    x = torch.randn(5, 2)
    norm.update(x)
    assert torch.equal(norm(x), x), "a disabled normaliser must return its input"
    assert float(norm.count) == 0, "a disabled normaliser must not update"
    assert set(norm.state_dict()) == {"mean", "var", "count"}, "keys must not depend on enabled"


# ---------------------------------------------------------------- actor-critic
def test_gaussian_log_prob_and_entropy_match_torch_distributions() -> None:
    mean, log_std = torch.randn(6, 4), torch.randn(4) * 0.3
    x = torch.randn(6, 4) * 2
    ref = torch.distributions.Normal(mean, log_std.exp())
    assert torch.allclose(gaussian_log_prob(x, mean, log_std), ref.log_prob(x).sum(-1), atol=1e-5), "log-prob"
    assert torch.allclose(gaussian_entropy(log_std), ref.entropy()[0].sum(), atol=1e-5), "entropy"


def test_privileged_info_reaches_the_critic_only() -> None:
    seed_everything(0)
    ac = ActorCritic(3, 2, 4, ActorCriticConfig(critic_input="obs+privileged"))
    obs = torch.randn(5, 3)
    p1, p2 = torch.randn(5, 2), torch.randn(5, 2)
    with torch.no_grad():
        m1, v1 = ac.mean_and_value(obs, p1)
        m2, v2 = ac.mean_and_value(obs, p2)
    assert torch.equal(m1, m2), "the actor must not depend on privileged info"
    assert not torch.allclose(v1, v2), "the critic must depend on privileged info"
    with pytest.raises(ConfigError, match="priv_dim=0"):
        ActorCritic(3, 0, 4, ActorCriticConfig(critic_input="obs+privileged"))


def test_deterministic_action_is_clipped_mean_and_does_not_update_statistics() -> None:
    seed_everything(0)
    ac = ActorCritic(3, 0, 2, ActorCriticConfig(init_log_std=0.0))
    with torch.no_grad():
        ac.actor[-1].bias.fill_(3.0)  # push the mean outside [-1, 1]
    obs = torch.randn(4, 3) * 5
    a1, a2 = ac.act_inference(obs), ac.act_inference(obs)
    assert torch.equal(a1, a2), "the evaluation action must be deterministic"
    assert float(a1.max()) == 1.0, "the evaluation action must be clipped to 1"
    assert float(ac.obs_normalizer.count) == 0, "act_inference must not update the normaliser"


def test_custom_features_module_feeds_the_actor_and_is_trained() -> None:
    class Encoder(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.out_dim = 3
            self.net = nn.Linear(2 + 1, 3)

        def forward(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
            return torch.tanh(self.net(torch.cat((obs, privileged), -1)))

    enc = Encoder()
    ac_cfg = ActorCriticConfig(actor_input=InputGroup.CUSTOM, critic_input="custom")
    seed_everything(0)
    ac = ActorCritic(2, 1, 1, ac_cfg, actor_features=enc, critic_features=enc)
    assert ac.actor[0].in_features == 3, "the actor must read the encoder's out_dim features"
    ppo = PPO(ac, PPOConfig(n_steps=8, num_minibatches=2, n_epochs=1, lr=1e-2), num_envs=4)
    before = enc.net.weight.detach().clone()
    _collect(ppo, PointMassEnv(num_envs=4, seed=1))
    ppo.update()
    assert not torch.equal(before, enc.net.weight), "the PPO loss must train the features module"
    with pytest.raises(ConfigError, match="custom"):
        ActorCritic(2, 1, 1, ActorCriticConfig(), actor_features=enc)
    with pytest.raises(ConfigError, match="custom"):
        ActorCritic(2, 1, 1, ActorCriticConfig(actor_input="custom"))


# ---------------------------------------------------------------- hooks
def _collect(ppo: PPO, env: PointMassEnv) -> None:
    obs, info = env.reset(seed=123)
    for _ in range(ppo.num_steps):
        out = ppo.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        obs, r, term, trunc, info = env.step(out.clean, ppo.defence, out.context)
        ppo.process_env_step(r, term, trunc, info)
    ppo.compute_returns(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))


def test_aux_loss_changes_only_the_parameters_it_should() -> None:
    head = nn.Linear(2, 1)

    def aux(batch: Batch) -> dict[str, torch.Tensor]:
        # regress the (detached) first observation entry from the observation: touches only the head
        return {"head": (head(batch.obs).squeeze(-1) - batch.obs[:, 0].detach()).square().mean()}

    plain = _make_ppo(seed=0)
    seed_everything(7)
    head_before = {k: v.clone() for k, v in head.state_dict().items()}
    hooked = _make_ppo(seed=0, aux_losses=[aux], extra_modules={"head": head})
    metrics = {}
    for name, ppo in (("plain", plain), ("hooked", hooked)):
        seed_everything(1)
        _collect(ppo, PointMassEnv(num_envs=4, seed=1))
        metrics[name] = ppo.update()
    assert "loss/head" in metrics["hooked"], f"aux term must be logged, got {sorted(metrics['hooked'])}"
    for (name, p_plain), p_hooked in zip(plain.ac.named_parameters(), hooked.ac.parameters(), strict=True):
        assert torch.equal(p_plain, p_hooked), f"actor-critic parameter {name} changed because of the aux loss"
    for k, v in head.state_dict().items():
        assert not torch.equal(v, head_before[k]), f"aux module parameter {k} should have been trained"
    tensors, _ = hooked.save()
    assert "extra/head.weight" in tensors, "extra modules must be saved with the model"


def test_extra_module_sharing_parameters_with_the_actor_critic_is_refused() -> None:
    seed_everything(0)
    ac = ActorCritic(2, 1, 1)
    with pytest.raises(ConfigError, match="shares"):
        PPO(ac, PPOConfig(n_steps=8, num_minibatches=2), num_envs=4, extra_modules={"actor": ac.actor})


class _Halve:
    """A toy defence: executed = -0.5 * received; counts its resets."""

    def __init__(self) -> None:
        self.resets: list[np.ndarray] = []
        self.contexts: list[DefenceContext] = []

    def reset(self, mask: np.ndarray) -> None:
        self.resets.append(np.asarray(mask).copy())

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        self.contexts.append(context)
        return -0.5 * received


def test_defence_changes_the_executed_action_but_ppo_stores_the_clean_sample_and_its_log_prob() -> None:
    env_kw = {"num_envs": 4, "seed": 5}
    plain = _make_ppo(seed=0)
    defended = _make_ppo(seed=0, defence=_Halve())
    executed, clean = {}, {}
    for name, ppo in (("plain", plain), ("defended", defended)):
        seed_everything(11)
        env = PointMassEnv(**env_kw)
        obs, info = env.reset(seed=3)
        out = ppo.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        clean[name] = out.clean
        step = env.step(out.clean, ppo.defence, out.context)
        executed[name] = step[4]["executed_action"]
        ppo.process_env_step(*step[1:])
    st_p, st_d = plain.storage, defended.storage
    assert torch.equal(st_p.actions[0], st_d.actions[0]), "stored raw actions must be the policy's own sample"
    assert torch.equal(st_p.log_probs[0], st_d.log_probs[0]), "stored log-probs must be the policy's own"
    bounded = st_d.actions[0].clamp(-1, 1)
    assert torch.equal(torch.from_numpy(clean["defended"]), bounded), "the clean action is the clipped sample"
    assert torch.equal(st_d.clean_actions[0], bounded), "the storage keeps the clean action"
    assert np.allclose(executed["defended"], -0.5 * bounded.numpy()), "the env executes the defence's output"
    assert np.allclose(executed["plain"], bounded.numpy()), "without a defence the clean action executes"
    ctx = defended.defence.contexts[0]
    with torch.no_grad():
        features = defended.ac.actor_features(st_d.obs[0], st_d.privileged[0])
    assert torch.equal(ctx.latent, features), "the defence reads the actor's features of this step"
    with torch.no_grad():
        mean = defended.ac.action_mean(st_d.obs[0], st_d.privileged[0])
        lp = defended.ac.log_prob(st_d.actions[0], mean)
    assert torch.allclose(lp, st_d.log_probs[0]), "stored log-prob must be that of the stored raw action"


def test_ppo_resets_its_defence_exactly_where_episodes_end() -> None:
    ppo = _make_ppo(seed=0, defence=_Halve())
    env = PointMassEnv(num_envs=4, seed=1, max_steps=3)
    seed_everything(0)
    _collect(ppo, env)
    assert len(ppo.defence.resets) == ppo.num_steps // 3, "one reset per time limit (every 3 steps)"
    assert all(m.all() for m in ppo.defence.resets), "all four envs hit the time limit together"


def test_extra_field_missing_from_filter_and_info_is_an_error() -> None:
    ppo = _make_ppo(extras={"clean_next_state": 2})
    ppo.act(torch.zeros(4, 2), torch.zeros(4, 1))
    with pytest.raises(ConfigError, match="clean_next_state"):
        ppo.process_env_step(np.zeros(4), np.zeros(4, bool), np.zeros(4, bool), {})
    ppo.storage.clear()
    ppo.act(torch.zeros(4, 2), torch.zeros(4, 1))
    ppo.process_env_step(np.zeros(4), np.zeros(4, bool), np.zeros(4, bool), {"clean_next_state": np.ones((4, 2))})
    assert torch.equal(ppo.storage.extras["clean_next_state"][0], torch.ones(4, 2)), "info extras must be stored"


# ---------------------------------------------------------------- update, schedule, config
def test_update_reports_namespaced_metrics_and_linear_lr_schedule() -> None:
    ppo = _make_ppo(lr=1e-3, lr_schedule="linear")
    ppo.set_progress(0.25)
    _collect(ppo, PointMassEnv(num_envs=4, seed=2))
    m = ppo.update()
    for key in ("loss/policy", "loss/value", "loss/entropy", "train/approx_kl", "train/clip_frac", "train/lr"):
        assert key in m and math.isfinite(m[key]), f"metric {key} missing or not finite in {m}"
    assert math.isclose(m["train/lr"], 1e-3 * 0.75), f"linear schedule: lr {m['train/lr']} != 0.75e-3"
    assert ppo.storage.step == 0, "update must clear the storage"
    assert m["train/grad_steps"] == 2 * 2, "n_epochs * num_minibatches gradient steps"


def test_target_kl_stops_the_epochs_early() -> None:
    ppo = _make_ppo(lr=0.05, n_epochs=10, target_kl=1e-9)
    _collect(ppo, PointMassEnv(num_envs=4, seed=2))
    m = ppo.update()
    assert m["train/grad_steps"] == 1, f"with a tiny target KL only the first step (ratio 1) is applied: {m}"
    assert m["train/epochs"] == 0, "no epoch completes"


@pytest.mark.parametrize(
    ("field", "value"),
    [("lr", 0.0), ("clip", -0.1), ("n_steps", 0), ("n_epochs", 1.5), ("gamma", 1.1), ("gae_lambda", -0.1),
     ("lr_schedule", "cosine"), ("value_clip", 0.0), ("target_kl", -1.0), ("entropy_coef", -0.01)],
)
def test_ppo_config_rejects_invalid_values(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=field):
        PPOConfig(**{field: value})


def test_ppo_config_rejects_unknown_keys_and_indivisible_minibatches() -> None:
    with pytest.raises(ConfigError, match="lerning_rate"):
        from_plain(PPOConfig, {"lerning_rate": 1e-3})
    with pytest.raises(ConfigError, match="divisible"):
        PPO(ActorCritic(2, 0, 1), PPOConfig(n_steps=5, num_minibatches=4), num_envs=3)
    with pytest.raises(ConfigError, match="activation"):
        ActorCriticConfig(activation="sigmoid")


def test_reward_scaler_divides_by_the_std_of_discounted_returns() -> None:
    from asgard.algos.normalizer import RewardScaler

    gamma = 0.9
    scaler = RewardScaler(num_envs=2, gamma=gamma)
    rewards = torch.tensor([[1.0, 2.0], [3.0, -1.0], [0.5, 0.0]])
    dones = torch.tensor([[False, False], [False, True], [False, False]])
    outs = [scaler(r, d) for r, d in zip(rewards, dones, strict=True)]
    # discounted returns by hand: env0 1, 3.9, 4.01; env1 2, 0.8, then reset -> 0.0
    seen = np.array([1.0, 2.0, 1 * 0.9 + 3, 2 * 0.9 - 1, 3.9 * 0.9 + 0.5, 0.0])
    std = np.sqrt(seen.var() + 1e-8)
    assert np.allclose(outs[-1].numpy(), np.array([0.5, 0.0]) / std, rtol=1e-5), "last step scaled by the return std"
    assert scaler.returns.tolist() == pytest.approx([4.01, 0.0]), "returns reset where an episode ended"
