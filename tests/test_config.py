"""One config mechanism: every config dataclass of the package round-trips exactly through
``to_plain`` -> JSON -> ``from_plain`` (enums, tuples, Optional fields, nested configs), and unknown keys are a
ConfigError naming the allowed fields."""

from __future__ import annotations

import dataclasses
import importlib
import json
import pkgutil
from pathlib import Path
from typing import Any

import pytest

import asgard
from asgard.algos import PPOConfig
from asgard.algos.distill import DistillConfig
from asgard.attacks import AttackSamplerConfig, AttackWindow, get_mix, get_preset
from asgard.attacks.presets import PRESET_NAMES
from asgard.attacks.spec import AttackSpec, Profile
from asgard.controllers.scripted import ScriptedControllerConfig
from asgard.defences.blind import BlindMonitorConfig
from asgard.defences.observer import ObserverConfig
from asgard.deploy.onboard import OnboardSpec
from asgard.deploy.recurrent import RecurrentOnboardSpec
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval.search import SearchConfig
from asgard.methods import METHODS, SCENARIOS, TeacherConfig, TrainConfig, preset
from asgard.methods.adversarial import TABLE1_BOUNDS, AdversaryConfig
from asgard.methods.student import STUDENT_METHODS, StudentConfig, student_preset
from asgard.methods.training import PRESETS, TRAIN_CRASH_PENALTY, TRAIN_PRESETS
from asgard.nets import ActorCriticConfig, StudentEncoderConfig
from asgard.nets.actor_critic import Activation
from asgard.nets.encoder import VAEEncoderConfig
from asgard.nets.monitor import ExpectedStateConfig, MonitorConfig
from asgard.nets.recurrent_actor_critic import RecurrentConfig
from asgard.runner import RunConfig
from asgard.sim import QuadrotorParams, SimConfig
from asgard.sim.control import PIDGains
from asgard.tasks.missions import MissionConfig
from asgard.tasks.waypoint import RewardWeights, TaskConfig
from asgard.threat import ThreatModel
from asgard.utils.config import from_plain, to_plain, with_changes

CONFIG_SUFFIXES = ("Config", "Params", "Gains", "Weights", "Spec", "Window")
"""A dataclass of the package whose name ends so is a config and must be listed in ``EXAMPLES``."""

WINDOW = AttackWindow(channels=("pitch", "thrust"), bias=(-3.0, 0.0, 0.2, 0.0), start_s=0.5, duration_s=4.0,
                      profile=Profile.RAMP, ramp_rate=0.25)
ZOO_WINDOW = AttackWindow(channels=("roll", "gain"), bias=(0.0, 0.0, 0.0, 0.0), start_s=1.0, duration_s=6.0,
                          profile=Profile.LEVELS, levels=((0.0, 0.5, 0.0, -2.0), (0.0, -1.0, 0.0, 3.0)),
                          scale=(1.0, -1.0, 1.0, 2.0), source="replay", replay_s=2.0, walk_sigma=(0.0, 0.1, 0.0, 0.0),
                          noise=(0.0, 0.0, 0.0, 1.5), noise_seed=7, bound=(0.0, 1.0, 0.0, 15.0))
MIXED = AttackSamplerConfig(p_attack=0.7, presets=("pitch", get_preset("roll-ramp")), weights=(0.25, 0.75))

