"""Batch invariance: a mission flown alone equals the same mission inside batches, bitwise, for every network
controller; and :func:`asgard.nets.invariant.invariant_rows` itself."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
import torch
from torch import nn

from asgard.attacks import PRIVILEGED_DIM, AttackWindow
from asgard.envs import EnvConfig
from asgard.eval import evaluate
from asgard.methods.policy import PolicyController, TeacherController
from asgard.methods.teacher import TeacherConfig, teacher_parts
from asgard.nets import ActorCritic, ActorCriticConfig, InputGroup, invariant
from asgard.nets.invariant import INVARIANT_CHUNK, RowFunction, invariant_rows
from asgard.tasks import MissionConfig
from asgard.tasks.waypoint import OBS_DIM
from test_deploy import random_controller

torch.set_num_threads(1)

MISSIONS = MissionConfig(fixed=("straight-then-right", "square", "zigzag"))
"""Env 0 flies the first mission in every batch; the others fly the rest in turn."""
ROLL = AttackWindow(channels=("roll",), bias=(0.0, 1.5, 0.0, 0.0), start_s=2.0, duration_s=8.0)
STEPS = 300
"""Control steps flown (10 s at 30 Hz: before and during the attack window)."""


def _randomize(*modules: nn.Module, seed: int) -> None:
    """Every weight random, O(1) activations (weights ~ 1/sqrt(fan in), small biases)."""
    torch.manual_seed(seed)
    with torch.no_grad():
        for m in modules:
            for p in m.parameters():
                p.copy_(torch.randn_like(p) / p.shape[-1] ** 0.5 if p.ndim == 2 else torch.randn_like(p) * 0.1)


def baseline_controller() -> PolicyController:
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig())
    _randomize(model, seed=1)
    return PolicyController(model)


def teacher_controller() -> TeacherController:
    parts = teacher_parts("asgard-teacher", OBS_DIM, PRIVILEGED_DIM, TeacherConfig())
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig(actor_input=InputGroup.CUSTOM),
                        actor_features=parts.encoder)
    _randomize(model, parts.head, parts.monitor, seed=2)
    return TeacherController(model, parts.head.eval(), parts.monitor.eval())


CONTROLLERS = {"baseline": baseline_controller, "teacher": teacher_controller,
               "onboard": lambda: random_controller("asgard-student", seed=3).batched()}
BATCHES = {"baseline": (5, 16, 70), "teacher": (5, 16, 70), "onboard": (5, 64, 70)}
"""Batch sizes to compare with the mission alone: below, at and above each controller's chunk of rows."""


def flight_of_env0(controller, episodes: int) -> np.ndarray:
    """``(T, 3)`` positions of env 0 over its episode (T steps, at most STEPS), m."""
    positions = np.zeros((STEPS, 3))

    def on_step(step: int, obs: np.ndarray, info: dict, recording: np.ndarray) -> None:
        positions[step] = info["position"][0]

    cfg = EnvConfig(mission=MISSIONS, attack_window=ROLL)
    rec = evaluate(controller, cfg, episodes=episodes, seed=0, max_steps=STEPS, on_step=on_step)
    return positions[:round(rec[0].length_s * cfg.sim.ctrl_hz)]


@pytest.mark.parametrize("kind", list(CONTROLLERS))
def test_a_mission_flown_alone_equals_the_same_mission_inside_batches(kind):
    alone = flight_of_env0(CONTROLLERS[kind](), 1)
    assert len(alone) >= 90, f"{kind}: the drone must fly a while for the comparison to mean something"
    for n in BATCHES[kind]:
        inside = flight_of_env0(CONTROLLERS[kind](), n)
        parted = np.flatnonzero(np.any(alone[:len(inside)] != inside[:len(alone)], axis=1))
        assert parted.size == 0 and len(inside) == len(alone), \
            f"{kind}: alone and in a batch of {n} part at step {parted[:1]} ({len(alone)} and {len(inside)} steps)"


