"""The student phase: the LSTM student encoder (window vs stateful), on-policy distillation from a frozen teacher,
the refusal to distil without a matching teacher, and the student run directory (metrics, checkpoints, resume)."""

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
from asgard.nets import CURRENT_DIM, HISTORY_LEN, HistoryBuffer, StudentEncoder, StudentEncoderConfig, push_history
from asgard.runner import latest_checkpoint, read_checkpoint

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
def test_stateful_stepping_equals_the_window_over_an_episodes_first_80_steps():
    enc = random_encoder()
    g = torch.Generator().manual_seed(1)
    entries = torch.randn(2, HISTORY_LEN + 5, 16, generator=g) * 3
    currents = torch.randn(2, HISTORY_LEN + 5, CURRENT_DIM, generator=g)
    history, length = torch.zeros(2, HISTORY_LEN, 16), torch.zeros(2, dtype=torch.int64)
    hidden = None
    with torch.no_grad():
        for t in range(HISTORY_LEN):
            history, length = push_history(history, length, entries[:, t])
            win = enc.forward_window(history, currents[:, t], length)
            st, hidden = enc.step(entries[:, t], currents[:, t], hidden)
            for name, a, b in zip(win._fields, win, st, strict=True):
                err = float((a - b).abs().max())
                assert err <= 1e-6, f"step {t}: windowed and stateful {name} differ by {err}"
        assert int(length[0]) == HISTORY_LEN, "the window is full after 80 pushes"
        history, length = push_history(history, length, entries[:, HISTORY_LEN])
        win = enc.forward_window(history, currents[:, HISTORY_LEN], length)
        full = enc.forward_window(history, currents[:, HISTORY_LEN])
        hidden = None  # the slid window is the stateful form restarted at its oldest entry
        for t in range(1, HISTORY_LEN + 1):
            st, hidden = enc.step(entries[:, t], currents[:, t], hidden)
    assert torch.equal(history[:, -1], entries[:, HISTORY_LEN]) and torch.equal(history[:, 0], entries[:, 1]), \
        "a full window slides: oldest entry dropped, newest last"
    assert torch.allclose(win.mu, full.mu, atol=1e-7), "a full window needs no length"
    assert float((win.mu - st.mu).abs().max()) <= 1e-6, "a slid window is exactly the last 80 steps"


def test_padding_of_a_young_window_never_reaches_the_latent():
    enc = random_encoder()
    hist = torch.randn(1, HISTORY_LEN, 16)
    cur = torch.randn(1, CURRENT_DIM)
    length = torch.tensor([7])
    other = hist.clone()
    other[:, 7:] = torch.randn(1, HISTORY_LEN - 7, 16) * 100
    with torch.no_grad():
        a, b = enc.forward_window(hist, cur, length), enc.forward_window(other, cur, length)
    assert torch.equal(a.mu, b.mu), "entries after the valid length must not change the latent"


@pytest.mark.parametrize("shape", [(2, 79, 16), (2, 81, 16), (2, 80, 15), (80, 16)])
def test_a_history_of_the_wrong_shape_is_a_clear_config_error(shape):
    enc = random_encoder()
    with pytest.raises(ConfigError, match=r"history has shape .*expected \(B, 80, 16\)"):
        enc.forward_window(torch.zeros(shape), torch.zeros(2, CURRENT_DIM))


def test_wrong_current_or_length_is_a_config_error():
    enc = random_encoder()
    with pytest.raises(ConfigError, match="current has shape"):
        enc.forward_window(torch.zeros(2, 80, 16), torch.zeros(2, 6))
    with pytest.raises(ConfigError, match=r"length must lie in 1\.\.80"):
        enc.forward_window(torch.zeros(2, 80, 16), torch.zeros(2, CURRENT_DIM), torch.tensor([0, 3]))


def test_history_buffer_pairs_states_with_the_previous_received_action_and_resets_by_mask():
    buf = HistoryBuffer(3)
    s0, s1 = torch.randn(3, 12), torch.randn(3, 12)
    buf.push(s0)
    assert torch.equal(buf.history[:, 0, 12:], torch.zeros(3, 4)), "an episode's first entry has no received action"
    received = np.arange(12, dtype=np.float64).reshape(3, 4)
    buf.record_received(received)
    buf.push(s1)
    assert torch.equal(buf.history[:, 1, :12], s1), "entry 1 holds the new state"
    assert torch.equal(buf.history[:, 1, 12:], torch.from_numpy(received).float()), "...and the received action"
    assert buf.length.tolist() == [2, 2, 2], "two valid entries"
    buf.reset(np.array([False, True, False]))
    assert buf.length.tolist() == [2, 0, 2], "only env 1 is reset"
    assert float(buf.history[1].abs().sum()) == 0.0 and float(buf.prev_received[1].abs().sum()) == 0.0, "zeroed"
    assert torch.equal(buf.history[0, 1, :12], s1[0]), "other envs keep their windows"


# ----------------------------------------------------------------------------- distillation
def test_distillation_lowers_the_feature_loss_on_a_fixed_dataset(teachers, tmp_path):
    cfg = tiny_student_config(teachers["asgard-teacher"], tmp_path).resolved()
    cfg = replace(cfg, distill=DistillConfig(n_steps=48, n_epochs=1, num_minibatches=2, lr=3e-3))
    env, alg, _ = build_student(cfg)
    collect(env, alg, 48)
    data = alg.storage.flat()  # collected once; every fit below sees the same windows and labels
    before = alg.evaluate(data)
    for _ in range(20):
        alg.fit(data)
    after = alg.evaluate(data)
    for key in ("feat", "diag/feat_mu"):  # the sampled latent's L_feat, and the deployed mean latent's
        assert after[key] < 0.7 * before[key], f"{key}: {before[key]:.4g} -> {after[key]:.4g}"
    assert after["total"] < before["total"], f"the weighted loss must fall: {before['total']} -> {after['total']}"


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
    data = alg.storage.flat()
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
    data = alg.storage.flat()
    with torch.no_grad():
        latent = alg.student.forward_window(data["history"], data["current"], data["length"]).mu
        pred = alg.hooks[0].monitor(latent, data["received"], alg.teacher.head(latent))
        got = alg.loss_terms(data)["monitor"]
    assert float(got) == pytest.approx(float((pred - data["monitor_target"]).abs().mean()), rel=1e-5)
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
    data = alg.storage.flat()
    n = data["clean_action"].shape[0]
    state = alg.hooks[0].synthetic.generator.get_state()
    priv_raw, bias = alg.hooks[0].synthetic.sample(n)
    assert bool((bias.abs().sum(-1) > 0).all()), "every row carries a bias"
    alg.hooks[0].synthetic.generator.set_state(state)
    latent = alg.student.forward_window(data["history"], data["current"], data["length"]).mu.detach()
    received = data["clean_action"] + bias
    with torch.no_grad():
        l_syn = m.actor_features(data["teacher_obs"], m.priv_normalizer(priv_raw))
        want = ((alg.hooks[0].monitor(latent, received, t.head(latent))
                 - t.monitor(l_syn, received, t.head(l_syn))) ** 2).mean()
        got = alg.hooks[0]._synthetic_loss(data, latent)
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
    diff = [k for k in ta if k.startswith(("student/", "monitor/", "buffer/")) and not torch.equal(ta[k], tb[k])]
    assert not diff, f"resume must continue bit for bit; differing tensors {diff[:4]}"
