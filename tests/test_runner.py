"""The on-policy runner: learning on the toy task, seeding, run directory, checkpoints and exact resume."""

from __future__ import annotations

import csv
import json
import math
import random
import statistics
from pathlib import Path

import numpy as np
import pytest
import torch

from asgard.algos import PPO, PPOConfig
from asgard.errors import ConfigError
from asgard.nets import ActorCritic, ActorCriticConfig
from asgard.runner import (
    OnPolicyRunner,
    RunConfig,
    git_info,
    latest_checkpoint,
    load_model_weights,
    read_checkpoint,
    write_checkpoint,
)
from asgard.runner.checkpoint import flatten_env_state, unflatten_env_state
from asgard.utils import capture_rng_state, restore_rng_state, seed_everything
from asgard.utils.config import from_plain
from toy_envs import PointMassEnv, StatelessPointMassEnv

torch.set_num_threads(1)

N_ENVS, N_STEPS = 16, 32
ITERATIONS = 6


class SimulatedCrashError(RuntimeError):
    """Raised by a callback to simulate an interrupted run."""


def crash_after(iteration: int):
    def cb(runner: OnPolicyRunner, row: dict[str, float]) -> None:
        if runner.iteration == iteration:
            raise SimulatedCrashError(f"simulated crash after iteration {iteration}")

    return cb


def build(
    out_dir: Path,
    *,
    seed: int = 0,
    model_seed: int | None = None,
    env: object | None = None,
    ppo_kw: dict | None = None,
    hidden: tuple[int, ...] = (32, 32),
    callbacks: tuple = (),
    **run_kw: object,
) -> OnPolicyRunner:
    """A small PPO run on the point-mass task; the model is initialised from ``model_seed`` (default ``seed``)."""
    seed_everything(seed if model_seed is None else model_seed)
    env = env or PointMassEnv(num_envs=N_ENVS)
    ac_cfg = ActorCriticConfig(actor_hidden=hidden, critic_hidden=hidden, critic_input="obs+privileged")
    ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, ac_cfg)
    ppo_cfg = PPOConfig(
        **{"n_steps": N_STEPS, "n_epochs": 3, "num_minibatches": 4, "lr": 1e-3, "lr_schedule": "linear",
           **(ppo_kw or {})}
    )
    ppo = PPO(ac, ppo_cfg, num_envs=N_ENVS)
    run_cfg = RunConfig(
        **{"seed": seed, "total_timesteps": N_STEPS * N_ENVS * ITERATIONS, "num_envs": N_ENVS,
           "out_dir": str(out_dir), "progress": False, "tensorboard": False, "checkpoint_every": 2, **run_kw}
    )
    return OnPolicyRunner(env, ppo, run_cfg, configs={"model": ac_cfg}, callbacks=callbacks)


def final_state(runner: OnPolicyRunner) -> tuple[dict[str, torch.Tensor], dict]:
    path = latest_checkpoint(runner.checkpoint_dir)
    assert path is not None, f"no checkpoint in {runner.checkpoint_dir}"
    return read_checkpoint(path)


def read_csv(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv", newline="") as f:
        return list(csv.DictReader(f))


def assert_same_tensors(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], what: str) -> None:
    assert a.keys() == b.keys(), f"{what}: different keys {sorted(set(a) ^ set(b))}"
    for k in a:
        assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), f"{what}: tensor {k} differs"


# ---------------------------------------------------------------- learning
def test_ppo_raises_the_mean_return_on_the_point_mass_task(tmp_path: Path) -> None:
    """Within 25 iterations of 16 x 64 steps (about 2 s), the mean episodic return rises from about -40
    (random policy) by at least 20 and ends above -12."""
    rows: list[dict[str, float]] = []
    runner = build(
        tmp_path, seed=0, ppo_kw={"n_steps": 64, "n_epochs": 5, "lr_schedule": "constant", "gamma": 0.98},
        hidden=(64, 64), total_timesteps=64 * N_ENVS * 25, checkpoint_every=0,
        callbacks=(lambda r, row: rows.append(row),),
    )
    runner.learn()
    first = rows[0]["train/episode_return"]
    last = statistics.mean(r["train/episode_return"] for r in rows[-3:])
    assert last >= first + 20.0, f"mean return should rise by >= 20: first {first:.1f}, last three {last:.1f}"
    assert last > -12.0, f"the trained policy should end above -12, got {last:.1f}"


