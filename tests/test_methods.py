"""Method presets, config round trip, and the train/eval command line."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from asgard.cli import app
from asgard.errors import ConfigError
from asgard.methods import TrainConfig, baseline_rl, load_train_config
from asgard.utils.config import from_plain, to_plain


def test_train_config_json_round_trip_is_exact():
    cfg = baseline_rl("attack-mix", seed=3, privileged_critic=True).resolved()
    back = from_plain(TrainConfig, json.loads(json.dumps(to_plain(cfg))))
    assert back == cfg, "a saved config must rebuild the same config"
    assert back.env.attack.p_attack == 0.5 and back.env.attack.presets == ("pitch", "roll", "thrust", "gain", "all")
    assert back.model.critic_input.value == "obs+privileged", "privileged critic setting survives"
    assert back.run.run_name == "baseline-rl_attack-mix_privcritic_seed3"


def test_unknown_config_keys_are_rejected():
    data = to_plain(baseline_rl())
    data["ppo"]["learning_rate"] = 1e-3
    with pytest.raises(ConfigError, match="learning_rate"):
        from_plain(TrainConfig, data)
    with pytest.raises(ConfigError, match="scenario"):
        baseline_rl("everything")


def test_scenarios_set_the_training_attacks():
    assert baseline_rl("nominal").resolved().env.attack.p_attack == 0.0
    assert baseline_rl("pitch-only").resolved().env.attack.presets == ("pitch",)
    assert baseline_rl("gain-only").resolved().env.attack.presets == ("gain",)


def test_cli_train_then_eval(tmp_path: Path):
    runner = CliRunner()
    res = runner.invoke(app, ["train", "baseline-rl", "--timesteps", "4096", "--num-envs", "8", "--out",
                              str(tmp_path), "--no-progress", "--seed", "1"])
    assert res.exit_code == 0, res.output
    run_dir = tmp_path / "baseline-rl_nominal_seed1"
    assert (run_dir / "metrics.csv").exists() and any((run_dir / "checkpoints").glob("*.safetensors"))
    res = runner.invoke(app, ["eval", str(run_dir), "--missions", "3", "--out", str(tmp_path / "ev")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["episodes"] == 3.0 and 0.0 <= summary["success_rate"] <= 1.0
    from asgard.provenance import RESULTS_VERSION, read_provenance

    assert (summary["run"], summary["attack"], summary["missions"], summary["seed"]) == (str(run_dir), "none", 3,
                                                                                          12345), "what was flown"
    made = read_provenance(summary, "summary.json")
    assert made.results_version == RESULTS_VERSION and made.machine, "the code and machine that flew it"
    assert "success_rate" in res.output and "crash_rate" in res.output
    res = runner.invoke(app, ["train", "nonsense"])
    assert res.exit_code != 0 and "unknown method" in res.output


def test_cli_train_sets_any_config_field_and_checks_names_and_types(tmp_path: Path):
    runner = CliRunner()
    base = ["train", "baseline-rl", "--timesteps", "128", "--num-envs", "4", "--out", str(tmp_path), "--no-progress"]
    res = runner.invoke(app, [*base, "--set", "ppo.n_steps=32", "--set", "ppo.num_minibatches=2", "--set",
                              "ppo.n_epochs=1", "--set", "ppo.lr_schedule=constant", "--set", "model.actor_hidden=[16]",
                              "--set", "env.task.reward.crash=5", "--set", "run.seed=2", "--set", "run.save_git=false",
                              "--set", "run.tensorboard=false"])
    assert res.exit_code == 0, res.output
    cfg = load_train_config(tmp_path / "baseline-rl_nominal_seed2")  # the run name follows the set seed
    assert cfg.ppo.n_steps == 32 and cfg.ppo.lr_schedule.value == "constant" and cfg.model.actor_hidden == (16,)
    assert cfg.env.task.reward.crash == 5.0 and cfg.run.seed == 2  # (volatile run fields are not saved)
    for bad, message in (("ppo.lerning_rate=1e-3", "allowed fields"), ("ppo.n_steps=1.5", "expected int"),
                         ("ppo.lr", "section.field=value"), ("ppo.lr.x=1", "not a config")):
        res = runner.invoke(app, [*base, "--set", bad])
        assert res.exit_code != 0 and message in res.output, (bad, res.output)


def test_eval_of_a_folder_without_a_run_is_a_clear_error(tmp_path: Path):
    res = CliRunner().invoke(app, ["eval", str(tmp_path)])
    assert res.exit_code != 0
    assert isinstance(res.exception, ConfigError) and "not a run directory" in str(res.exception)


def test_gain_prior_starts_the_policy_moving():
    from asgard.nets import ActorCritic

    cfg = baseline_rl().model
    ac = ActorCritic(20, 11, 4, cfg)
    import torch

    a = ac.act_inference(torch.zeros(5, 20))
    assert np.allclose(a[:, 3].numpy(), 1.0, atol=0.05), f"initial gain channel {a[:, 3]}"
    with pytest.raises(ConfigError, match="init_action_mean"):
        ActorCritic(20, 11, 4, replace(cfg, init_action_mean=(0.0, 0.5)))


def test_curves_command_from_fixture_runs(tmp_path: Path):
    # two hand-written "seeds": returns rise linearly to a plateau of 100 at 50k steps
    dirs = []
    for s, noise in ((0, 0.0), (1, 4.0)):
        d = tmp_path / f"run{s}"
        d.mkdir()
        rows = ["timesteps,train/episode_return"]
        for i in range(1, 101):
            t = i * 1000
            rows.append(f"{t},{min(100.0, 2.0 * t / 1000) + (noise if i % 2 else -noise)}")
        (d / "metrics.csv").write_text("\n".join(rows))
        dirs.append(str(d))
    out = tmp_path / "fig" / "curve"
    res = CliRunner().invoke(app, ["curves", "--group", f"toy={','.join(dirs)}", "--out", str(out), "--title", "t"])
    assert res.exit_code == 0, res.output
    summary = json.loads(out.with_suffix(".json").read_text())["toy"]
    assert summary["seeds"] == 2 and abs(summary["plateau_mean"] - 100.0) < 2.0, summary
    # smoothed over 10 iterations, 90 % of 100 is reached ~5 iterations after the raw curve crosses 90 at 45k
    assert 45_000 <= summary["timesteps_to_90pct_plateau"] <= 52_000, summary
    assert out.with_suffix(".png").stat().st_size > 1000 and out.with_suffix(".csv").exists()


def test_interrupted_and_resumed_baseline_run_is_bit_identical(tmp_path: Path):
    import torch

    from asgard.methods import build, train
    from asgard.runner import latest_checkpoint, read_checkpoint

    def cfg(out: Path, resume: bool = False) -> TrainConfig:
        c = baseline_rl("attack-mix", seed=4, timesteps=8 * 32 * 4, out_dir=str(out), num_envs=8, progress=False,
                        tensorboard=False, checkpoint_every=1, resume=resume)
        return replace(c, ppo=replace(c.ppo, n_steps=32))

    class KilledError(Exception):
        pass

    def kill_after_two(runner, row):
        if runner.iteration == 2:
            raise KilledError

    full = train(cfg(tmp_path / "a"))
    _, _, runner = build(cfg(tmp_path / "b").resolved())
    runner.callbacks.append(kill_after_two)
    with pytest.raises(KilledError):
        runner.learn()
    resumed = train(cfg(tmp_path / "b", resume=True))
    ta, _ = read_checkpoint(latest_checkpoint(full / "checkpoints"))
    tb, _ = read_checkpoint(latest_checkpoint(resumed / "checkpoints"))
    keys = [k for k in ta if k.startswith(("model/", "optim/", "env/"))]
    assert keys and set(keys) <= set(tb), "checkpoints hold model, optimiser and env state"
    differ = [k for k in keys if not torch.equal(ta[k], tb[k])]
    assert not differ, f"{differ} differ between the resumed and the uninterrupted run"