class _Out(NamedTuple):
    a: torch.Tensor
    b: torch.Tensor | None


def test_invariant_rows_gives_each_row_its_own_value_whatever_the_batch():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(20, 64), nn.Tanh(), nn.Linear(64, 4)).eval()
    x = torch.randn(100, 20)
    with torch.no_grad():
        alone = torch.cat([invariant_rows(net, x[i:i + 1]) for i in range(100)])
        for n in (1, 2, 7, INVARIANT_CHUNK, 64, 100):
            assert torch.equal(invariant_rows(net, x[:n]), alone[:n]), f"batch {n}"
        assert torch.allclose(invariant_rows(net, x), net(x), atol=1e-6), "the same function, up to rounding"
        out = invariant_rows(lambda u, k: _Out(net(u) * k[:, None], None), x[:19], torch.arange(19))
    assert isinstance(out, _Out) and out.a.shape == (19, 4) and out.b is None
    assert torch.equal(out.a[3], alone[3] * 3), "integer inputs and named tuples pass through, padding dropped"
    with pytest.raises(ValueError, match="batch sizes"):
        invariant_rows(net, x[:3], x[:4])


# ----------------------------------------------------------------------------- cells flown together
class _Seen:
    """An evaluator step hook that keeps (step, rows attacked) and checks it sees one cell's rows."""

    def __init__(self, rows: int) -> None:
        self.rows, self.log = rows, []

    def __call__(self, step, obs, info, recording) -> None:
        assert obs.shape[0] == self.rows and info["attack_active"].shape == (self.rows,), "the hook saw other rows"
        assert recording.shape == (self.rows,)
        self.log.append((step, int(info["attack_active"].sum())))


def test_cells_flown_as_one_batch_give_exactly_the_records_of_each_cell_flown_alone():
    """evaluate_cells: a student (recurrent, with monitor) and the scripted controller under no attack, roll and
    gain, 4 missions each, side by side in one batch of 12, each cell capped at its own step count; every record
    equal to the cell's own (the episode index restarts per cell; the episodes a cap cuts are time-outs with what
    they flew until their own cap, not the batch's) and each cell's step hook sees only its rows."""
    from dataclasses import asdict

    from asgard.attacks import AttackSamplerConfig
    from asgard.controllers.scripted import ScriptedController
    from asgard.eval import evaluate_cells

    attacks = ("none", "roll", "gain")
    configs = [EnvConfig(attack=AttackSamplerConfig(p_attack=0.0, presets=()) if a == "none"
                         else AttackSamplerConfig(p_attack=1.0, presets=(a,))) for a in attacks]
    for controller in (random_controller("asgard-student", seed=3).batched(), ScriptedController()):
        hooks = [_Seen(4) for _ in attacks]
        caps = (600, 450, 300)
        together = evaluate_cells(controller, configs, episodes=4, seed=7, max_steps=caps, on_step=hooks)
        for g, cfg in enumerate(configs):
            alone_hook = _Seen(4)
            alone = evaluate(controller, cfg, episodes=4, seed=7, max_steps=caps[g], on_step=alone_hook)
            assert [repr(asdict(r)) for r in together[g]] == [repr(asdict(r)) for r in alone], (  # repr: NaN-safe
                f"{type(controller).__name__} under {attacks[g]}: records differ when flown beside other cells")
            assert hooks[g].log == alone_hook.log, f"{attacks[g]}: the hook saw other steps than the cell's own"
        assert all(r.attack_label for r in together[2]) and not any(r.attack_label for r in together[0])
        assert {round(r.length_s * 30) for r in together[2] if r.timeout} <= {300}, "cut at the cell's own cap"


