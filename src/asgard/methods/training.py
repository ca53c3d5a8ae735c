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
from asgard.algos.recurrent_ppo import RecurrentPPO
from asgard.algos.zero_sum import ZeroSumPPO
from asgard.attacks.learned import LearnedAttackInjector
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.methods.adversarial import ADVERSARIAL_METHODS, RARL_BOUNDS, AdversaryConfig, zero_sum_algorithm
from asgard.methods.scenarios import SCENARIOS, scenario_attacks
from asgard.methods.teacher import TEACHER_METHODS, TeacherConfig, teacher_parts
from asgard.nets import ActorCritic, ActorCriticConfig
from asgard.nets.recurrent_actor_critic import RecurrentActorCritic, RecurrentConfig
from asgard.runner import OnPolicyRunner, RunConfig
from asgard.runner.config import VOLATILE_RUN_FIELDS
from asgard.tasks.waypoint import RewardWeights, TaskConfig
from asgard.utils.config import from_plain, to_plain, with_changes
from asgard.utils.seeding import seed_everything

RECURRENT_METHOD = "recurrent-ppo"
"""PPO of an LSTM actor-critic over the observations (o_t, a_{t-1}), under the attack mix; no privileged
information, no monitor (:mod:`asgard.nets.recurrent_actor_critic`, :mod:`asgard.algos.recurrent_ppo`)."""

METHODS: tuple[str, ...] = ("baseline-rl", *TEACHER_METHODS, *ADVERSARIAL_METHODS, RECURRENT_METHOD)
"""Trainable methods (the students come with the student phase)."""

TRAIN_CRASH_PENALTY: float = 1000.0
"""``RewardWeights.crash`` of ``TrainConfig``'s default env, so of every method, reward units: above the discounted
reward a drone can still earn (about 2 per step over a 1 / (1 - gamma) = 100-step horizon), so that crashing
never pays."""

PRESETS: dict[str, dict[str, Any]] = {
    "baseline-rl": {},
    "baseline-rl-privcritic": {"scenario": "attack-mix", "privileged_critic": True},
    "asgard-teacher": {"method": "asgard-teacher", "scenario": "attack-mix"},
    "armor-teacher": {"method": "armor-teacher", "scenario": "attack-mix"},
    "rarl": {"method": "rarl", "adversary.bound": list(RARL_BOUNDS)},
    "nr-ppo": {"method": "nr-ppo", "adversary.protagonist_iterations": 10},
    "pr-ppo": {"method": "pr-ppo", "adversary.protagonist_iterations": 10},
    "asgard-student": {},
    "armor-student": {"method": "armor-student"},
    RECURRENT_METHOD: {"method": RECURRENT_METHOD, "scenario": "attack-mix", "recurrent": {}},
}
"""Every method as its changes (``asgard.utils.config.with_changes``: dotted field paths, plain values) from the
defaults of its config: ``TrainConfig()`` for the ``TRAIN_PRESETS``, ``StudentConfig(teacher=RUN)`` for the
students (asgard-student, :mod:`asgard.methods.student`). A method's parts (encoder, monitor, critic input,
adversary) follow from ``method`` in ``resolved()``; ``scenario`` here is the method's default training scenario.
``baseline-rl-privcritic`` is the paper's second Baseline-RL setting (x_t given to the critic only, under the
attack mix); rarl, nr-ppo and pr-ppo train against their learned adversary alone (:mod:`asgard.methods.adversarial`:
the scripted attacks stay off unless a scenario is given)."""

TRAIN_PRESETS: tuple[str, ...] = ("baseline-rl", "baseline-rl-privcritic", *TEACHER_METHODS, *ADVERSARIAL_METHODS,
                                  RECURRENT_METHOD)
