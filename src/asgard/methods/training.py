"""One typed training config for every method, and the function that runs it.

A method is a preset: its row of ``PRESETS``, a few fields changed from the config's defaults (``TrainConfig()`` is
Baseline-RL as trained). Every method shares the env, PPO, runner and checkpoint code paths.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from asgard.algos import PPO, PPOConfig
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.methods.scenarios import SCENARIOS, scenario_attacks
from asgard.methods.teacher import TEACHER_METHODS, TeacherConfig, teacher_parts
from asgard.nets import ActorCritic, ActorCriticConfig
from asgard.runner import OnPolicyRunner, RunConfig
from asgard.runner.config import VOLATILE_RUN_FIELDS
from asgard.tasks.waypoint import RewardWeights, TaskConfig
from asgard.utils.config import from_plain, to_plain, with_changes
from asgard.utils.seeding import seed_everything

METHODS: tuple[str, ...] = ("baseline-rl", *TEACHER_METHODS)
"""Trainable methods (the students come with the student phase)."""

TRAIN_CRASH_PENALTY: float = 1000.0
"""``RewardWeights.crash`` of ``TrainConfig``'s default env, so of every method, reward units: above the discounted
reward a drone can still earn (about 2 per step over a 1 / (1 - gamma) = 100-step horizon), so that crashing
never pays."""

PRESETS: dict[str, dict[str, Any]] = {
    "baseline-rl": {},
    "asgard-teacher": {"method": "asgard-teacher", "scenario": "attack-mix"},
    "armor-teacher": {"method": "armor-teacher", "scenario": "attack-mix"},
    "asgard-student": {},
    "armor-student": {"method": "armor-student"},
}
"""Every method as its changes (``asgard.utils.config.with_changes``: dotted field paths, plain values) from the
defaults of its config: ``TrainConfig()`` for baseline-rl and the teachers, ``StudentConfig(teacher=RUN)`` for the
students (asgard-student, :mod:`asgard.methods.student`). A method's parts (encoder, monitor, critic input) follow
from ``method`` in ``resolved()``; ``scenario`` here is the method's default training scenario."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one training run."""

    method: str = "baseline-rl"
    """Which method (see ``METHODS``)."""
    scenario: str = "nominal"
    """Training attacks (see ``asgard.methods.scenarios.SCENARIOS``)."""
    p_attack: float = 0.5
    """Probability that a training episode is attacked (not used by ``nominal``)."""
    privileged_critic: bool = False
    """Give the critic the privileged attack information x_t (the actor never sees it)."""
    env: EnvConfig = field(
        default_factory=lambda: EnvConfig(task=TaskConfig(reward=RewardWeights(crash=TRAIN_CRASH_PENALTY)))
    )
    """The env (its ``attack`` is set from the scenario); a crash costs ``TRAIN_CRASH_PENALTY``."""
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(n_steps=256, n_epochs=5, num_minibatches=8,
                                                             gamma=0.99, normalize_reward=True))
    """PPO hyperparameters."""
    model: ActorCriticConfig = field(
        default_factory=lambda: ActorCriticConfig(init_log_std=-1.5, init_action_mean=(0.0, 0.0, 0.0, 1.0))
    )
    """Actor-critic."""
    run: RunConfig = field(default_factory=RunConfig)
    """Budget, seed, output folder."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    """Encoder, expected-state head, monitor and their loss weights (teacher methods only)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"TrainConfig.method={self.method!r} is unknown; allowed: {list(METHODS)}")
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"TrainConfig.scenario={self.scenario!r} is unknown; allowed: {list(SCENARIOS)}")
        if self.env.num_envs != self.run.num_envs:
            raise ConfigError(f"env.num_envs={self.env.num_envs} differs from run.num_envs={self.run.num_envs}")
        if self.method == "asgard-teacher" and self.env.threat.blind:
            raise ConfigError("env.threat.name='blind-monitor' with method asgard-teacher: the teacher monitor reads "
                              "the latent, which a blind monitor may not; train the teacher under 'paper' and distil "
                              "the student with StudentConfig.threat (its defence is then a blind monitor)")

    def resolved(self) -> TrainConfig:
        """The config with derived fields filled in (env attacks from the scenario, critic input, run name)."""
        teacher = self.method in TEACHER_METHODS
        env = replace(self.env, attack=scenario_attacks(self.scenario, self.p_attack),
                      clean_next_state=self.method == "asgard-teacher")
        privileged = teacher or self.privileged_critic  # teachers' critics read x_t too
        model = replace(self.model, actor_input="custom" if teacher else "obs",
                        critic_input="obs+privileged" if privileged else "obs", normalize_privileged=privileged)
        run = self.run
        if run.run_name in (None, f"{run.experiment}_seed{run.seed}"):  # not chosen by the user: derive it
            tag = "_privcritic" if self.privileged_critic else ""
            run = replace(run, run_name=f"{self.method}_{self.scenario}{tag}_seed{run.seed}")
        run = replace(run, experiment=self.method)
        return replace(self, env=env, model=model, run=run)