# ---------------------------------------------------------------- seeding
def test_seed_everything_and_rng_capture_restore_reproduce_draws() -> None:
    def draws() -> tuple:
        return random.random(), float(np.random.rand()), float(torch.rand(()))

    seed_everything(42)
    a = draws()
    seed_everything(42)
    assert draws() == a, "the same seed must give the same draws from random, numpy and torch"
    state = capture_rng_state()
    b = draws()
    restore_rng_state(state)
    assert draws() == b, "restoring a captured state must replay the same draws"
    with pytest.raises(ConfigError, match="seed"):
        seed_everything(-1)


def test_two_runs_with_the_same_seed_are_bit_identical(tmp_path: Path) -> None:
    r1 = build(tmp_path / "a", seed=3)
    r1.learn()
    r2 = build(tmp_path / "b", seed=3)
    r2.learn()
    t1, m1 = final_state(r1)
    t2, _ = final_state(r2)
    assert_same_tensors(t1, t2, "same-seed runs")
    rows1, rows2 = read_csv(r1.run_dir), read_csv(r2.run_dir)
    for key in ("train/episode_return", "loss/policy", "loss/value"):
        assert [r[key] for r in rows1] == [r[key] for r in rows2], f"{key} differs between same-seed runs"
    r3 = build(tmp_path / "c", seed=4)
    r3.learn()
    t3, _ = final_state(r3)
    assert not torch.equal(t1["model/actor.0.weight"], t3["model/actor.0.weight"]), "another seed, other weights"
    assert m1["iteration"] == ITERATIONS and m1["timesteps"] == ITERATIONS * N_STEPS * N_ENVS, "final counters"


# ---------------------------------------------------------------- resume
def test_interrupted_and_resumed_run_ends_bit_identical_to_an_uninterrupted_one(tmp_path: Path) -> None:
    full = build(tmp_path / "full", seed=1)
    full.learn()
    broken = build(tmp_path / "broken", seed=1, callbacks=(crash_after(3),))
    with pytest.raises(SimulatedCrashError):
        broken.learn()  # checkpoints at iterations 2; iteration 3 is lost and must be redone
    ckpt = latest_checkpoint(broken.checkpoint_dir)
    assert ckpt is not None and ckpt.stem == "iter_000002", f"latest checkpoint should be iteration 2, got {ckpt}"
    # a fresh process: different model init and a fresh env; everything must come from the checkpoint
    resumed = build(tmp_path / "broken", seed=1, model_seed=999, resume=True)
    resumed.learn()
    t_full, m_full = final_state(full)
    t_res, m_res = final_state(resumed)
    assert_same_tensors(t_full, t_res, "resumed vs uninterrupted")
    assert (m_full["iteration"], m_full["timesteps"]) == (m_res["iteration"], m_res["timesteps"]), "counters"
    assert m_full["algorithm"]["optimizer"] == m_res["algorithm"]["optimizer"], "optimiser metadata must match"
    rows_full, rows_res = read_csv(full.run_dir), read_csv(resumed.run_dir)
    assert [r["iteration"] for r in rows_res] == [str(i) for i in range(1, ITERATIONS + 1)], (
        f"metrics.csv must hold each iteration once after resume, got {[r['iteration'] for r in rows_res]}"
    )
    for key in ("train/episode_return", "loss/value", "train/lr"):
        assert [r[key] for r in rows_full] == [r[key] for r in rows_res], f"{key} differs after resume"
    assert (resumed.run_dir / "config_resume000002.json").is_file(), "a resume records its config"


