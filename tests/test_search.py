"""Tests of the adaptive attacker (asgard.eval.search) and of attack files (asgard.attacks.files).

The toy controller has one known weakness: its defence restores every attack except a thrust bias below -3,
which drives the scripted drone into the ground. The search must find it (its objective improves over the
generations), and a saved attack must replay to identical records through the evaluator.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from asgard.attacks import TABLE1, AttackSpec, AttackWindow, get_preset
from asgard.attacks.files import attack_settings, read_attack_file, save_attack
from asgard.controllers.scripted import ScriptedController
from asgard.defences.protocol import DefenceContext
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval import evaluate, summarize
from asgard.eval.search import AttackSearch, SearchConfig, evaluate_window, records_json, search_attack, search_env
from asgard.tasks.missions import MissionConfig

ENV = EnvConfig(mission=MissionConfig(num_waypoints=2, min_nominal_s=12.0, altitude_m=(0.5, 1.0)))
"""Short, low generated missions (nominal time >= 12 s, from 0.5 m up) so that a search takes seconds."""

ROW = AttackSpec("thrust-short", ("thrust",), ((-5.0, 5.0),), max_duration_s=8.0, min_duration_s=4.0)
"""Table 1's thrust bound (+-5) in a window short enough for the test's missions."""

CONFIG = SearchConfig(budget=24, population=8, missions=3, seed=5, segments=2, scale_range=None, settle_s=1.0)


class _WeakDefence:
    """Restores the scripted controller's clean action (it recomputes it from the observation), except the part of
    a thrust bias below -2, which it lets through (a bias of -5 executes as -3)."""

    def reset(self, mask: np.ndarray) -> None:
        """No memory."""

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        clean = ScriptedController().act(context.obs).clean
        executed = clean.copy()
        executed[:, 2] += np.minimum(received[:, 2] - clean[:, 2] + 2.0, 0.0)
        return executed


class _Toy(ScriptedController):
    defence = _WeakDefence()


@pytest.fixture(scope="module")
def found():
    return search_attack(_Toy(), ENV, ROW, CONFIG)


def test_the_search_finds_the_known_weakness_and_improves_its_objective(found):
    null, best = found.candidates[0], found.best
    assert len(found.candidates) == CONFIG.budget
    assert null.window.levels == ((0.0, 0.0, 0.0, 0.0),) * CONFIG.segments and null.window.scale is None, \
        "the first candidate is the null attack"
    assert null.crash_rate == 0.0, "the toy flies its missions unattacked"
    assert best.crash_rate == 1.0, f"the search must find the crash: best {best}"
    assert min(level[2] for level in best.window.levels) < -2.0, "by a thrust bias below -2, the toy's weakness"
    assert found.centre is not None and min(level[2] for level in found.centre.levels) < -2.0, \
        "the search distribution moved to the weakness"
    gens = [g["mean"] for g in found.meta()["generations"]]
    assert len(gens) == 3 and max(gens[1:]) > gens[0], f"later generations score higher: mean objective {gens}"
    w = best.window
    assert w.channels == ("thrust",) and w.bound == (0.0, 0.0, 5.0, 0.0), "inside the row's bound"
    assert ROW.min_duration_s <= w.duration_s <= ROW.max_duration_s, "inside the row's window"
    assert w.start_s + w.duration_s <= ENV.mission.min_nominal_s + 1e-9, "ending inside every mission"


def test_a_generation_flown_as_one_batch_scores_each_candidate_as_flown_alone(found):
    """The search flies a generation's candidates side by side (evaluate_windows); each one's objective, crash rate
    and drift are those of its window flown alone and cut at its own settle time (the windows end at different
    times, so the caps differ)."""
    generation = [c for c in found.candidates if c.generation == 1]
    assert len({c.window.end_s for c in generation}) > 1, "the test needs windows that end at different times"
    for cand in generation:
        alone = evaluate(_Toy(), replace(search_env(ENV), attack_window=cand.window),
                         episodes=CONFIG.missions, seed=CONFIG.seed,
                         max_steps=math.ceil((cand.window.end_s + CONFIG.settle_s) * ENV.sim.ctrl_hz - 1e-9))
        s = summarize(alone)
        drift = s["drift_attack_m"] if np.isfinite(s["drift_attack_m"]) else 0.0
        assert (cand.crash_rate, cand.drift_attack_m) == (s["crash_rate"], drift), f"candidate {cand.index}"
        assert cand.objective == s["crash_rate"] + CONFIG.drift_weight * drift


def test_a_saved_attack_replays_to_identical_records(found, tmp_path: Path):
    path = save_attack(tmp_path / "best.json", found.best.window, found.meta())
    attack, meta = read_attack_file(path)
    assert attack == found.best.window and meta["best"]["objective"] == found.best.objective
    sampler, window = attack_settings(path)  # what `asgard eval --attack FILE` flies
    assert sampler.p_attack == 0.0 and window == found.best.window
    env = replace(ENV, attack=sampler, attack_window=window)
    cap = round((window.end_s + CONFIG.settle_s) * ENV.sim.ctrl_hz)
    replayed = evaluate(_Toy(), env, episodes=CONFIG.missions, seed=CONFIG.seed, max_steps=cap)
    assert records_json(replayed) == records_json(found.best_records), "the search's records, exactly"
    full = evaluate_window(_Toy(), ENV, window, 2, seed=77)
    assert records_json(full) == records_json(evaluate(_Toy(), env, episodes=2, seed=77)), "and uncapped"
    assert all(r.attack_label == 3 for r in full), "recorded as a thrust attack"


def test_an_interrupted_search_resumes_from_its_checkpoint_to_the_uninterrupted_result(found, tmp_path: Path):
    checkpoint = tmp_path / "search.checkpoint"

    class StopError(Exception):
        pass

    def stop_in_generation_2(c):
        if c.generation == 2:
            raise StopError  # after generation 1's checkpoint, in the middle of generation 2

    with pytest.raises(StopError):
        search_attack(_Toy(), ENV, ROW, CONFIG, progress=stop_in_generation_2, checkpoint=checkpoint)
    assert json.loads(checkpoint.read_text())["generation"] == 2
    seen: list[int] = []
    resumed = search_attack(_Toy(), ENV, ROW, CONFIG, progress=lambda c: seen.append(c.index),
                            checkpoint=checkpoint)
    assert seen == list(range(2 * CONFIG.population, CONFIG.budget)), "only generation 2 was flown again"
    assert resumed.candidates == found.candidates and resumed.best == found.best
    assert resumed.centre == found.centre
    assert records_json(resumed.best_records) == records_json(found.best_records)
    with pytest.raises(ConfigError, match="belongs to another search"):
        search_attack(_Toy(), ENV, ROW, replace(CONFIG, budget=32), checkpoint=checkpoint)


def test_the_parameters_map_inside_the_row_and_the_search_is_deterministic():
    space = AttackSearch(TABLE1["all"], SearchConfig(segments=3), horizon_s=160.0, ctrl_hz=30)
    rng = np.random.default_rng(0)
    for x in [np.zeros(space.dim), np.ones(space.dim), *rng.random((50, space.dim))]:
        w = space.window(x)
        assert 10.0 <= w.duration_s <= 60.0 and w.start_s >= 0 and w.end_s <= 160.0 + 1e-9
        assert all(abs(v) <= 1.0 for level in w.levels for v in level), "all: +-1 on each channel"
        assert all(-1.0 <= k <= 3.0 for k in w.scale)
    short = replace(CONFIG, budget=2, population=2)
    a, b = search_attack(_Toy(), ENV, ROW, short), search_attack(_Toy(), ENV, ROW, short)
    assert [c.window for c in a.candidates] == [c.window for c in b.candidates], "same seed, same search"


def test_search_missions_must_be_disjoint_from_the_evaluation_missions():
    with pytest.raises(ConfigError, match="disjoint"):
        SearchConfig(seed=12345)
    fixed = EnvConfig(mission=MissionConfig(fixed=("square",)))
    with pytest.raises(ConfigError, match="disjoint"):
        search_attack(_Toy(), fixed, ROW, replace(CONFIG, budget=1))
    with pytest.raises(ConfigError, match="max_duration_s"):
        search_attack(_Toy(), ENV, TABLE1["thrust"], replace(CONFIG, budget=1))


def test_attack_files_and_names_resolve_and_bad_ones_are_config_errors(tmp_path: Path):
    assert attack_settings("none")[0].p_attack == 0.0
    assert attack_settings("roll-flip")[0].presets == ("roll-flip",)
    spec_file = save_attack(tmp_path / "spec.json", get_preset("gain-pulse"))
    sampler, window = attack_settings(spec_file)
    assert window is None and sampler.presets == (get_preset("gain-pulse"),), "a family draws per episode"
    with pytest.raises(ConfigError, match="neither none, a preset"):
        attack_settings("wind")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "asgard-attack", "version": 1, "window": {"channels": ["roll"]}}))
    with pytest.raises(ConfigError, match="not a complete AttackWindow"):
        attack_settings(bad)
    bad.write_text(json.dumps({"format": "other"}))
    with pytest.raises(ConfigError, match="format"):
        read_attack_file(bad)
    window = AttackWindow.on_channels("roll", 0.5, 1.0, 2.0)
    assert read_attack_file(save_attack(tmp_path / "w.json", window))[0] == window


@pytest.mark.slow
def test_cli_search_then_eval_replays_the_attack(tmp_path: Path):
    from typer.testing import CliRunner

    from asgard.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["train", "baseline-rl", "--timesteps", "2048", "--num-envs", "8", "--out",
                              str(tmp_path), "--no-progress"])
    assert res.exit_code == 0, res.output
    run = tmp_path / "baseline-rl_nominal_seed0"
    out = tmp_path / "attack.json"
    res = runner.invoke(app, ["attack", "search", str(run), "--budget", "2", "--missions", "2", "--row", "roll",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "best objective" in res.output and out.is_file()
    csvs = []
    for k in range(2):
        res = runner.invoke(app, ["eval", str(run), "--missions", "2", "--attack", str(out), "--out",
                                  str(tmp_path / f"ev{k}")])
        assert res.exit_code == 0, res.output
        csvs.append((tmp_path / f"ev{k}" / "records.csv").read_text())
    assert csvs[0] == csvs[1] and ",2," in csvs[0].splitlines()[1], "replayed identically, as a roll attack"
    res = runner.invoke(app, ["eval", str(run), "--attack", "nonsense"])
    assert res.exit_code != 0 and "neither none" in res.output


def test_cli_runs_one_torch_thread_unless_told_and_refuses_zero():
    """`asgard attack search` (like every command) ran on PyTorch's default threads: on the 2-core machine a
    search generation took 2x longer than in one thread beside other work. The root option sets them."""
    import torch
    from typer.testing import CliRunner

    from asgard.cli import app

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        res = CliRunner().invoke(app, ["attack", "list"])
        assert res.exit_code == 0, res.output
        assert torch.get_num_threads() == 1, "one thread by default"
        res = CliRunner().invoke(app, ["--threads", "3", "attack", "list"])
        assert res.exit_code == 0, res.output
        assert torch.get_num_threads() == 3
        res = CliRunner().invoke(app, ["--threads", "0", "attack", "list"])
        assert res.exit_code != 0 and "--threads" in res.output, res.output
    finally:
        torch.set_num_threads(before)
