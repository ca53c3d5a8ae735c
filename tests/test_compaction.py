"""Dropping finished episodes from the evaluator's batch (asgard.eval.evaluate.COMPACT_FRACTION): ``take_rows`` of
the env, the controllers and the defences keeps exactly the kept rows' futures, and the evaluator's records are
bitwise those of flying every row to the batch's end."""

from __future__ import annotations

import importlib
from dataclasses import asdict

import numpy as np
import pytest
import torch

from asgard.attacks import AttackSamplerConfig, AttackWindow, Profile, Source
from asgard.controllers.scripted import ScriptedController
from asgard.defences.blind import BlindMonitorDefence
from asgard.defences.observer import DisturbanceObserver
from asgard.defences.protocol import can_take_rows
from asgard.deploy.recurrent import RecurrentBatchController
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval import evaluate_cells
from asgard.nets import StudentEncoderConfig
from asgard.nets.invariant import INVARIANT_CHUNK
from asgard.nets.student import StudentMemory
from asgard.tasks import MissionConfig
from test_batch_invariance import baseline_controller, teacher_controller
from test_deploy import random_controller
from test_recurrent_ppo import random_pipeline
from test_threat import _random_blind_monitor

torch.set_num_threads(1)
evaluate_module = importlib.import_module("asgard.eval.evaluate")

MISSIONS = MissionConfig(fixed=("straight-then-right", "square", "zigzag"))
WALK = AttackWindow(channels=("roll", "thrust"), bias=(0.0, 0.5, 0.2, 0.0), start_s=1.0, duration_s=15.0,
                    walk_sigma=(0.0, 0.3, 0.1, 0.0), noise_seed=11, bound=(0.0, 1.0, 0.5, 0.0))
"""A zoo attack with memory (the random walk's value), which must follow its rows."""
REPLAY = AttackWindow(channels=("pitch",), bias=(0.0, 0.0, 0.0, 0.0), start_s=3.0, duration_s=10.0,
                      profile=Profile.ZERO, source=Source.REPLAY, replay_s=1.0, bound=(1.0, 0.0, 0.0, 0.0))
"""Another (the recorded commands replayed)."""


def test_an_env_that_drops_rows_flies_the_kept_rows_exactly_as_the_full_env():
    cfg = EnvConfig(num_envs=6, mission=MISSIONS, attack_window=WALK)
    full, part = WaypointEnv(cfg), WaypointEnv(cfg)
    obs_full, _ = full.reset(seed=3)
    part.reset(seed=3)
    ctrl = ScriptedController()
    for _ in range(40):  # both the same until the drop
        action = ctrl.act(obs_full).clean
        obs_full, *_ = full.step(action)
        part.step(action)
    rows = np.array([1, 2, 5])
    part.take_rows(rows)
    assert part.num_envs == 3 and part.task.step_count.tolist() == full.task.step_count[rows].tolist()
    acted = 0
    for step in range(600):
        action = ctrl.act(obs_full).clean
        obs_full, rew_full, term_full, _, info_full = full.step(action)
        obs_part, rew_part, term_part, _, info_part = part.step(action[rows])
        assert np.array_equal(obs_part, obs_full[rows]), f"step {step}: the kept rows' observations differ"
        assert np.array_equal(rew_part, rew_full[rows]) and np.array_equal(term_part, term_full[rows])
        assert np.array_equal(info_part["received_action"], info_full["received_action"][rows]), \
            f"step {step}: the attack (its walk's memory) did not follow its rows"
        acted += int(np.sum(info_part["received_action"] != action[rows]))
    assert acted > 100, "the attacks acted on the kept rows after the drop: the check meant something"