EXAMPLES: dict[type, list[Any]] = {
    AdversaryConfig: [AdversaryConfig(), AdversaryConfig(bound=TABLE1_BOUNDS, alpha=0.0, protagonist_iterations=10,
                                                         model=ActorCriticConfig(actor_hidden=(8,)))],
    ActorCriticConfig: [ActorCriticConfig(), ActorCriticConfig(activation=Activation.TANH, init_action_mean=None,
                                                               normalizer_clip=None, actor_hidden=(8,))],
    AttackSamplerConfig: [AttackSamplerConfig(p_attack=0.0, presets=()), MIXED,
                          AttackSamplerConfig(p_attack=0.5, presets=get_mix("attack-mix"))],
    AttackSpec: [get_preset(name) for name in PRESET_NAMES],
    AttackWindow: [WINDOW, ZOO_WINDOW],
    DistillConfig: [DistillConfig(), DistillConfig(max_grad_norm=None, sample_latent=True)],
    BlindMonitorConfig: [BlindMonitorConfig(), BlindMonitorConfig(history_steps=3, hidden=(), activation="tanh")],
    EnvConfig: [EnvConfig(), EnvConfig(num_envs=3, attack=MIXED, attack_window=WINDOW, clean_next_state=True,
                                       threat=ThreatModel("blind-monitor", echo=True))],
    ExpectedStateConfig: [ExpectedStateConfig(), ExpectedStateConfig(hidden=(), detach_inputs=True)],
    MissionConfig: [MissionConfig()],
    MonitorConfig: [MonitorConfig(), MonitorConfig(action_scale=2.0, residual=False)],
    OnboardSpec: [
        OnboardSpec("asgard-student", StudentEncoderConfig(), (64, 64), Activation.ELU, ExpectedStateConfig(),
                    MonitorConfig()),
        OnboardSpec("armor-student", StudentEncoderConfig(input_clip=None), (32,), Activation.TANH),
        OnboardSpec("asgard-student", StudentEncoderConfig(), (32,), Activation.TANH,
                    threat=ThreatModel("blind-monitor"), blind_monitor=BlindMonitorConfig(history_steps=4)),
    ],
    ObserverConfig: [ObserverConfig(), ObserverConfig(reference="received", time_constant_s=0.5)],
    PIDGains: [PIDGains()],
    PPOConfig: [PPOConfig(), PPOConfig(lr_schedule="constant", target_kl=None, value_clip=None)],
    RecurrentConfig: [RecurrentConfig(), RecurrentConfig(hidden=8, layers=2, bptt_steps=16, obs_skip=False)],
    RecurrentOnboardSpec: [RecurrentOnboardSpec(RecurrentConfig(layers=2), (64, 64), Activation.TANH),
                           RecurrentOnboardSpec(RecurrentConfig(), (32,), Activation.ELU, False, None)],
    QuadrotorParams: [QuadrotorParams(), QuadrotorParams(mass=0.03)],
    RewardWeights: [RewardWeights(), RewardWeights(crash=5.0)],
    RunConfig: [RunConfig(), RunConfig(run_name="mine", torch_threads=None)],
    ScriptedControllerConfig: [ScriptedControllerConfig()],
    SearchConfig: [SearchConfig(), SearchConfig(scale_range=None, eval_seeds=(1, 2), segments=8)],
    SimConfig: [SimConfig(), SimConfig(params=QuadrotorParams(mass=0.03), ground=False)],
    StudentConfig: [StudentConfig(teacher="runs/t"), StudentConfig(method="armor-student", teacher="runs/t",
                                                                   scenario="gain-only"),
                    StudentConfig(teacher="runs/t", threat=ThreatModel("blind-monitor"),
                                  blind_monitor=BlindMonitorConfig(hidden=(8,)))],
    StudentEncoderConfig: [StudentEncoderConfig(), StudentEncoderConfig(head_hidden=(16,), input_clip=None)],
    TaskConfig: [TaskConfig()],
    TeacherConfig: [TeacherConfig()],
    ThreatModel: [ThreatModel(), ThreatModel("paper", echo=True), ThreatModel("blind-monitor")],
    TrainConfig: [TrainConfig(), *(preset(m, s, privileged_critic=pc).resolved()
                                   for m in METHODS for s in SCENARIOS for pc in (False, True)
                                   if not (pc and m == "recurrent-ppo"))],  # it reads no privileged info
    VAEEncoderConfig: [VAEEncoderConfig(), VAEEncoderConfig(latent_dim=8, activation="tanh", decoder_hidden=(4,))],
}
"""Instances of every config dataclass: the defaults and values that exercise enums, tuples, Optional fields,
unions and nested configs."""


def _package_dataclasses() -> set[type]:
    found = set()
    for info in pkgutil.walk_packages(asgard.__path__, "asgard."):
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == module.__name__:
                found.add(obj)
    return found


def test_every_config_dataclass_of_the_package_has_examples():
    configs = {c for c in _package_dataclasses() if c.__name__.endswith(CONFIG_SUFFIXES)}
    missing = sorted(c.__name__ for c in configs - set(EXAMPLES))
    assert not missing, f"config dataclasses without round-trip examples: {missing}"


def _default(cls: type) -> Any:
    try:
        return cls()
    except (TypeError, ConfigError):  # a config with required fields: its first example
        return EXAMPLES[cls][0]


@pytest.mark.parametrize("cls", list(EXAMPLES), ids=lambda c: c.__name__)
def test_configs_round_trip_exactly_through_json(cls: type):
    for cfg in [_default(cls), *EXAMPLES[cls]]:
        assert type(cfg) is cls
        plain = json.loads(json.dumps(to_plain(cfg)))
        back = from_plain(cls, plain)
        assert back == cfg, f"{cls.__name__} does not round-trip: {cfg} -> {back}"
        assert to_plain(back) == plain, f"{cls.__name__}: the JSON of the rebuilt config differs"


@pytest.mark.parametrize("cls", list(EXAMPLES), ids=lambda c: c.__name__)
def test_unknown_keys_are_config_errors_naming_the_allowed_fields(cls: type):
    plain = to_plain(_default(cls))
    with pytest.raises(ConfigError, match=r"unknown field.*no_such_field.*allowed fields"):
        from_plain(cls, {**plain, "no_such_field": 1})