def test_resume_with_an_env_without_state_warns_and_finishes(tmp_path: Path) -> None:
    broken = build(tmp_path, env=StatelessPointMassEnv(num_envs=N_ENVS), callbacks=(crash_after(3),))
    with pytest.raises(SimulatedCrashError):
        broken.learn()
    resumed = build(tmp_path, env=StatelessPointMassEnv(num_envs=N_ENVS), resume=True)
    with pytest.warns(RuntimeWarning, match="not bit-identical"):
        resumed.learn()
    assert resumed.iteration == ITERATIONS, "the resumed run must complete"


def test_resume_refuses_a_different_configuration(tmp_path: Path) -> None:
    broken = build(tmp_path, callbacks=(crash_after(2),))
    with pytest.raises(SimulatedCrashError):
        broken.learn()
    with pytest.raises(ConfigError, match=r"algorithm\.lr"):
        build(tmp_path, resume=True, ppo_kw={"lr": 5e-4}).learn()


def test_existing_checkpoints_without_resume_are_not_overwritten(tmp_path: Path) -> None:
    build(tmp_path, total_timesteps=N_STEPS * N_ENVS).learn()
    with pytest.raises(ConfigError, match="resume=True"):
        build(tmp_path, total_timesteps=N_STEPS * N_ENVS).learn()


def test_env_state_survives_a_checkpoint_round_trip(tmp_path: Path) -> None:
    env = PointMassEnv(num_envs=4)
    env.reset(seed=9)
    env.step(np.full((4, 1), 0.3))
    arrays, tree = flatten_env_state(env.state_dict())
    json_path = write_checkpoint(tmp_path / "iter_000001", arrays, {"env_state": tree})
    tensors, meta = read_checkpoint(json_path)
    json.dumps(meta)  # plain JSON
    twin = PointMassEnv(num_envs=4)
    twin.load_state_dict(unflatten_env_state(meta["env_state"], tensors))
    for _ in range(30):  # long enough for episodes to end and reset from the restored RNG
        a = np.full((4, 1), -0.7)
        out_a, out_b = env.step(a), twin.step(a)
        assert np.array_equal(out_a[0], out_b[0]) and np.array_equal(out_a[1], out_b[1]), "restored env diverged"


# ---------------------------------------------------------------- checkpoint errors
def test_checkpoint_with_a_wrong_shape_fails_with_a_clear_error(tmp_path: Path) -> None:
    runner = build(tmp_path, total_timesteps=N_STEPS * N_ENVS, hidden=(32, 32))
    runner.learn()
    path = latest_checkpoint(runner.checkpoint_dir)
    tensors, meta = read_checkpoint(path)
    wider = ActorCritic(2, 1, 1, ActorCriticConfig(actor_hidden=(48, 32), critic_hidden=(32, 32),
                                                   critic_input="obs+privileged"))
    with pytest.raises(ConfigError, match=r"'model/actor\.0\.weight' has shape \(32, 2\).*expects \(48, 2\)"):
        load_model_weights(path, wider)
    ppo = PPO(wider, runner.alg.cfg, num_envs=N_ENVS)
    with pytest.raises(ConfigError, match=r"model/actor\.0\.weight"):
        ppo.load(tensors, meta["algorithm"], source=str(path))


@pytest.mark.parametrize("key", ["model/log_std", "model/obs_normalizer.mean", "optim/state/0/exp_avg", "rng/torch"])
def test_checkpoint_with_a_missing_key_fails_naming_the_key(tmp_path: Path, key: str) -> None:
    runner = build(tmp_path, total_timesteps=N_STEPS * N_ENVS * 2)
    runner.learn()
    path = latest_checkpoint(runner.checkpoint_dir)
    tensors, meta = read_checkpoint(path)
    assert key in tensors, f"test premise: {key} is in a checkpoint"
    del tensors[key]
    meta = {k: v for k, v in meta.items() if k not in ("format", "tensors_file", "sha256")}
    write_checkpoint(path.with_suffix(""), tensors, meta)
    with pytest.raises(ConfigError, match=f"missing .*'{key}'"):
        build(tmp_path, total_timesteps=N_STEPS * N_ENVS * 2, resume=True).load_checkpoint(path)