# ----------------------------------------------------------------------------- traced row functions
class _Owner:
    """A controller-like owner of two modules and a row function bound to it (as MonitorDefence._executed)."""

    def __init__(self, net: nn.Module, head: nn.Module) -> None:
        self.net, self.head = net, head
        self.rows = RowFunction(self._rows, net, head)

    def _rows(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(u), self.head(self.net(u)).clamp(-0.1, 0.1)


def test_a_row_function_runs_its_trace_bitwise_as_the_eager_function_and_sees_new_weights():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(20, 64), nn.ELU(), nn.Linear(64, 4)).eval()
    head = nn.Linear(4, 2).eval()
    fn = RowFunction(lambda u, k: _Out(net(u) * k[:, None], None), net)
    pair = RowFunction(lambda u: (net(u), head(net(u)).clamp(-0.1, 0.1)), net, head)
    x = torch.randn(100, 20)
    with torch.no_grad():
        eager = invariant_rows(pair.fn, x)
        first, again = invariant_rows(pair, x), invariant_rows(pair, x)
        assert pair.traced_signatures == [(((INVARIANT_CHUNK, 20), torch.float32),)], "one trace, used"
        assert all(torch.equal(a, b) and torch.equal(a, c) for a, b, c in zip(eager, first, again, strict=True))
        out = invariant_rows(fn, x[:19], torch.arange(19))
        assert isinstance(out, _Out) and out.b is None and torch.equal(out.a, net(x[:19]) * torch.arange(19)[:, None])
        head.weight.add_(1.0)  # in place, as an optimiser step or load_state_dict
        moved = invariant_rows(pair, x)
        assert not torch.equal(moved[1], again[1]) and torch.equal(moved[1], invariant_rows(pair.fn, x)[1])
        import copy

        owner = _Owner(net, head)
        invariant_rows(owner.rows, x)
        twin = copy.deepcopy(owner)  # as OnboardController.batched copies a defence: the copy traces its own modules
        assert twin.rows.traced_signatures == [] and twin.head is not head
        assert all(torch.equal(a, b) for a, b in zip(invariant_rows(twin.rows, x), moved, strict=True))
        assert twin.rows.traced_signatures, "the copy traced"
        twin.head.weight.sub_(1.0)
        got = invariant_rows(twin.rows, x)[1]
        assert torch.equal(got, invariant_rows(twin.rows.fn, x)[1]) and not torch.equal(got, moved[1]), \
            "the copy reads its own weights"
        assert torch.equal(invariant_rows(owner.rows, x)[1], moved[1]), "the original keeps its own"
    with torch.enable_grad():
        assert pair(x[:3])[0].requires_grad, "with gradients on, the eager function runs (the trace has none)"
    with pytest.raises(ValueError, match="modules"):
        RowFunction(net)


def test_a_row_function_whose_trace_differs_runs_eagerly_and_says_so():
    """A trace fixes what the eager call does beside its tensors (here: a fresh random draw each call), so its
    outputs differ from the eager function's; the check at the first call catches it."""
    net = nn.Linear(3, 3).eval()
    noisy = RowFunction(lambda u: net(u) + torch.rand(u.shape), net)
    with torch.no_grad(), pytest.warns(RuntimeWarning, match="differs from the eager"):
        noisy(torch.zeros(4, 3))
    assert noisy.traced_signatures == [], "the eager function runs"


@pytest.mark.parametrize("kind", ["teacher", "onboard"])
def test_traced_and_eager_controllers_fly_the_same_records(kind, monkeypatch):
    """The whole evaluation path (the teacher's encoder, policy and monitor; the student's LSTM step, policy and
    monitor) gives the same per-episode records traced and eager, under an attack, in a batch across chunks."""
    from dataclasses import asdict

    cfg = EnvConfig(mission=MISSIONS, attack_window=ROLL)
    runs = {}
    for traced in (True, False):
        monkeypatch.setattr(invariant, "TRACE_ROWS", traced)
        controller = CONTROLLERS[kind]()
        runs[traced] = [repr(asdict(r)) for r in evaluate(controller, cfg, episodes=70, seed=0, max_steps=120)]
        rows = controller._rows if kind == "teacher" else controller._policy
        assert bool(rows.traced_signatures) == traced
    assert runs[True] == runs[False]