"""The ``PRESETS`` rows of a :class:`TrainConfig` (what ``asgard train NAME`` takes besides the students)."""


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
    adversary: AdversaryConfig = field(default_factory=AdversaryConfig)
    """The learned adversary at the attack point: bound, alpha, alternation, network (rarl, nr-ppo, pr-ppo only)."""
    recurrent: RecurrentConfig | None = None
    """The LSTM memories and their BPTT length (``recurrent-ppo`` only, which needs it; None for every other
    method: an MLP actor-critic)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"TrainConfig.method={self.method!r} is unknown; allowed: {list(METHODS)}")
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"TrainConfig.scenario={self.scenario!r} is unknown; allowed: {list(SCENARIOS)}")
        if self.env.num_envs != self.run.num_envs:
            raise ConfigError(f"env.num_envs={self.env.num_envs} differs from run.num_envs={self.run.num_envs}")
        recurrent = self.method == RECURRENT_METHOD
        if recurrent != (self.recurrent is not None):
            raise ConfigError(f"TrainConfig.recurrent={self.recurrent!r} with method {self.method!r}: "
                              f"{RECURRENT_METHOD} needs a RecurrentConfig (e.g. recurrent={{}}), every other method "
                              "None")
        if recurrent and self.privileged_critic:
            raise ConfigError(f"TrainConfig.privileged_critic=True: {RECURRENT_METHOD} reads no privileged "
                              "information; allowed: False")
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
        if self.method == RECURRENT_METHOD:  # each head reads its LSTM memory of the observations
            model = replace(model, actor_input="custom", critic_input="custom")
        run = self.run
        if run.run_name in (None, f"{run.experiment}_seed{run.seed}"):  # not chosen by the user: derive it
            tag = "_privcritic" if self.privileged_critic else ""
            run = replace(run, run_name=f"{self.method}_{self.scenario}{tag}_seed{run.seed}")
        run = replace(run, experiment=self.method)
        return replace(self, env=env, model=model, run=run)


def preset(method: str, scenario: str | None = None, seed: int = 0, timesteps: int = 1_000_000,
           out_dir: str = "runs", privileged_critic: bool | None = None, **run_fields: Any) -> TrainConfig:
    """The config of preset ``method`` (its ``PRESETS`` row; see ``TRAIN_PRESETS``) trained under ``scenario``
    (None: the preset's), with the critic's input (None: the preset's) and a :class:`RunConfig` of these fields
    (the env takes its ``num_envs``)."""
    if method not in TRAIN_PRESETS:
        raise ConfigError(f"TrainConfig.method={method!r} is unknown; allowed: {list(TRAIN_PRESETS)}")
    cfg = with_changes(TrainConfig(), PRESETS[method])
    run = RunConfig(seed=seed, total_timesteps=timesteps, out_dir=out_dir, **run_fields)
    priv = cfg.privileged_critic if privileged_critic is None else privileged_critic
    return replace(cfg, scenario=scenario or cfg.scenario, privileged_critic=priv,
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


def recurrent_ppo(scenario: str | None = None, **kwargs: Any) -> TrainConfig:
    """Recurrent PPO: an LSTM actor-critic over (o_t, a_{t-1}) by the shared PPO, truncated BPTT; no privileged
    information, no monitor (default scenario: attack-mix)."""
    return preset(RECURRENT_METHOD, scenario, **kwargs)


def build(cfg: TrainConfig) -> tuple[WaypointEnv, PPO | ZeroSumPPO, OnPolicyRunner]:
    """Assemble env, algorithm and runner of a resolved config (network init is seeded by ``cfg.run.seed``)."""
    seed_everything(cfg.run.seed)
    if cfg.method in ADVERSARIAL_METHODS:  # the adversary acts at the env's attack point
        attack_point = LearnedAttackInjector(cfg.env.num_envs, cfg.env.sim.ctrl_hz)
        env = WaypointEnv(cfg.env, injector=attack_point)
        ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model)
        alg: PPO | ZeroSumPPO = zero_sum_algorithm(cfg.method, ac, attack_point, cfg.adversary, cfg.ppo,
                                                   cfg.env.num_envs)
    elif cfg.method in TEACHER_METHODS:
        env = WaypointEnv(cfg.env)
        parts = teacher_parts(cfg.method, env.obs_dim, env.priv_dim, cfg.teacher, cfg.env.attack.drawn_specs,
                              cfg.run.seed)
        ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model, actor_features=parts.encoder)
        for aux in parts.aux_losses:
            aux.bind(ac)
        alg = PPO(ac, cfg.ppo, num_envs=cfg.env.num_envs, aux_losses=parts.aux_losses,
                  extra_modules=parts.extra_modules, defence=parts.defence, extras=parts.extras)
    elif cfg.method == RECURRENT_METHOD:
        env = WaypointEnv(cfg.env)
        ac = RecurrentActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model, cfg.recurrent)
        alg = RecurrentPPO(ac, cfg.ppo, num_envs=cfg.env.num_envs)
    else:
        env = WaypointEnv(cfg.env)
        ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, cfg.model)
        alg = PPO(ac, cfg.ppo, num_envs=cfg.env.num_envs)
    record = to_plain(cfg)
    if cfg.recurrent is None:  # the other methods' config.json and checkpoints stay as before the field existed
        del record["recurrent"]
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

