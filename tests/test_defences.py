"""The defence protocol: a toy defence written here, flown through the same evaluator and the onboard controller
as the ASGARD monitor, and what a defence may and may not read."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from asgard.attacks import AttackWindow
from asgard.controllers import ScriptedController
from asgard.defences import Defence, DefenceContext, PassThrough, PolicyOutput, apply_defence
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval import evaluate
from asgard.tasks import MissionConfig
from test_deploy import random_controller

torch.set_num_threads(1)
PITCH = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.5, duration_s=30.0)
FIXED = MissionConfig(fixed=("straight-then-right",))


class ClipDefence:
    """A newcomer's defence: clip the received action to the policy's own range [-1, 1]."""

    def __init__(self) -> None:
        self.resets = 0
        self.seen: list[DefenceContext] = []

    def reset(self, mask: np.ndarray) -> None:
        self.resets += int(np.asarray(mask).sum())

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        self.seen.append(context)
        return np.clip(received, -1.0, 1.0)


class DefendedScripted(ScriptedController):
    """The scripted controller with a defence slot filled."""

    def __init__(self, defence: Defence) -> None:
        super().__init__()
        self.defence = defence

    def reset(self, mask: np.ndarray | None = None) -> None:
        if mask is not None and self.defence is not None:
            self.defence.reset(mask)


def test_a_toy_defence_runs_in_the_evaluator_and_its_output_is_what_executes():
    defence = ClipDefence()
    steps: list[dict] = []
    recs = evaluate(DefendedScripted(defence), EnvConfig(mission=FIXED, attack_window=PITCH), episodes=2, seed=0,
                    max_steps=120, on_step=lambda step, obs, info, rec: steps.append(
                        {k: info[k].copy() for k in ("received_action", "executed_action", "attack_active")}))
    assert isinstance(defence, Defence), "the toy satisfies the protocol"
    assert defence.resets == 2, "the evaluator resets the defence of both episodes at the start"
    attacked = [s for s in steps if s["attack_active"].any()]
    assert attacked, "the attack must be on during the flight"
    for s in steps:
        assert np.array_equal(s["executed_action"], np.clip(s["received_action"], -1, 1)), "the defence's output"
    assert all(r.restore_ratio < 1.0 for r in recs), "clipping a -3 pitch bias restores part of it"
    assert all(np.array_equal(c.obs.shape, (2, 20)) for c in defence.seen), "the context holds the observation"


def test_a_toy_defence_replaces_the_monitor_in_the_onboard_controller():
    from asgard.deploy import OnboardController

    pipeline = random_controller("asgard-student").pipeline
    ctrl = OnboardController(pipeline, defence=ClipDefence())
    rng = np.random.default_rng(0)
    for _ in range(5):
        ctrl.step(rng.normal(size=12), rng.normal(size=3) * 5, bias=np.array([3.0, 0.0, 0.0, -2.0]))
        last = ctrl.last
        assert last is not None
        assert np.array_equal(last.received_action, last.clean_action + [3.0, 0.0, 0.0, -2.0]), "the attack point"
        assert np.array_equal(last.executed_action, np.clip(last.received_action, -1, 1)), "the toy defends"
    batched = OnboardController(pipeline, defence=ClipDefence()).batched()
    recs = evaluate(batched, EnvConfig(mission=FIXED, attack_window=PITCH), episodes=2, seed=0, max_steps=60)
    assert len(recs) == 2 and all(r.restore_ratio < 1.0 for r in recs), "the same defence flies in the evaluator"


def test_the_context_offers_no_clean_action_no_label_and_no_privileged_info():
    names = {f.name for f in dataclasses.fields(DefenceContext)}
    assert names == {"obs", "latent"}, f"a defence may read the observation and the latent only, not {names}"
    out = ScriptedController().act(np.zeros((3, 20), np.float32))
    assert isinstance(out, PolicyOutput) and out.context.latent is None, "the scripted controller has no latent"


def test_apply_defence_checks_shapes_and_needs_a_context():
    received = np.ones((3, 4))
    assert np.array_equal(apply_defence(None, received, None), received), "no defence: the received action runs"
    assert np.array_equal(apply_defence(PassThrough(), received, DefenceContext(obs=np.zeros((3, 20)))), received)

    class Wrong:
        def reset(self, mask: np.ndarray) -> None: ...

        def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
            return received[:, :2]

    with pytest.raises(ConfigError, match="shape"):
        apply_defence(Wrong(), received, DefenceContext(obs=np.zeros((3, 20))))
    with pytest.raises(ConfigError, match="DefenceContext"):
        apply_defence(PassThrough(), received, None)


def test_recompute_restores_every_constant_bias_exactly():
    from asgard.defences.recompute import RecomputeDefence
    from asgard.deploy import OnboardController

    pipeline = random_controller("asgard-student").pipeline
    ctrl = OnboardController(pipeline, defence=RecomputeDefence(pipeline.actor))
    rng = np.random.default_rng(1)
    for bias in ([4.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, 5.0, 0], [0, 0, 0, -15.0], [1.0, -1.0, 1.0, -1.0]):
        executed = ctrl.step(rng.normal(size=12), rng.normal(size=3) * 5, bias=np.array(bias))
        assert ctrl.last is not None
        assert np.allclose(executed, ctrl.last.clean_action, atol=1e-6), f"bias {bias} must be undone exactly"
        assert not np.allclose(ctrl.last.received_action, ctrl.last.clean_action), "the attack was applied"


def test_clip_cuts_exactly_the_part_of_a_command_outside_the_policys_box():
    """clip(received, -1, 1): a command inside the box passes bitwise, one outside is cut to the bound, and per
    channel it never moves a command further from any clean command in the box (random draws at Table 1 scale)."""
    from asgard.defences.clip import ClipDefence
    from asgard.defences.registry import make_defence
    from asgard.threat import ThreatModel

    clip = make_defence("clip", None, threat=ThreatModel("blind-monitor"))  # it reads only the received command
    assert isinstance(clip, ClipDefence)
    rng = np.random.default_rng(7)
    clean = rng.uniform(-1.0, 1.0, size=(1000, 4))
    received = clean + rng.uniform(-15.0, 15.0, size=(1000, 4))
    context = DefenceContext(obs=np.zeros((1000, 20)))
    executed = clip.correct(received, context)
    inside = np.abs(received) <= 1.0
    assert np.array_equal(executed[inside], received[inside]), "inside the box it is the received command"
    assert np.array_equal(executed[~inside], np.sign(received[~inside])), "outside, the bound on its side"
    assert np.all(np.abs(executed - clean) <= np.abs(received - clean)), "never further from the clean command"
    gain = np.array([[0.2, 0.5, 0.0, 1.0 + 9.0]])
    assert clip.correct(gain, DefenceContext(obs=np.zeros((1, 20))))[0, 3] == 1.0, "a gain bias of +9 on 1: undone"


class _Offset(PassThrough):
    """A toy defence with memory: adds ``steps`` (per drone, counted since its reset) to the received command."""

    def __init__(self, n: int) -> None:
        self.steps = np.zeros(n)

    def reset(self, mask: np.ndarray) -> None:
        self.steps[mask] = 0.0

    def take_rows(self, rows: np.ndarray) -> None:
        self.steps = self.steps[rows]

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        self.steps += 1.0
        return np.asarray(received, dtype=np.float64) + self.steps[:, None] * 0.4


def test_own_plus_clip_is_the_own_defence_cut_to_the_box_with_its_memory_intact():
    """own+clip executes clip(own's output): bitwise the own output inside the box, the bound outside; the own
    defence's memory still resets and drops rows through it; without an own defence it is the plain clip."""
    import types

    from asgard.defences.clip import ClipDefence, ClippedDefence
    from asgard.defences.registry import make_defence, use_defence

    own = _Offset(3)
    ctrl = types.SimpleNamespace(inner_defence=own)
    wrapped = make_defence("own+clip", ctrl)
    assert isinstance(wrapped, ClippedDefence) and wrapped.inner is own
    context = DefenceContext(obs=np.zeros((3, 20)))
    received = np.array([[0.1, -0.2, 0.3, 0.0], [0.5, 0.5, 0.5, 0.5], [-3.0, 0.0, 0.0, 9.0]])
    out = wrapped.correct(received, context)  # own adds 0.4 on step 1
    assert np.array_equal(out, np.clip(received + 0.4, -1.0, 1.0))
    assert out[0, 0] == received[0, 0] + 0.4 and out[1, 0] == 0.9 and out[2, 3] == 1.0 and out[2, 0] == -1.0
    wrapped.reset(np.array([True, False, False]))
    assert np.array_equal(own.steps, [0.0, 1.0, 1.0]), "the own defence's memory resets through the clip"
    wrapped.take_rows(np.array([2, 0]))
    assert np.array_equal(own.steps, [1.0, 0.0]), "and drops rows through it"
    use_defence(ctrl, "own+clip")
    assert isinstance(ctrl.inner_defence, ClippedDefence), "use_defence puts it into the controller"
    assert isinstance(make_defence("own+clip", types.SimpleNamespace(defence=None)), ClipDefence), \
        "no own defence: the plain clip"


def test_eval_help_names_every_defence_and_threat_model():
    """``asgard eval --help`` spells the defence and threat names out by hand (the CLI module stays light); this
    fails when a name is added to the registry or the threat models and not to the help."""
    import re

    from typer.testing import CliRunner

    from asgard.cli import app
    from asgard.defences.registry import DEFENCE_NAMES
    from asgard.threat import THREAT_MODELS

    res = CliRunner().invoke(app, ["eval", "--help"], terminal_width=400, env={"COLUMNS": "400"})
    text = re.sub(r"[\s│|]+", " ", res.output)
    labels = [f"{name}{tag}" for name in THREAT_MODELS for tag in ("", "+echo")]
    missing = [n for n in (*DEFENCE_NAMES, *labels) if not re.search(rf"(?<![\w+-]){re.escape(n)}(?![\w+-])", text)]
    assert not missing, f"asgard eval --help does not name {missing}"