def test_take_rows_copies_repeated_rows_and_refuses_rows_that_are_not_indices():
    env = WaypointEnv(EnvConfig(num_envs=4, mission=MISSIONS))
    env.reset(seed=0)
    for bad in ([0, 4], [-1], [], [1.0, 2.0], [[0, 1]]):
        with pytest.raises(ConfigError, match=r"WaypointEnv\.take_rows: rows"):
            env.take_rows(np.array(bad))
    start = env.state.pos.copy()
    env.take_rows(np.array([3, 0, 0]))  # a repeated row is copied (the evaluator's forks)
    assert env.num_envs == 3 and np.array_equal(env.state.pos, start[[3, 0, 0]])
    memory = StudentMemory(4, StudentEncoderConfig())
    memory.h = torch.arange(4.0)[:, None, None].expand_as(memory.h).clone()
    memory.take_rows(np.array([0, 3, 3]))
    assert memory.num_envs == 3 and memory.h[:, 0, 0].tolist() == [0.0, 3.0, 3.0]
    with pytest.raises(ConfigError, match=r"StudentMemory\.take_rows"):
        memory.take_rows(np.array([3]))


class _NoRows:
    """A user's defence with memory and no ``take_rows``: the evaluator must fly every row to the end."""

    def __init__(self) -> None:
        self.count = np.zeros(0)

    def reset(self, mask: np.ndarray) -> None:
        if self.count.shape != mask.shape:
            self.count = np.zeros(mask.shape[0])
        self.count[mask] = 0.0

    def correct(self, received, context):
        self.count += 1.0
        return received * (1.0 - 0.001 * np.minimum(self.count, 100.0))[:, None]


def _with(controller, defence):
    controller.defence = defence
    return controller


CASES = {
    "scripted + observer": lambda: _with(ScriptedController(), DisturbanceObserver()),
    "baseline-rl": baseline_controller,
    "teacher (monitor)": teacher_controller,
    "onboard student (LSTM, monitor)": lambda: random_controller("asgard-student", seed=3).batched(),
    "onboard student + blind monitor": lambda: _with_inner(
        random_controller("asgard-student", seed=4).batched(),
        BlindMonitorDefence(_random_blind_monitor(), chunk=INVARIANT_CHUNK)),
    "recurrent ppo": lambda: RecurrentBatchController(random_pipeline(seed=1)),
    "user defence without take_rows": lambda: _with(ScriptedController(), _NoRows()),
}


def _with_inner(controller, defence):
    controller.inner_defence = defence
    return controller


def _fly(controller_of, fraction: float, spy: list[int], monkeypatch) -> list[list[str]]:
    monkeypatch.setattr(evaluate_module, "COMPACT_FRACTION", fraction)
    configs = [EnvConfig(mission=MISSIONS, attack=AttackSamplerConfig(p_attack=0.0, presets=())),
               EnvConfig(mission=MISSIONS, attack_window=WALK),
               EnvConfig(mission=MISSIONS, attack_window=REPLAY)]
    cells = evaluate_cells(controller_of(), configs, episodes=4, seed=7, max_steps=(420, 300, 180))
    assert spy or fraction == 0.0 or not can_take_rows(controller_of())
    return [[repr(asdict(r)) for r in cell] for cell in cells]  # repr: NaN-safe


@pytest.mark.parametrize("case", list(CASES))
def test_records_with_finished_rows_dropped_equal_those_with_every_row_flown_on(case, monkeypatch):
    """Three cells of 4 missions capped at 420, 300 and 180 steps (and any crash of the random networks), so the
    batch shrinks several times; every record bitwise the same as without dropping rows."""
    spy: list[int] = []
    take = WaypointEnv.take_rows

    def counted(self, rows):
        spy.append(len(rows))
        return take(self, rows)

    monkeypatch.setattr(WaypointEnv, "take_rows", counted)
    full = _fly(CASES[case], 0.0, spy, monkeypatch)
    assert spy == [], "COMPACT_FRACTION = 0 flies every row"
    dropped = _fly(CASES[case], 0.75, spy, monkeypatch)
    if case == "user defence without take_rows":
        assert spy == [], "a defence that cannot drop rows keeps the whole batch"
    else:
        assert spy and spy[0] <= 9 and spy == sorted(spy, reverse=True), f"{case}: the batch never shrank ({spy})"
    assert dropped == full, f"{case}: records differ when finished rows are dropped"