def test_nested_unknown_keys_and_wrong_types_name_the_path():
    plain = to_plain(TrainConfig())
    plain["env"]["task"]["reward"]["crashh"] = 1.0
    with pytest.raises(ConfigError, match=r"RewardWeights.*crashh.*allowed fields"):
        from_plain(TrainConfig, plain)
    plain = to_plain(TrainConfig())
    plain["ppo"]["n_steps"] = "many"
    with pytest.raises(ConfigError, match=r"TrainConfig\.ppo\.n_steps: expected int"):
        from_plain(TrainConfig, plain)


def test_resolved_student_configs_round_trip(tmp_path: Path):
    for method in STUDENT_METHODS:
        teacher = preset(method.replace("student", "teacher"), "pitch-only").resolved()
        run = tmp_path / method
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"train": to_plain(teacher)}))
        cfg = student_preset(method, run, seed=2).resolved()
        assert cfg.scenario == "pitch-only" and cfg.env.attack.presets == ("pitch",)
        assert from_plain(StudentConfig, json.loads(json.dumps(to_plain(cfg)))) == cfg


# ----------------------------------------------------------------------------- changes and presets
def test_with_changes_sets_fields_by_dotted_path_through_from_plain():
    cfg = with_changes(TrainConfig(), {"ppo.lr": 1e-4, "ppo.lr_schedule": "constant", "model.actor_hidden": [32, 32],
                                       "env.task.reward.crash": 5, "scenario": "pitch-only"})
    assert cfg.ppo.lr == 1e-4 and cfg.ppo.lr_schedule.value == "constant"
    assert cfg.model.actor_hidden == (32, 32) and cfg.env.task.reward.crash == 5.0
    assert isinstance(cfg.env.task.reward.crash, float) and cfg.scenario == "pitch-only"
    assert with_changes(cfg, {}) == cfg
    with pytest.raises(ConfigError, match=r"PPOConfig.*unknown field.*lerning_rate.*allowed fields"):
        with_changes(cfg, {"ppo.lerning_rate": 1e-3})
    with pytest.raises(ConfigError, match=r"TrainConfig.*unknown field.*pp\b.*allowed fields"):
        with_changes(cfg, {"pp.lr": 1e-3})
    with pytest.raises(ConfigError, match=r"TrainConfig\.ppo\.n_steps: expected int"):
        with_changes(cfg, {"ppo.n_steps": 1.5})
    with pytest.raises(ConfigError, match=r"TrainConfig\.ppo\.lr is 0\.0001, not a config"):
        with_changes(cfg, {"ppo.lr.x": 1})
    with pytest.raises(ConfigError, match=r"TrainConfig\.env\.attack_window is None, not a config"):
        with_changes(cfg, {"env.attack_window.start_s": 1.0})
    with pytest.raises(ConfigError, match="lr"):
        with_changes(cfg, {"ppo.lr": -1.0})  # the config's own checks still run
    with pytest.raises(ConfigError, match=r"TrainConfig\.ppo\.lr_schedule='cosine' is not allowed.*'linear'"):
        with_changes(cfg, {"ppo.lr_schedule": "cosine"})  # an enum field names itself and its values


def test_config_defaults_are_a_real_method_and_presets_are_their_changes():
    assert set(PRESETS) == {*TRAIN_PRESETS, *STUDENT_METHODS} and set(METHODS) <= set(TRAIN_PRESETS)
    assert TrainConfig() == preset("baseline-rl"), "TrainConfig() is Baseline-RL as trained"
    assert TrainConfig().env.task.reward.crash == TRAIN_CRASH_PENALTY
    assert StudentConfig(teacher="runs/t") == student_preset("asgard-student", "runs/t")
    for name in TRAIN_PRESETS:
        cfg = preset(name)
        assert cfg.method == (name if name in METHODS else "baseline-rl")
        assert cfg.env.task.reward.crash == TRAIN_CRASH_PENALTY
        assert cfg == with_changes(TrainConfig(), PRESETS[name]), f"{name} is its PRESETS row"
    assert preset("asgard-teacher").scenario == "attack-mix" and preset("baseline-rl").scenario == "nominal"
    assert preset("armor-teacher", "nominal", num_envs=8).env.num_envs == 8
    assert student_preset("armor-student", "runs/t").method == "armor-student"
    with pytest.raises(ConfigError, match="allowed"):
        preset("asgard-student")
    with pytest.raises(ConfigError, match="allowed"):
        student_preset("asgard-teacher", "runs/t")


def test_a_field_missing_from_a_saved_config_takes_the_value_it_had_before_the_field():
    """TaskConfig.observe_xy defaults to False but was True before it existed: an old run's saved config (without
    the field) must rebuild to what that run was trained with, and a config saved now to what it says."""
    from asgard.tasks import TaskConfig

    assert TaskConfig().observe_xy is False
    old = to_plain(EnvConfig())
    del old["task"]["observe_xy"]
    assert from_plain(EnvConfig, old).task.observe_xy is True
    assert from_plain(EnvConfig, json.loads(json.dumps(to_plain(EnvConfig())))).task.observe_xy is False
