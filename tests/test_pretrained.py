"""Pretrained models: a saved run flies exactly as the run, by name, in eval, fly and export; bad names and
unfinished runs are refused."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asgard.cli import app
from asgard.deploy.fly import load_controller
from asgard.deploy.pretrained import MODEL_CARD, list_models, read_card, resolve, save_model
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval import evaluate
from asgard.methods.student import train_student
from asgard.tasks import MissionConfig
from test_student import tiny_student_config, tiny_teacher

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("pretrained")
    student = train_student(tiny_student_config(tiny_teacher(root, "asgard-teacher"), root, "asgard-student"))
    return {"asgard-student": student, "baseline-rl": tiny_teacher(root / "brl", "baseline-rl")}


def _records(run: Path | str) -> list:
    controller, env, _ = load_controller(run)
    env = replace(env, mission=MissionConfig(fixed=("square",)), clean_next_state=False)
    return [asdict(r) for r in evaluate(controller, env, episodes=3, seed=7, max_steps=120)]


@pytest.mark.parametrize("method", ["asgard-student", "baseline-rl"])
def test_a_saved_model_flies_as_its_run_and_is_found_by_name(runs, tmp_path, monkeypatch, method):
    folder = save_model(runs[method], f"tiny-{method}", tmp_path / "models", made_by="tests")
    card = read_card(folder)
    assert card.method == method and card.kind == ("onboard" if method.endswith("student") else "run")
    assert card.bytes == pytest.approx(sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()), abs=64)
    monkeypatch.setenv("ASGARD_MODELS", str(tmp_path / "models"))
    assert resolve(f"tiny-{method}") == folder and f"tiny-{method}" in list_models()
    by_run, by_name = _records(runs[method]), _records(f"tiny-{method}")
    assert len(by_run) == 3
    np.testing.assert_equal(by_name, by_run)  # the same flights: every field of every record, NaN included


def test_a_student_model_keeps_its_env(runs, tmp_path):
    folder = save_model(runs["asgard-student"], "s", tmp_path, made_by="tests")
    _, env, _ = load_controller(folder)
    _, run_env, _ = load_controller(runs["asgard-student"])
    assert env == run_env and env != EnvConfig()  # the tiny run's env, not the default one


def test_cli_eval_fly_export_take_a_model_name(runs, tmp_path, monkeypatch):
    save_model(runs["asgard-student"], "tiny", tmp_path / "models", made_by="tests")
    monkeypatch.setenv("ASGARD_MODELS", str(tmp_path / "models"))
    cli = CliRunner()
    listed = cli.invoke(app, ["models", "list"])
    assert listed.exit_code == 0 and "tiny: asgard-student" in listed.output
    out = cli.invoke(app, ["eval", "tiny", "--missions", "2", "--attack", "thrust"])
    assert out.exit_code == 0 and "success_rate" in out.output, out.output
    flown = cli.invoke(app, ["fly", "tiny", "--seconds", "1"])
    assert flown.exit_code == 0 and "outcome" in flown.output, flown.output
    exported = cli.invoke(app, ["export", "tiny", "--onnx", str(tmp_path / "x.onnx")])
    assert exported.exit_code == 0 and (tmp_path / "x.onnx").is_file(), exported.output
    unknown = cli.invoke(app, ["eval", "no-such-model"])
    assert unknown.exit_code != 0 and "tiny" in unknown.output  # names the models it knows


def test_unfinished_runs_and_bad_names_are_refused(runs, tmp_path):
    with pytest.raises(ConfigError, match="plain folder name"):
        save_model(runs["baseline-rl"], "a/b", tmp_path, made_by="tests")
    with pytest.raises(ConfigError, match="neither an existing path nor a model name"):
        resolve("surely-not-a-model")
    cut = tmp_path / "cut"
    (cut / "checkpoints").mkdir(parents=True)
    (cut / "config.json").write_text((runs["baseline-rl"] / "config.json").read_text())
    src = sorted((runs["baseline-rl"] / "checkpoints").glob("*.json"))[-1]
    meta = json.loads(src.read_text())
    meta["iteration"] = meta["num_iterations"] - 1
    (cut / "checkpoints" / src.name).write_text(json.dumps(meta))
    (cut / "checkpoints" / src.with_suffix(".safetensors").name).write_bytes(
        src.with_suffix(".safetensors").read_bytes())
    with pytest.raises(ConfigError, match="not finished"):
        save_model(cut, "cut", tmp_path / "m", made_by="tests")
    assert not (tmp_path / "m" / "cut" / MODEL_CARD).exists()
    np.testing.assert_equal(len(list((tmp_path / "m").glob("*"))) if (tmp_path / "m").exists() else 0, 0)


def test_export_of_a_run_without_an_onboard_pipeline_says_so(runs, tmp_path):
    save_model(runs["baseline-rl"], "brl", tmp_path / "models", made_by="tests")
    out = CliRunner().invoke(app, ["export", str(tmp_path / "models" / "brl"), "--onnx", str(tmp_path / "b.onnx")])
    assert out.exit_code == 2 and "onboard pipelines of students" in out.output, out.output


def test_the_committed_models_load_by_name_and_stay_small():
    root = Path(__file__).resolve().parents[1] / "models"
    folders = sorted(p.parent for p in root.glob(f"*/{MODEL_CARD}"))
    assert {f.name for f in folders} >= {"asgard-student-paper", "armor-student-paper", "baseline-rl-paper"}
    for folder in folders:
        card = read_card(folder)
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
        assert size < 5_000_000 and card.bytes == pytest.approx(size, abs=64), folder.name
        controller, env, _ = load_controller(folder)
        assert env.sim == EnvConfig().sim, "paper-scale runs fly the default simulator"
        assert not env.task.observe_xy, "made at the default (x, y hidden): their saved env says so"
        if card.kind == "onboard":
            assert card.num_parameters < 100_000
