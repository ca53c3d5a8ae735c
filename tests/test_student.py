"""The student phase: the LSTM student encoder (stateful steps vs truncated BPTT over stored sequences), on-policy
distillation from a frozen teacher, the refusal to distil without a matching teacher, and the student run directory
(metrics, checkpoints, resume)."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from asgard.algos import OnPolicyAlgorithm
from asgard.algos.distill import Distillation, DistillConfig
from asgard.algos.distill_storage import DistillRollout
from asgard.attacks import AttackWindow
from asgard.errors import ConfigError
from asgard.methods import armor_teacher, asgard_teacher, baseline_rl, train
from asgard.methods.student import (
    StudentConfig,
    armor_student,
    asgard_student,
    build_student,
    load_student_config,
    train_student,
)
from asgard.nets import CURRENT_DIM, StudentEncoder, StudentEncoderConfig, StudentMemory
from asgard.nets.student import sequence_index
from asgard.runner import latest_checkpoint, read_checkpoint
from asgard.tasks.missions import Mission

torch.set_num_threads(1)

PITCH = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.3, duration_s=30.0)


# ----------------------------------------------------------------------------- helpers (also used by test_deploy)
def tiny_teacher(out_dir: Path, method: str = "asgard-teacher") -> Path:
    """A teacher run trained for two tiny PPO iterations (seconds), for wiring tests."""
    factory = {"asgard-teacher": asgard_teacher, "armor-teacher": armor_teacher, "baseline-rl": baseline_rl}[method]
    cfg = factory(seed=0, timesteps=8 * 32 * 2, num_envs=8, out_dir=str(out_dir), progress=False, tensorboard=False,
                  save_git=False)
    cfg = replace(cfg, ppo=replace(cfg.ppo, n_steps=32, num_minibatches=2, n_epochs=1))
    return train(cfg)


def tiny_student_config(teacher: Path, out_dir: Path, method: str = "asgard-student", iterations: int = 1,
                        **run_fields) -> StudentConfig:
    factory = asgard_student if method == "asgard-student" else armor_student
    cfg = factory(teacher, timesteps=4 * 16 * iterations, num_envs=4, out_dir=str(out_dir), progress=False,
                  tensorboard=False, save_git=False, **run_fields)
    return replace(cfg, distill=DistillConfig(n_steps=16, n_epochs=2, num_minibatches=2))


def collect(env, alg, steps: int, seed: int = 0) -> list[dict]:
    """Drive the env with the distillation algorithm the way the runner does."""
    obs, info = env.reset(seed=seed)
    infos = []
    for _ in range(steps):
        out = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        obs, r, term, trunc, info = env.step(out.clean, alg.defence, out.context)
        alg.process_env_step(r, term, trunc, info)
        infos.append(info)
    return infos


@pytest.fixture(scope="module")
def teachers(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("teachers")
    return {m: tiny_teacher(root, m) for m in ("asgard-teacher", "armor-teacher", "baseline-rl")}


def random_encoder(seed: int = 0) -> StudentEncoder:
    torch.manual_seed(seed)
    enc = StudentEncoder(StudentEncoderConfig(lstm_hidden=16, head_hidden=(16,)))
    enc.set_observation_stats(torch.randn(20), torch.rand(20) + 0.5)
    return enc.eval()


# ----------------------------------------------------------------------------- encoder
def test_tbptt_over_stored_sequences_equals_stepping_from_the_stored_state_with_resets():
    enc = random_encoder()
    g = torch.Generator().manual_seed(1)
    t, n = 50, 4
    entries = torch.randn(t, n, 16, generator=g) * 3
    currents = torch.randn(t, n, CURRENT_DIM, generator=g)
    dones = torch.zeros(t, n, dtype=torch.bool)
    dones[9, 1] = dones[30, 1] = dones[0, 2] = dones[t - 2, 3] = True  # two ends, an end at the first and last steps
    h0 = (torch.randn(n, 1, 16, generator=g), torch.randn(n, 1, 16, generator=g))
    with torch.no_grad():
        want, hidden = [], h0
        for k in range(t):
            out, hidden = enc.step(entries[k], currents[k], hidden)
            want.append(out)
            keep = (~dones[k]).float()[:, None, None]  # the owner zeroes finished envs' state
            hidden = (hidden[0] * keep, hidden[1] * keep)
        got = enc.forward_sequences(entries, currents, h0, dones)
    for name, a, b in zip(got._fields, got, (torch.stack([getattr(w, f) for w in want]) for f in got._fields),
                          strict=True):
        err = float((a - b.reshape(t * n, -1)).abs().max())
        assert err <= 1e-5, f"{name}: the TBPTT forward and the stepped rollout differ by {err}"
    with torch.no_grad():
        from_zero = enc.forward_sequences(entries, currents, enc.zero_hidden(n), dones).mu.view(t, n, -1)
    assert float((from_zero[0] - got.mu.view(t, n, -1)[0]).abs().max()) > 1e-3, "the stored initial state matters"
    assert torch.allclose(from_zero[1:, 2], got.mu.view(t, n, -1)[1:, 2], atol=1e-6), \
        "after an episode end a sequence starts from zeros, whatever the stored state"


def test_sequence_index_splits_each_env_at_its_episode_ends():
    dones = torch.tensor([[False, True], [True, False], [False, False], [True, True]])  # (T=4, N=2)
    idx = sequence_index(dones)
    assert idx.count == 4 and idx.max_len == 3, "env 0: steps 0-1, 2-3; env 1: step 0, steps 1-3"
    assert idx.seq.tolist() == [0, 0, 1, 1, 2, 3, 3, 3] and idx.pos.tolist() == [0, 1, 0, 1, 0, 0, 1, 2]
    assert idx.first.tolist() == [0, 2]


def test_wrong_shapes_are_config_errors_naming_what_is_expected():
    enc = random_encoder()
    with pytest.raises(ConfigError, match=r"entry has shape \(2, 15\); expected \(B, 16\)"):
        enc.step(torch.zeros(2, 15), torch.zeros(2, CURRENT_DIM), enc.zero_hidden(2))
    with pytest.raises(ConfigError, match="current has shape"):
        enc.step(torch.zeros(2, 16), torch.zeros(2, 6), enc.zero_hidden(2))
    with pytest.raises(ConfigError, match=r"hidden has shapes .*lstm_hidden"):
        enc.step(torch.zeros(2, 16), torch.zeros(2, CURRENT_DIM), enc.zero_hidden(3))
    with pytest.raises(ConfigError, match=r"dones \(4, 2\) must be"):
        enc.forward_sequences(torch.zeros(5, 2, 16), torch.zeros(5, 2, CURRENT_DIM), enc.zero_hidden(2),
                              torch.zeros(4, 2, dtype=torch.bool))
    with pytest.raises(ConfigError, match=r"StudentMemory\.reset: mask has shape"):
        StudentMemory(3, enc.cfg).reset(np.ones(2, dtype=bool))


def test_memory_pairs_states_with_the_previous_received_action_and_resets_exactly_the_masked_envs():
    mem = StudentMemory(4, StudentEncoderConfig())
    s0 = torch.randn(4, 12)
    assert torch.equal(mem.entry(s0)[:, 12:], torch.zeros(4, 4)), "an episode's first entry has no received action"
    received = np.arange(16, dtype=np.float64).reshape(4, 4)
    mem.record_received(received)
    entry = mem.entry(s0)
    assert torch.equal(entry[:, :12], s0) and torch.equal(entry[:, 12:], torch.from_numpy(received).float())
    mem.hidden = (torch.randn(4, 1, 48), torch.randn(4, 1, 48))
    before = mem.tensors("")
    mask = np.array([False, True, False, True])
    mem.reset(mask)
    after = mem.tensors("")
    for name, value in after.items():
        assert float(value[mask].abs().sum()) == 0.0, f"{name}: the finished envs are zeroed"
        assert torch.equal(value[~mask], before[name][~mask]), f"{name}: the other envs are untouched"
    mem.h[0] = float("nan")
    mem.reset(np.array([True, False, False, False]))
    assert not bool(mem.h.isnan().any()), "a reset clears a NaN state too"


# ----------------------------------------------------------------------------- distillation
def test_distillation_lowers_the_feature_loss_on_a_fixed_dataset(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    cfg = replace(cfg, distill=DistillConfig(n_steps=48, n_epochs=1, num_minibatches=2, lr=3e-3))
    env, alg, _ = build_student(cfg)
    collect(env, alg, 48)
    data = alg.storage.rollout()  # collected once; every fit below sees the same sequences and labels
    before = alg.evaluate(data)
    for _ in range(20):
        alg.fit(data)
    after = alg.evaluate(data)
    for key in ("feat", "diag/feat_mu"):  # the sampled latent's L_feat, and the deployed mean latent's
        assert after[key] < 0.7 * before[key], f"{key}: {before[key]:.4g} -> {after[key]:.4g}"
    assert after["total"] < before["total"], f"the weighted loss must fall: {before['total']} -> {after['total']}"


SHORT = Mission("short", (0.0, 0.0, 1.0), ((0.6, 0.0, 1.0),))
"""2.4 s nominal: with a time limit of 1x that and no margin every episode ends within 72 control steps."""


def test_the_tbptt_forward_recomputes_every_latent_the_stateful_rollout_computed(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    task = replace(cfg.env.task, time_limit_factor=1.0, time_limit_margin_s=0.0)
    short = replace(cfg.env, missions=(SHORT,), task=task,
                    attack_window=AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.3,
                                               duration_s=0.5))
    cfg = replace(cfg, env=short, distill=replace(cfg.distill, n_steps=80))
    env, alg, _ = build_student(cfg)
    obs, info = env.reset(seed=0)

    def rollout(obs, info):
        latents = []
        for _ in range(80):
            out = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
            latents.append(out.context.latent)
            obs, r, term, trunc, info = env.step(out.clean, alg.defence, out.context)
            alg.process_env_step(r, term, trunc, info)
        return obs, info, torch.stack(latents)  # (T, N, 15)

    obs, info, _ = rollout(obs, info)
    alg.update()  # the second rollout starts from the state carried over, and runs the updated weights
    obs, info, latents = rollout(obs, info)
    data = alg.storage.rollout()
    done = data.steps["done"]
    assert bool(done[:-1].any()), "an episode must end inside the rollout"
    assert bool((data.hidden[0].abs().sum((1, 2)) > 0).any()), "envs start it from a carried, nonzero state"
    n = alg.num_envs
    with torch.no_grad():
        mu = alg.student_output(data).mu.view(80, n, -1)
        part = alg.student_output(data.envs(torch.tensor([2, 0]))).mu.view(80, 2, -1)
        from_zero = alg.student_output(DistillRollout(data.steps, alg.student.zero_hidden(n))).mu.view(80, n, -1)
    err = float((mu - latents).abs().max())
    assert err <= 1e-5, f"TBPTT from the stored initial states vs the rollout: {err}"
    assert float((part - latents[:, [2, 0]]).abs().max()) <= 1e-5, "a minibatch of envs computes the same"
    assert float((from_zero[0] - latents[0]).abs().max()) > 1e-4, "the stored initial state is what makes it equal"


def test_an_episode_end_zeroes_exactly_the_finished_envs_student_state(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    env, alg, _ = build_student(cfg)
    collect(env, alg, 5)
    obs, info = env.reset(seed=1)
    out = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
    obs, r, term, trunc, info = env.step(out.clean, alg.defence, out.context)
    before = alg.memory.tensors("")
    assert all(float(v[i].abs().sum()) > 0 for v in before.values() for i in range(4)), "every env has a live state"
    trunc = np.array([False, True, False, True])
    alg.process_env_step(r, np.zeros(4, dtype=bool), trunc, info)
    after = alg.memory.tensors("")
    assert float(after["h"][trunc].abs().sum()) == 0.0 and float(after["c"][trunc].abs().sum()) == 0.0, "zeroed"
    assert float(after["prev_received"][trunc].abs().sum()) == 0.0, "the next entry's action too"
    assert torch.equal(after["h"][~trunc], before["h"][~trunc]) and torch.equal(after["c"][~trunc], before["c"][~trunc])
    assert torch.equal(after["prev_received"][~trunc], torch.from_numpy(info["received_action"][~trunc]).float()), \
        "the other envs keep their state and record this step's received action"
    with pytest.raises(ConfigError, match=r"DistillConfig.num_minibatches=5 exceeds num_envs=4.*allowed: 1..4"):
        Distillation(alg.teacher, alg.student, DistillConfig(num_minibatches=5), num_envs=4)


@pytest.mark.parametrize("method", ["asgard-student", "armor-student"])
def test_the_teacher_is_bit_identical_after_student_updates(teachers, tmp_path, method):
    teacher_run = teachers["asgard-teacher" if method == "asgard-student" else "armor-teacher"]
    cfg = tiny_student_config(teacher_run, tmp_path, method).resolved()
    env, alg, _ = build_student(cfg)
    assert isinstance(alg, OnPolicyAlgorithm), "distillation implements the runner's algorithm protocol"
    frozen = {f"{name}.{k}": v.clone() for name, m in alg.teacher.modules().items() for k, v in m.state_dict().items()}
    student_before = {k: v.clone() for k, v in alg.student.state_dict().items()}
    for _ in range(2):
        collect(env, alg, cfg.distill.n_steps)
        alg.update()
    after = {f"{name}.{k}": v for name, m in alg.teacher.modules().items() for k, v in m.state_dict().items()}
    changed = [k for k in frozen if not torch.equal(frozen[k], after[k])]
    assert not changed, f"teacher tensors changed: {changed[:5]}"
    opt_ids = {id(p) for g in alg.optimizer.param_groups for p in g["params"]}
    teacher_ids = {id(p) for m in alg.teacher.modules().values() for p in m.parameters()}
    assert not opt_ids & teacher_ids, "no teacher parameter may be in the student's optimiser"
    moved = [k for k, v in alg.student.state_dict().items() if not torch.equal(v, student_before[k])]
    assert moved, "the student itself must have been updated"


def test_student_monitor_target_is_the_teacher_monitor_on_the_same_received_action(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    cfg = replace(cfg, env=replace(cfg.env, attack_window=PITCH))
    env, alg, _ = build_student(cfg)
    infos = collect(env, alg, 16)
    d = alg.storage.data
    bias = torch.from_numpy(np.stack([i["attack_bias"] for i in infos])).float()  # (T, N, 4)
    assert bool((bias[..., 0] == -3.0).any()), "the pitch attack must be on in the collected steps"
    assert torch.allclose(d["received"], d["clean_action"] + bias, atol=1e-6), "student received = a_s + b_t"
    t = alg.teacher
    l_bar = d["teacher_latent"].reshape(-1, 15)
    with torch.no_grad():
        received = d["received"].reshape(-1, 4)
        want = t.monitor(l_bar, received, t.head(l_bar))
    assert torch.allclose(d["monitor_target"].reshape(-1, 4), want, atol=1e-6), \
        "the target is the teacher monitor's correction of what the student monitor received (a_s + b_t)"


def test_monitor_loss_trains_only_the_student_monitor(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    env, alg, _ = build_student(cfg)
    collect(env, alg, 16)
    data = alg.storage.rollout()
    for name, module, should in (("monitor", alg.student, False), ("monitor", alg.hooks[0].monitor, True),
                                 ("monitor_synthetic", alg.student, False),
                                 ("monitor_synthetic", alg.hooks[0].monitor, True),
                                 ("feat", alg.student, True), ("act", alg.student, True)):
        alg.optimizer.zero_grad(set_to_none=True)
        alg.loss_terms(data)[name].backward()
        touched = any(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in module.parameters())
        assert touched == should, f"the {name} loss {'must' if should else 'must not'} train {type(module).__name__}"


def test_the_student_monitor_loss_is_of_the_configured_kind(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    cfg = replace(cfg, distill=replace(cfg.distill, monitor_loss="l1"))
    env, alg, _ = build_student(cfg)
    collect(env, alg, 16)
    data = alg.storage.rollout()
    flat = data.flat()
    with torch.no_grad():
        latent = alg.student_output(data).mu
        pred = alg.hooks[0].monitor(latent, flat["received"], alg.teacher.head(latent))
        got = alg.loss_terms(data)["monitor"]
    assert float(got) == pytest.approx(float((pred - flat["monitor_target"]).abs().mean()), rel=1e-5)
    with pytest.raises(ConfigError, match=r"DistillConfig.monitor_loss='huber' is not allowed"):
        replace(cfg.distill, monitor_loss="huber")


def test_synthetic_monitor_loss_regresses_the_teacher_monitor_on_a_synthetic_attack_and_falls(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    env, alg, _ = build_student(cfg)
    assert alg.hooks[0].synthetic is not None, "an ASGARD student under the attack mix trains on synthetic attacks"
    obs, info = env.reset(seed=0)
    privs = []
    for _ in range(16):
        privs.append(torch.from_numpy(info["privileged"]).float())
        out = alg.act(torch.from_numpy(obs), privs[-1])
        obs, r, term, trunc, info = env.step(out.clean, alg.defence, out.context)
        alg.process_env_step(r, term, trunc, info)
    d, m, t = alg.storage.data, alg.teacher.model, alg.teacher
    with torch.no_grad():  # the stored o_t re-encodes to the stored teacher latent with the real x_t
        l_real = m.actor_features(d["teacher_obs"].reshape(-1, 20), m.priv_normalizer(torch.cat(privs)))
    assert torch.allclose(l_real, d["teacher_latent"].reshape(-1, 15), atol=1e-5)
    data = alg.storage.rollout()
    flat = data.flat()
    n = flat["clean_action"].shape[0]
    state = alg.hooks[0].synthetic.generator.get_state()
    priv_raw, bias = alg.hooks[0].synthetic.sample(n)
    assert bool((bias.abs().sum(-1) > 0).all()), "every row carries a bias"
    alg.hooks[0].synthetic.generator.set_state(state)
    latent = alg.student_output(data).mu.detach()
    received = flat["clean_action"] + bias
    with torch.no_grad():
        l_syn = m.actor_features(flat["teacher_obs"], m.priv_normalizer(priv_raw))
        want = ((alg.hooks[0].monitor(latent, received, t.head(latent))
                 - t.monitor(l_syn, received, t.head(l_syn))) ** 2).mean()
        got = alg.hooks[0]._synthetic_loss(flat, latent)
    assert torch.allclose(got, want, atol=1e-6)

    def synthetic_loss() -> float:  # on the same synthetic draw every time
        alg.hooks[0].synthetic.generator.set_state(state)
        return alg.evaluate(data)["monitor_synthetic"]

    before = synthetic_loss()
    for _ in range(15):
        alg.fit(data)
    assert synthetic_loss() < 0.5 * before


def test_no_synthetic_attacks_without_a_monitor_or_attacks(teachers, tmp_path):
    _, armor, _ = build_student(tiny_student_config(teachers["armor-teacher"], tmp_path / "a", "armor-student")
                                .resolved())
    assert armor.hooks == [] and armor.defence is None and "teacher_obs" not in armor.storage.data, "no monitor"
    nominal = replace(tiny_student_config(teachers["asgard-teacher"], tmp_path / "n"), scenario="nominal")
    _, alg, _ = build_student(nominal.resolved())
    assert alg.hooks[0].synthetic is None, "a nominal distillation has no attacks to synthesise"
    off = tiny_student_config(teachers["asgard-teacher"], tmp_path / "o")
    off = replace(off, distill=replace(off.distill, monitor_synthetic_weight=0.0))
    _, alg, _ = build_student(off.resolved())
    assert alg.hooks[0].synthetic is None and "teacher_obs" not in alg.storage.data, "weight 0 turns the loss off"
    with pytest.raises(ConfigError, match="monitor_synthetic_weight"):
        DistillConfig(monitor_synthetic_weight=-1.0)


def test_distillation_refuses_to_run_without_a_matching_teacher(teachers, tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        asgard_student(tmp_path / "nowhere").resolved()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"no config\.json"):
        asgard_student(tmp_path / "empty").resolved()
    with pytest.raises(ConfigError, match="baseline-rl run, not a teacher"):
        asgard_student(teachers["baseline-rl"]).resolved()
    with pytest.raises(ConfigError, match="asgard-student distils from an asgard-teacher run"):
        asgard_student(teachers["armor-teacher"]).resolved()
    with pytest.raises(ConfigError, match="armor-student distils from an armor-teacher run"):
        armor_student(teachers["asgard-teacher"]).resolved()
    with pytest.raises(ConfigError, match="teacher is empty"):
        StudentConfig(method="asgard-student", teacher="")
    with pytest.raises(ConfigError, match="needs a trained teacher"):
        Distillation(None, StudentEncoder(), num_envs=2)
    student_run = train_student(tiny_student_config(teachers["asgard-teacher"], tmp_path))
    with pytest.raises(ConfigError, match="is a student run"):
        asgard_student(student_run).resolved()


def test_student_run_directory_metrics_and_exact_resume(teachers, tmp_path):
    teacher = teachers["asgard-teacher"]
    straight = train_student(tiny_student_config(teacher, tmp_path / "a", iterations=2))
    cfg = load_student_config(straight)
    assert cfg.method == "asgard-student" and cfg.teacher == str(teacher), "config.json: method and teacher run"
    assert cfg.env.attack.presets == ("pitch", "roll", "thrust", "gain", "all"), "the teacher's attack scenario"
    saved = json.loads((straight / "config.json").read_text())
    assert saved["teacher"]["method"] == "asgard-teacher" and "train" in saved["teacher"], "teacher recorded"
    with open(straight / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    want = ["timesteps", "train/episode_return", "episode/success", "loss/feat", "loss/act", "loss/attack_ce",
            "loss/kl", "loss/monitor", "loss/total"]
    missing = [k for k in want if k not in rows[0]]
    assert not missing and len(rows) == 2, f"metrics.csv misses {missing} or has {len(rows)} rows"
    _, _, broken = build_student(tiny_student_config(teacher, tmp_path / "b", iterations=2,
                                                     checkpoint_every=1).resolved())

    def crash(runner, row):
        if runner.iteration == 1:
            raise KeyboardInterrupt("simulated interruption after iteration 1")

    broken.callbacks.append(crash)
    with pytest.raises(KeyboardInterrupt):
        broken.learn()
    resumed = train_student(tiny_student_config(teacher, tmp_path / "b", iterations=2, checkpoint_every=1,
                                                resume=True))
    ta, ma = read_checkpoint(latest_checkpoint(straight / "checkpoints"))
    tb, mb = read_checkpoint(latest_checkpoint(resumed / "checkpoints"))
    assert ma["iteration"] == mb["iteration"] == 2, "both runs end after two iterations"
    assert any(k.startswith("memory/") for k in ta), "the checkpoint keeps the student's recurrent state"
    kept = ("student/", "monitor/", "memory/", "optim/")
    diff = [k for k in ta if k.startswith(kept) and not torch.equal(ta[k], tb[k])]
    assert not diff, f"resume must continue bit for bit; differing tensors {diff[:4]}"


def test_a_linear_learning_rate_schedule_falls_to_a_quarter_over_four_iterations(teachers, tmp_path):
    """DistillConfig.lr_schedule = linear: iteration k of 4 steps with lr (1 - k/4), the Adam groups
    hold it, and the schedule is in the run's config."""
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path / "lin", iterations=4)
    cfg = replace(cfg, distill=replace(cfg.distill, lr=2e-3, lr_schedule="linear"))
    run = train_student(cfg)
    with open(run / "metrics.csv", newline="") as f:
        lrs = [float(r["train/lr"]) for r in csv.DictReader(f)]
    assert lrs == pytest.approx([2e-3, 1.5e-3, 1e-3, 5e-4], rel=1e-9), lrs
    assert load_student_config(run).distill.lr_schedule.value == "linear"
    env, alg, _ = build_student(replace(cfg, run=replace(cfg.run, out_dir=str(tmp_path / "x"))).resolved())
    collect(env, alg, 16)
    alg.set_progress(0.75)
    alg.update()
    assert [g["lr"] for g in alg.optimizer.param_groups] == pytest.approx([5e-4]), "Adam stepped at the schedule's lr"
    with pytest.raises(ConfigError, match="lr_schedule"):
        DistillConfig(lr_schedule="cosine")
