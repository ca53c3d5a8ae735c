"""The ASGARD and ARMOR teachers assembled from the shared PPO: loss routing and the monitor in the loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from asgard.attacks import AttackWindow
from asgard.errors import ConfigError
from asgard.methods import armor_teacher, asgard_teacher, build
from asgard.methods.teacher import TeacherConfig
from asgard.tasks import MissionConfig

torch.set_num_threads(1)


def small(cfg, tmp_path, window=None, n_steps=32):
    env = replace(cfg.env, num_envs=4, mission=MissionConfig(fixed=("straight-then-right",)), attack_window=window)
    run = replace(cfg.run, num_envs=4, out_dir=str(tmp_path), progress=False, tensorboard=False, total_timesteps=128)
    cfg = replace(cfg, env=env, run=run, ppo=replace(cfg.ppo, n_steps=n_steps, num_minibatches=2)).resolved()
    # the scenario's sampler is replaced by the explicit window (resolved() sets the sampler from the scenario)
    return build(replace(cfg, env=replace(cfg.env, attack_window=window)))


def collect(env, alg, steps):
    obs, info = env.reset(seed=0)
    obs_t, priv_t = torch.from_numpy(obs), torch.from_numpy(info["privileged"])
    infos = []
    for _ in range(steps):
        with torch.no_grad():
            out = alg.act(obs_t, priv_t)
        obs, r, term, trunc, info = env.step(out.clean, alg.defence, out.context)
        alg.process_env_step(r, term, trunc, info)
        obs_t, priv_t = torch.from_numpy(obs), torch.from_numpy(info["privileged"])
        infos.append(info)
    return infos


PITCH = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.2, duration_s=5.0)


def test_armor_executes_the_received_action(tmp_path):
    env, alg, _ = small(armor_teacher(), tmp_path, PITCH)
    assert alg.defence is None, "ARMOR has no monitor"
    infos = collect(env, alg, 20)
    for t, info in enumerate(infos):
        assert np.array_equal(info["executed_action"], info["received_action"]), f"step {t}: ARMOR changed the action"
    assert infos[-1]["attack_active"].all(), "the attack must be on"


def test_monitor_is_in_the_rollout_path(tmp_path):
    env, alg, _ = small(asgard_teacher(), tmp_path, PITCH, n_steps=60)
    monitor = alg.extra_modules["monitor"]
    monitor.forward = lambda latent, received, expected: torch.zeros_like(received)  # a monitor that says "stop"
    infos = collect(env, alg, 60)
    assert all(np.all(i["executed_action"] == 0.0) for i in infos), "the monitor's output must be what executes"
    speed = np.linalg.norm(env.state.vel, axis=1)
    assert np.all(speed < 0.02), f"a zero action must make the drone hover, speed {speed}"
    assert not np.all(infos[-1]["received_action"] == 0.0), "the received (attacked) action was not zero"


def test_untrained_monitor_passes_the_received_action(tmp_path):
    cfg = asgard_teacher()
    residual = replace(cfg, teacher=replace(cfg.teacher, monitor=replace(cfg.teacher.monitor, gated=False)))
    env, alg, _ = small(residual, tmp_path, PITCH)
    infos = collect(env, alg, 15)
    for info in infos:
        assert np.allclose(info["executed_action"], info["received_action"], atol=1e-6), "residual zero init"
    env, alg, _ = small(cfg, tmp_path / "gated", None)  # the default gated form, on clean steps
    for info in collect(env, alg, 15):
        moved = np.abs(info["executed_action"] - info["received_action"])
        # moved = g * |anchor - received|, g ~ sigmoid(-4) near the anchor; an untrained anchor within ~4 units
        assert np.all(moved <= 0.05 * (np.abs(info["received_action"]) + 4.0)), "gated: a near pass-through"


def test_expected_state_target_is_the_clean_next_state(tmp_path):
    cfg = asgard_teacher()  # the residual monitor: an untrained one passes actions exactly, so before the attack
    # the drone flies the clean action (the gated form's near pass-through would move it by its gate's 2 %)
    cfg = replace(cfg, teacher=replace(cfg.teacher, monitor=replace(cfg.teacher.monitor, gated=False)))
    env, alg, _ = small(cfg, tmp_path, PITCH)
    infos = collect(env, alg, 30)
    st = alg.storage
    clean = st.extras["clean_next_state"][:30].numpy()
    before = st.extras["state_before"][:30].numpy()
    assert np.allclose(before[1:], np.stack([i["state_before"] for i in infos[1:]])), "stored state at t"
    reached = before[1:]  # the state actually reached after step t is the state before step t + 1
    attacked = np.array([i["attack_active"] for i in infos[:-1]])
    gap = np.abs(clean[:-1] - reached)[attacked].max()
    assert gap > 1e-5, f"under attack the clean next state must differ from the reached one (gap {gap})"
    assert np.allclose(clean[:5], before[1:6], atol=1e-6), "before the attack the clean next state is the reached one"


def test_monitor_and_state_losses_leave_the_policy_alone(tmp_path):
    env, alg, _ = small(asgard_teacher(), tmp_path, PITCH, n_steps=32)
    collect(env, alg, 32)
    alg.compute_returns(torch.zeros(4, 20), torch.zeros(4, 11))
    batch = next(iter(alg.storage.minibatches(1)))
    head = alg.extra_modules["expected_state"]
    torch.nn.init.normal_(alg.extra_modules["monitor"].net[-1].weight, std=0.1)  # zero-init blocks all gradients
    for name in ("monitor", "monitor_synthetic", "expected_state"):
        alg.optimizer.zero_grad(set_to_none=True)
        terms = alg.aux_losses[0](batch)
        terms[name].backward()
        touched = [n for n, p in alg.ac.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0]
        spared = [n for n in touched if not n.startswith("actor_features.")]  # the encoder E is shared
        assert not spared, f"the {name} loss changed policy/critic parameters {spared[:3]}"
        enc_touched = [n for n in touched if n.startswith("actor_features.")]
        if name == "expected_state":
            assert not enc_touched, "the expected-state loss must not bend the latent"
        else:
            assert enc_touched, f"the {name} loss trains the encoder end to end"
            assert all(p.grad is None or p.grad.abs().sum() == 0 for p in head.parameters()), f"{name} spares F"
    own = alg.extra_modules["monitor"]
    alg.optimizer.zero_grad(set_to_none=True)
    terms = alg.aux_losses[0](batch)
    terms["monitor"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in own.parameters()), "monitor loss trains M"
    alg.optimizer.zero_grad(set_to_none=True)
    terms = alg.aux_losses[0](batch)
    terms["vae_recon"].backward()
    enc = alg.ac.actor_features
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in enc.parameters()), "VAE loss trains E"
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in alg.ac.actor.parameters()), "VAE loss spares pi"


@pytest.mark.parametrize("factory", [asgard_teacher, armor_teacher])
def test_teacher_trains_and_logs_every_term(factory, tmp_path):
    env, alg, runner = small(factory(), tmp_path, PITCH)
    row = runner.learn()
    want = ["loss/vae_recon", "loss/vae_kl", "loss/attack_ce", "diag/attack_acc"]
    if factory is asgard_teacher:
        want += ["loss/expected_state", "loss/monitor", "diag/monitor_restore_ratio", "diag/monitor_passthrough_err",
                 "diag/monitor_clean_correction_gain"]
    missing = [k for k in want if k not in row]
    assert not missing, f"{factory.__name__}: metrics missing {missing}"


def test_the_teacher_monitor_loss_is_of_the_configured_kind(tmp_path):
    cfg = asgard_teacher()
    env, alg, _ = small(replace(cfg, teacher=replace(cfg.teacher, monitor_loss="l1")), tmp_path, PITCH, n_steps=32)
    collect(env, alg, 32)
    batch = next(iter(alg.storage.minibatches(1)))
    torch.nn.init.normal_(alg.extra_modules["monitor"].net[-1].weight, std=0.1)
    losses = alg.aux_losses[0]
    with torch.no_grad():
        latent = alg.ac.actor_features(batch.obs, batch.privileged)
        pred = losses.monitor(latent, batch.extras["received_action"], losses.head(latent))
        got = losses(batch)["monitor"]
    want = cfg.teacher.monitor_weight * (pred - batch.clean_actions).abs().mean()
    assert float(got) == pytest.approx(float(want), rel=1e-5), "the weighted mean absolute error"


def test_a_gated_teachers_anchor_learns_the_clean_action_and_its_gate_only_from_the_monitor_loss(tmp_path):
    cfg = asgard_teacher()
    cfg = replace(cfg, teacher=replace(cfg.teacher, monitor=replace(cfg.teacher.monitor, gated=True)))
    env, alg, _ = small(cfg, tmp_path, PITCH, n_steps=32)
    collect(env, alg, 32)
    batch = next(iter(alg.storage.minibatches(1)))
    monitor, losses = alg.extra_modules["monitor"], alg.aux_losses[0]
    terms = losses(batch)
    assert {"monitor_anchor", "monitor_synthetic_anchor"} <= set(terms), sorted(terms)
    with torch.no_grad():
        latent = alg.ac.actor_features(batch.obs, batch.privileged)
        anchor = monitor.anchor(latent, losses.head(latent))
    want = cfg.teacher.monitor_weight * (anchor - batch.clean_actions).pow(2).mean()
    assert float(terms["monitor_anchor"]) == pytest.approx(float(want), rel=1e-5), "weighted MSE to the clean action"
    alg.optimizer.zero_grad(set_to_none=True)
    terms["monitor_anchor"].backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in monitor.gate.parameters()), \
        "the anchor loss must not train the gate"
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in monitor.net.parameters()), "it trains the anchor"
    alg.optimizer.zero_grad(set_to_none=True)
    losses(batch)["monitor"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in monitor.gate.parameters()), \
        "the monitor loss trains the gate"


def test_an_unknown_monitor_loss_is_refused():
    with pytest.raises(ConfigError, match=r"monitor_loss='huber' is not allowed; choose one of \['mse', 'l1'\]"):
        TeacherConfig(monitor_loss="huber")


def test_synthetic_attacks_stay_inside_the_training_scenario():
    from asgard.attacks import get_preset
    from asgard.methods.teacher import SyntheticAttacks

    syn = SyntheticAttacks((get_preset("pitch"),), seed=0)
    priv, bias = syn.sample(2000)
    assert torch.all(bias[:, 1:] == 0), "a pitch-only scenario attacks only the pitch channel"
    assert bias[:, 0].abs().max() <= 4.0 and bias[:, 0].abs().max() > 3.5, "pitch biases span +-4"
    assert torch.equal(priv[:, :4], bias) and torch.all(priv[:, 4] == 1), "x_t carries the bias, active"
    assert torch.all(priv[:, 5] <= priv[:, 6]) and torch.all(priv[:, 6] <= 90.0), "elapsed <= duration <= 90 s"
    assert torch.all(priv[:, 7:] == torch.tensor([1.0, 0, 0, 0])), "target-channel mask"


def test_policy_invariance_trains_actor_and_encoder_and_falls(tmp_path):
    env, alg, _ = small(asgard_teacher(), tmp_path, PITCH, n_steps=32)
    collect(env, alg, 32)
    alg.compute_returns(torch.zeros(4, 20), torch.zeros(4, 11))
    batch = next(iter(alg.storage.minibatches(1)))
    losses = alg.aux_losses[0]
    alg.optimizer.zero_grad(set_to_none=True)
    losses(batch)["policy_invariance"].backward()
    touched = {n.split(".")[0] for n, p in alg.ac.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert touched == {"actor", "actor_features"}, f"invariance must train the actor and E only, touched {touched}"
    torch.nn.init.normal_(alg.ac.actor[-1].weight, std=1.0)  # a policy that reacts strongly to x_t
    params = list(alg.ac.actor.parameters()) + list(alg.ac.actor_features.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    first = None
    for _ in range(60):
        losses.synthetic.generator.manual_seed(0)  # the same synthetic attacks every step: a fixed batch
        loss = losses(batch)["policy_invariance"]
        first = float(loss) if first is None else first
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    assert float(loss) < 0.1 * first, f"invariance loss {first:.4g} -> {float(loss):.4g}"