def preset(method: str, scenario: str | None = None, seed: int = 0, timesteps: int = 1_000_000,
           out_dir: str = "runs", privileged_critic: bool = False, **run_fields: Any) -> TrainConfig:
    """The config of ``method`` (its ``PRESETS`` row; see ``METHODS``) trained under ``scenario`` (None: the
    method's default), with a :class:`RunConfig` of these fields (the env takes its ``num_envs``)."""
    if method not in METHODS:
        raise ConfigError(f"TrainConfig.method={method!r} is unknown; allowed: {list(METHODS)}")
    cfg = with_changes(TrainConfig(), PRESETS[method])
    run = RunConfig(seed=seed, total_timesteps=timesteps, out_dir=out_dir, **run_fields)
    return replace(cfg, scenario=scenario or cfg.scenario, privileged_critic=privileged_critic,
                   env=replace(cfg.env, num_envs=run.num_envs), run=run)


def baseline_rl(scenario: str | None = None, **kwargs: Any) -> TrainConfig:
    """The paper's Baseline-RL: PPO on (state, target), no encoder, no monitor (default scenario: nominal)."""
    return preset("baseline-rl", scenario, **kwargs)


def asgard_teacher(scenario: str | None = None, **kwargs: Any) -> TrainConfig:
    """The ASGARD teacher: VAE encoder with x_t, policy on the latent, expected-state head, monitor in the loop
    (default scenario: attack-mix)."""
    return preset("asgard-teacher", scenario, **kwargs)


def armor_teacher(scenario: str | None = None, **kwargs: Any) -> TrainConfig:
    """The ARMOR teacher: the same encoder and PPO under the same attacks, no expected-state head, no monitor
    (default scenario: attack-mix)."""
    return preset("armor-teacher", scenario, **kwargs)


def build(cfg: TrainConfig) -> tuple[WaypointEnv, PPO, OnPolicyRunner]:
    """Assemble env, algorithm and runner of a resolved config (network init is seeded by ``cfg.run.seed``)."""
    seed_everything(cfg.run.seed)
    env = WaypointEnv(cfg.env)
    if cfg.method in TEACHER_METHODS:
        parts = teacher_parts(cfg.method, env.obs_dim, env.priv_dim, cfg.teacher, cfg.env.attack.drawn_specs,
                              cfg.run.seed)
        ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model, actor_features=parts.encoder)
        for aux in parts.aux_losses:
            aux.bind(ac)
        alg = PPO(ac, cfg.ppo, num_envs=cfg.env.num_envs, aux_losses=parts.aux_losses,
                  extra_modules=parts.extra_modules, defence=parts.defence, extras=parts.extras)
    else:
        ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model)
        alg = PPO(ac, cfg.ppo, num_envs=cfg.env.num_envs)
    record = to_plain(cfg)
    for name in VOLATILE_RUN_FIELDS:  # may change on resume without changing results
        record["run"].pop(name, None)
    runner = OnPolicyRunner(env, alg, cfg.run, configs={"train": record})
    return env, alg, runner


def train(cfg: TrainConfig) -> Path:
    """Train (or resume) one run; returns its run directory."""
    cfg = cfg.resolved()
    _, _, runner = build(cfg)
    runner.learn()
    return Path(cfg.run.run_dir)


def load_train_config(run_dir: Path) -> TrainConfig:
    """The resolved :class:`TrainConfig` saved in a run directory."""
    data = json.loads((Path(run_dir) / "config.json").read_text())
    return from_plain(TrainConfig, data.get("train", data))