def test_corrupted_tensor_file_is_detected(tmp_path: Path) -> None:
    runner = build(tmp_path, total_timesteps=N_STEPS * N_ENVS)
    runner.learn()
    path = latest_checkpoint(runner.checkpoint_dir)
    st = path.with_suffix(".safetensors")
    blob = bytearray(st.read_bytes())
    blob[-1] ^= 0xFF
    st.write_bytes(bytes(blob))
    with pytest.raises(ConfigError, match="SHA-256"):
        read_checkpoint(path)


# ---------------------------------------------------------------- run directory
def test_run_directory_holds_config_git_metrics_tensorboard_and_checkpoints(tmp_path: Path) -> None:
    runner = build(tmp_path, tensorboard=True, progress=True, checkpoint_every=4)
    runner.learn()
    d = runner.run_dir
    assert d == tmp_path / "ppo_seed0", f"default run name is <experiment>_seed<seed>, got {d.name}"
    config = json.loads((d / "config.json").read_text())
    assert {"run", "algorithm", "env", "model"} <= set(config), f"config.json sections: {sorted(config)}"
    assert config["algorithm"]["lr_schedule"] == "linear" and config["run"]["seed"] == 0, "resolved values"
    git = json.loads((d / "git.json").read_text())
    assert "available" in git and (d / "git.diff").is_file(), "git info must be recorded (or its absence)"
    rows = read_csv(d)
    assert len(rows) == ITERATIONS, f"one metrics row per iteration, got {len(rows)}"
    for col in ("iteration", "timesteps", "train/episode_return", "train/episode_length", "loss/policy",
                "loss/value", "loss/entropy", "train/approx_kl", "train/steps_per_s", "episode/crash"):
        assert col in rows[0], f"metrics.csv lacks column {col}: {list(rows[0])}"
    assert all(math.isfinite(float(r["train/steps_per_s"])) for r in rows), "steps/s must be finite"
    assert list((d / "tb").glob("events.out.tfevents.*")), "tensorboard events must be written"
    names = sorted(p.name for p in (d / "checkpoints").iterdir())
    assert names == ["iter_000004.json", "iter_000004.safetensors", "iter_000006.json", "iter_000006.safetensors"], (
        f"checkpoints every 4 iterations plus the final one, no temp files: {names}"
    )


def test_git_info_outside_a_repository_does_not_fail(tmp_path: Path) -> None:
    info, diff = git_info(tmp_path)
    assert info["available"] is False and diff == "", f"outside a repository git info is unavailable: {info}"


def test_git_info_is_dirty_for_code_changes_but_not_for_outputs(tmp_path: Path) -> None:
    import subprocess

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@t")
    git("config", "user.name", "t")
    (tmp_path / "src").mkdir()
    (tmp_path / "results").mkdir()
    (tmp_path / "src" / "a.py").write_text("x = 1\n")
    (tmp_path / "results" / "r.md").write_text("old\n")
    git("add", "-A")
    git("commit", "-qm", "c")
    src = tmp_path / "src"  # asgard asks from inside its package folder
    assert git_info(src)[0]["dirty"] is False
    (tmp_path / "results" / "r.md").write_text("rebuilt\n")
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "new.json").write_text("{}")
    info, diff = git_info(src)
    assert info["dirty"] is False and diff == "", "a rebuilt report or a saved model is not a code change"
    (tmp_path / "results_notes.py").write_text("y = 2\n")  # an untracked file outside the output folders
    assert git_info(src)[0]["dirty"] is True
    (tmp_path / "results_notes.py").unlink()
    (tmp_path / "src" / "a.py").write_text("x = 2\n")
    info, diff = git_info(src)
    assert info["dirty"] is True and "x = 2" in diff


def test_runner_rejects_mismatched_sizes_and_bad_run_config(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="num_envs"):
        build(tmp_path, env=PointMassEnv(num_envs=8))
    with pytest.raises(ConfigError, match="total_timesteps"):
        RunConfig(total_timesteps=0)
    with pytest.raises(ConfigError, match="unknown"):
        from_plain(RunConfig, {"seeds": 1})
