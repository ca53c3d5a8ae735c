"""Forked evaluation (asgard.eval.evaluate_forks, WaypointEnv.fork): the adaptive attacker's candidates share the
clean flight before their windows, and every candidate's records are bitwise those it gets flown alone."""

from __future__ import annotations

from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

from asgard.attacks import AttackSamplerConfig, AttackWindow, windows_to_batch
from asgard.controllers.scripted import ScriptedController
from asgard.defences.observer import DisturbanceObserver
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval import evaluate_cells, evaluate_forks
from asgard.eval.search import evaluate_windows
from test_compaction import CASES, MISSIONS, REPLAY, WALK, _with

torch.set_num_threads(1)

CLEAN = EnvConfig(mission=MISSIONS, attack=AttackSamplerConfig(p_attack=0.0, presets=()))
CONST = AttackWindow(channels=("pitch",), bias=(0.6, 0.0, 0.0, 0.0), start_s=4.0, duration_s=8.0)
WINDOWS = [WALK, REPLAY, CONST, replace(CONST, start_s=0.0), replace(CONST, start_s=20.0)]
"""Windows starting at 1, 3, 4, 0 and 20 s: a walk (memory that starts at the window), a replay (memory recorded
before its start, so it is forked at step 0), two constants, and one whose flight is cut before it starts."""
CAPS = [240, 180, 300, 150, 200]


def _records(cells) -> list[list[str]]:
    return [[repr(asdict(r)) for r in cell] for cell in cells]  # repr: NaN-safe


@pytest.mark.parametrize("case", ["scripted + observer", "teacher (monitor)", "onboard student + blind monitor",
                                  "recurrent ppo"])
def test_forked_cells_equal_the_cells_flown_side_by_side(case, monkeypatch):
    """Every cell's records, bitwise, against evaluate_cells (itself tested against each cell flown alone), for
    controllers with memory in the policy (LSTMs), in the defence (observer, blind monitor) and with privileged
    inputs (the teacher: a copy's x_t must come from its own window)."""
    forks: list[int] = []
    fork = WaypointEnv.fork

    def counted(self, sources, windows):
        forks.append(len(sources))
        return fork(self, sources, windows)

    monkeypatch.setattr(WaypointEnv, "fork", counted)
    configs = [replace(CLEAN, attack_window=w) for w in WINDOWS]
    alone = evaluate_cells(CASES[case](), configs, episodes=3, seed=7, max_steps=CAPS)
    forked = evaluate_forks(CASES[case](), CLEAN, WINDOWS, episodes=3, seed=7, max_steps=CAPS)
    assert _records(forked) == _records(alone), f"{case}: forked records differ"
    assert 0 < len(forks) <= len(WINDOWS), f"{case}: forks {forks}"
    attacked = [sum(r.attack_bias_sum > 0 for r in cell) for cell in forked]
    assert sum(attacked[:4]) > 0 and attacked[4] == 0, "the windows acted, except the one cut before its start"


def test_a_controller_that_cannot_copy_rows_flies_the_cells_side_by_side(monkeypatch):
    monkeypatch.setattr(WaypointEnv, "fork", lambda *a: pytest.fail("forked a controller without take_rows"))
    windows, caps = [CONST, WALK], [150, 90]
    configs = [replace(CLEAN, attack_window=w) for w in windows]
    alone = evaluate_cells(CASES["user defence without take_rows"](), configs, episodes=2, max_steps=caps)
    forked = evaluate_forks(CASES["user defence without take_rows"](), CLEAN, windows, episodes=2, max_steps=caps)
    assert _records(forked) == _records(alone)


class _Down(ScriptedController):
    """Flies straight down: a ground crash within seconds."""

    def act(self, obs, privileged=None):
        out = super().act(obs)
        out.clean[:] = (0.0, 0.0, -1.0, 1.0)
        return out


def test_a_mission_that_ended_before_a_window_gives_its_record_to_that_cell():
    """A crash before the window: the candidate's record is the clean flight's (the window never started)."""
    late = replace(CONST, start_s=30.0, duration_s=5.0)
    alone = evaluate_cells(_Down(), [replace(CLEAN, attack_window=w) for w in (CONST, late)], episodes=2, seed=1)
    forked = evaluate_forks(_Down(), CLEAN, [CONST, late], episodes=2, seed=1)
    assert _records(forked) == _records(alone)
    assert all(r.crash_kind == "ground" and r.length_s < 30.0 for r in forked[1]), "ended before the late window"


def test_search_generations_fly_forked_and_give_the_records_of_each_candidate_alone():
    controller = _with(ScriptedController(), DisturbanceObserver())
    search = replace(CLEAN, mission=replace(MISSIONS, fixed=("straight-then-right", "zigzag")))
    got = evaluate_windows(controller, search, [CONST, WALK], episodes=2, seed=5, settle_s=2.0)
    want = [evaluate_windows(controller, search, [w], episodes=2, seed=5, settle_s=2.0)[0] for w in (CONST, WALK)]
    assert _records(got) == _records(want)


def _env_at(steps: int) -> WaypointEnv:
    env = WaypointEnv(replace(CLEAN, num_envs=2, attack_window=None))
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step(ScriptedController().act(obs).clean)
    return env


def test_fork_copies_the_source_and_refuses_a_fork_that_would_not_be_exact():
    env = _env_at(60)
    hz = env.config.sim.ctrl_hz
    privileged = env.fork(np.array([1, 1]), windows_to_batch([CONST, CONST], hz))
    assert env.num_envs == 4 and privileged.shape[0] == 4
    assert np.array_equal(env.state.pos[2], env.state.pos[1]) and np.array_equal(env.state.pos[3], env.state.pos[1])
    assert env.injector.windows.attacked.tolist() == [False, False, True, True]
    cases = {
        "starts before the source's current step": windows_to_batch([replace(CONST, start_s=1.0)], hz),
        "replays commands recorded before its start": windows_to_batch([REPLAY], hz),
    }
    for why, windows in cases.items():
        with pytest.raises(ConfigError, match=f"WaypointEnv.fork: source envs \\[0\\].*{why}"):
            _env_at(60).fork(np.array([0]), windows)
    started = WaypointEnv(replace(CLEAN, num_envs=1, attack_window=replace(CONST, start_s=0.0)))
    obs, _ = started.reset(seed=0)
    started.step(ScriptedController().act(obs).clean)
    with pytest.raises(ConfigError, match="the source's attack window has already started"):
        started.fork(np.array([0]), windows_to_batch([CONST], hz))
    with pytest.raises(ConfigError, match="one window per source"):
        _env_at(0).fork(np.array([0, 1]), windows_to_batch([CONST], hz))


def test_evaluate_forks_refuses_bad_caps():
    for caps, match in (([10], "1 max_steps for 2 windows"), ([0, 10], "must be None or an integer >= 1")):
        with pytest.raises(ConfigError, match=match):
            evaluate_forks(ScriptedController(), CLEAN, [CONST, WALK], episodes=1, max_steps=caps)
    with pytest.raises(ConfigError, match="windows is empty"):
        evaluate_forks(ScriptedController(), CLEAN, [], episodes=1)
