"""The student phase: the ASGARD student and the ARMOR student, distilled on-policy from a trained teacher run.

* ``asgard-student``: LSTM student encoder + the ASGARD student monitor, distilled from an ``asgard-teacher``
  run; the teacher's policy and expected-state head F are reused frozen. Onboard pipeline: student encoder ->
  policy -> [attack point] -> student monitor.
* ``armor-student``: the same encoder distillation from an ``armor-teacher`` run; no monitor (the attacked
  action reaches the actuators).

The attacks during distillation are the teacher run's training scenario (from its saved
:class:`~asgard.methods.training.TrainConfig`) with ``StudentConfig.p_attack``. A run directory looks like a
teacher's (the shared :class:`~asgard.runner.OnPolicyRunner` writes it)::

    config.json   {"run", "algorithm" (DistillConfig), "env" (sizes), "student" (StudentConfig less its run:
                   method, teacher run path, ...), "teacher" (its method, checkpoint, weight hash, TrainConfig)}
    metrics.csv   loss/feat, loss/act, loss/attack_ce, loss/kl, loss/monitor, loss/total, diag/..., and
                  train/episode_return, episode/success ... of the student-driven episodes against timesteps
    checkpoints/iter_NNNNNN.{safetensors,json}

Distillation is refused (``ConfigError``) when the teacher run is missing, is not a teacher run, has no
checkpoint, or is the wrong kind (an asgard-student needs an asgard-teacher, an armor-student an
armor-teacher).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from asgard.algos.distill import Distillation, DistillConfig, DistillHook, FrozenTeacher
from asgard.defences.blind import BlindMonitor, BlindMonitorConfig
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.methods.blind_monitor import BlindMonitorHook
from asgard.methods.policy import TeacherController, checkpoint_of, load_policy
from asgard.methods.scenarios import SCENARIOS, scenario_attacks
from asgard.methods.student_monitor import StudentMonitorHook
from asgard.methods.teacher import TEACHER_METHODS, SyntheticAttacks
from asgard.methods.training import PRESETS, TrainConfig, load_train_config
from asgard.nets import Monitor, StudentEncoder, StudentEncoderConfig
from asgard.runner import OnPolicyRunner, RunConfig
from asgard.threat import ThreatModel
from asgard.utils.config import from_plain, to_plain, with_changes
from asgard.utils.seeding import seed_everything

__all__ = [
    "STUDENT_METHODS",
    "TEACHER_OF",
    "StudentConfig",
    "armor_student",
    "asgard_student",
    "build_student",
    "is_student_run",
    "load_student_config",
    "load_teacher",
    "student_preset",
    "train_student",
]

STUDENT_METHODS: tuple[str, ...] = ("asgard-student", "armor-student")
"""Methods built by this module."""
TEACHER_OF: dict[str, str] = {"asgard-student": "asgard-teacher", "armor-student": "armor-teacher"}
"""The teacher method each student distils from."""


@dataclass(frozen=True)
class StudentConfig:
    """Everything that defines one distillation run."""

    method: str = "asgard-student"
    """Which student (see ``STUDENT_METHODS``)."""
    teacher: str = ""
    """Run directory of the trained teacher (``asgard-teacher`` for asgard-student, ``armor-teacher`` for
    armor-student)."""
    scenario: str | None = None
    """Distillation attacks (see ``SCENARIOS``); None: the teacher run's training scenario."""
    p_attack: float = 0.5
    """Probability that a distillation episode is attacked (not used by ``nominal``)."""
    encoder: StudentEncoderConfig = field(default_factory=StudentEncoderConfig)
    """The LSTM student encoder (one recurrent step per control step, 15-d latent; its BPTT length is
    ``distill.n_steps``, 80)."""
    distill: DistillConfig = field(default_factory=DistillConfig)
    """Rollout length, epochs, minibatches, learning rate and loss weights."""
    init_monitor_from_teacher: bool = True
    """Start the student monitor (same architecture as the teacher's) from the teacher monitor's weights."""
    threat: ThreatModel = field(default_factory=ThreatModel)
    """The threat model of the distillation rollouts (:mod:`asgard.threat`; it replaces the teacher env's). Under
    ``blind-monitor`` the ASGARD student's defence is a blind monitor (:mod:`asgard.methods.blind_monitor`)
    instead of the student monitor, and the student's history holds its own clean actions (unless ``echo``)."""
    blind_monitor: BlindMonitorConfig = field(default_factory=BlindMonitorConfig)
    """The blind monitor's architecture (asgard-student under ``blind-monitor`` only)."""
    env: EnvConfig = field(default_factory=lambda: EnvConfig(num_envs=64))
    """The env; :meth:`resolved` replaces it by the teacher's, with this run's size, attacks and threat model."""
    run: RunConfig = field(default_factory=lambda: RunConfig(num_envs=64))
    """Budget, seed, output folder (64 envs, as the teachers and the CLI)."""

    def __post_init__(self) -> None:
        if self.method not in STUDENT_METHODS:
            raise ConfigError(f"StudentConfig.method={self.method!r} is unknown; allowed: {list(STUDENT_METHODS)}")
        if not isinstance(self.teacher, str | Path) or not str(self.teacher):
            raise ConfigError(f"StudentConfig.teacher is empty: {self.method} distils from a trained "
                              f"{TEACHER_OF[self.method]} run; give its run directory")
        object.__setattr__(self, "teacher", str(self.teacher))
        if self.scenario is not None and self.scenario not in SCENARIOS:
            raise ConfigError(f"StudentConfig.scenario={self.scenario!r} is unknown; allowed: {list(SCENARIOS)} "
                              "or None (the teacher's)")
        p = self.p_attack
        if isinstance(p, bool) or not isinstance(p, int | float) or not math.isfinite(p) or not 0 <= p <= 1:
            raise ConfigError(f"StudentConfig.p_attack={p!r} must be a number in [0, 1]")
        if self.env.num_envs != self.run.num_envs:
            raise ConfigError(f"env.num_envs={self.env.num_envs} differs from run.num_envs={self.run.num_envs}")
        if not isinstance(self.init_monitor_from_teacher, bool):
            raise ConfigError(f"StudentConfig.init_monitor_from_teacher={self.init_monitor_from_teacher!r} "
                              "must be True or False")

    def resolved(self) -> StudentConfig:
        """The config with the teacher's env and scenario, the attacks and the run name filled in.

        Raises:
            ConfigError: the teacher run is missing or not a teacher of the right kind.
        """
        teacher_cfg = load_teacher_config(self.teacher, self.method)
        scenario = self.scenario or teacher_cfg.scenario
        env = replace(teacher_cfg.env, num_envs=self.run.num_envs, attack=scenario_attacks(scenario, self.p_attack),
                      clean_next_state=False, threat=self.threat)
        run = self.run
        if run.run_name in (None, f"{run.experiment}_seed{run.seed}"):  # not chosen by the user: derive it
            run = replace(run, run_name=f"{self.method}_{scenario}_seed{run.seed}")
        run = replace(run, experiment=self.method)
        return replace(self, scenario=scenario, env=env, run=run)


def student_preset(method: str, teacher: str | Path, seed: int = 0, timesteps: int = 1_000_000,
                   out_dir: str = "runs", scenario: str | None = None, p_attack: float = 0.5,
                   num_envs: int | None = None, **run_fields: Any) -> StudentConfig:
    """The config of student ``method`` (its ``PRESETS`` row) distilled from the teacher run ``teacher``, with a
    :class:`RunConfig` of these fields (``num_envs`` None: the config's default, 64, as the teachers and the CLI;
    the env takes it)."""
    if method not in STUDENT_METHODS:
        raise ConfigError(f"StudentConfig.method={method!r} is unknown; allowed: {list(STUDENT_METHODS)}")
    cfg = with_changes(StudentConfig(teacher=str(teacher)), PRESETS[method])
    num_envs = cfg.run.num_envs if num_envs is None else num_envs
    run = RunConfig(seed=seed, total_timesteps=timesteps, out_dir=out_dir, num_envs=num_envs, **run_fields)
    return replace(cfg, scenario=scenario, p_attack=p_attack, env=replace(cfg.env, num_envs=num_envs), run=run)


def asgard_student(teacher: str | Path, **kwargs: Any) -> StudentConfig:
    """The ASGARD student: LSTM encoder + student monitor from an asgard-teacher run."""
    return student_preset("asgard-student", teacher, **kwargs)


def armor_student(teacher: str | Path, **kwargs: Any) -> StudentConfig:
    """The ARMOR student: LSTM encoder from an armor-teacher run; no monitor."""
    return student_preset("armor-student", teacher, **kwargs)


# ----------------------------------------------------------------------------- runs
def _read_run_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / "config.json"
    if not Path(run_dir).is_dir():
        raise ConfigError(f"{run_dir} does not exist (expected a run directory)")
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"{path} is not valid JSON: {err}") from None


def is_student_run(run_dir: Path | str) -> bool:
    """Whether ``run_dir`` holds a student run (its config.json has a ``student`` section)."""
    try:
        return "student" in _read_run_config(Path(run_dir))
    except ConfigError:
        return False


def load_student_config(run_dir: Path | str) -> StudentConfig:
    """The resolved :class:`StudentConfig` saved in a student run directory."""
    data = _read_run_config(Path(run_dir))
    if "student" not in data:
        raise ConfigError(f"{run_dir} is not a student run (its config.json has no 'student' section)")
    return from_plain(StudentConfig, {**data["student"], "run": data["run"]})


def load_teacher_config(teacher_run: Path | str, method: str | None = None) -> TrainConfig:
    """The teacher run's :class:`TrainConfig`, checked to be a teacher (of ``method``'s kind when given).

    Raises:
        ConfigError: missing run, not a teacher run, or the wrong teacher for ``method``.
    """
    run_dir = Path(teacher_run)
    what = f"{method} " if method else ""
    if not run_dir.is_dir():
        raise ConfigError(f"teacher run {run_dir} does not exist: a {what}student distils from a trained "
                          f"{TEACHER_OF.get(method or '', 'teacher')} run (train one with `asgard train`)")
    data = _read_run_config(run_dir)
    if "student" in data:
        raise ConfigError(f"{run_dir} is a student run ({data['student'].get('method')}), not a teacher run")
    try:
        cfg = load_train_config(run_dir)
    except (ConfigError, TypeError, KeyError) as err:
        raise ConfigError(f"{run_dir} is not a training run of a teacher: {err}") from None
    if cfg.method not in TEACHER_METHODS:
        raise ConfigError(f"{run_dir} is a {cfg.method} run, not a teacher; students distil from "
                          f"{list(TEACHER_METHODS)} runs")
    if method is not None and TEACHER_OF[method] != cfg.method:
        raise ConfigError(f"{method} distils from an {TEACHER_OF[method]} run, but {run_dir} is an "
                          f"{cfg.method} run")
    return cfg


def load_teacher(teacher_run: Path | str, method: str | None = None) -> tuple[FrozenTeacher, TrainConfig, Path]:
    """The frozen teacher of a run (its latest checkpoint), its TrainConfig and the checkpoint's path."""
    cfg = load_teacher_config(teacher_run, method)
    ckpt = checkpoint_of(Path(teacher_run))
    controller, _ = load_policy(Path(teacher_run))
    if not isinstance(controller, TeacherController):
        raise ConfigError(f"{teacher_run}: expected a teacher pipeline, got {type(controller).__name__}")
    return FrozenTeacher(controller.model, controller.head, controller.monitor), cfg, ckpt


def build_student(cfg: StudentConfig) -> tuple[WaypointEnv, Distillation, OnPolicyRunner]:
    """Assemble env, distillation algorithm and runner of a resolved :class:`StudentConfig`."""
    teacher, teacher_cfg, ckpt = load_teacher(cfg.teacher, cfg.method)
    seed_everything(cfg.run.seed)  # reproducible initial student weights
    student = StudentEncoder(cfg.encoder)
    norm = teacher.model.obs_normalizer
    if norm.enabled:
        student.set_observation_stats(norm.mean, norm.var, norm.eps)
    hooks: list[DistillHook] = []
    if cfg.method == "asgard-student" and cfg.threat.blind:  # the monitor is on the actuator side: a blind one
        hooks.append(BlindMonitorHook(BlindMonitor(cfg.blind_monitor), cfg.distill))
    elif cfg.method == "asgard-student":
        assert teacher.monitor is not None
        # the student monitor loss trains the student monitor only (the encoder learns from L_feat, L_act, ...)
        monitor = Monitor(student.out_dim, cfg=replace(teacher_cfg.teacher.monitor, detach_inputs=True))
        if cfg.init_monitor_from_teacher:
            monitor.load_state_dict(teacher.monitor.state_dict())
        specs = cfg.env.attack.drawn_specs
        synthetic = SyntheticAttacks(specs, seed=cfg.run.seed) if specs else None
        hooks.append(StudentMonitorHook(teacher, monitor, cfg.distill, synthetic))
    alg = Distillation(teacher, student, cfg.distill, num_envs=cfg.run.num_envs, hooks=hooks, threat=cfg.threat)
    env = WaypointEnv(cfg.env)
    teacher_info = {"run": cfg.teacher, "method": teacher_cfg.method, "checkpoint": ckpt.name,
                    "sha256": alg.fingerprint, "train": to_plain(teacher_cfg)}
    # the run section is recorded (and checked on resume, less its volatile fields) by the runner itself
    student = {k: v for k, v in to_plain(cfg).items() if k != "run"}
    runner = OnPolicyRunner(env, alg, cfg.run, configs={"student": student, "teacher": teacher_info})
    return env, alg, runner


def train_student(cfg: StudentConfig) -> Path:
    """Distil (or resume) one student run; returns its run directory."""
    cfg = cfg.resolved()
    if cfg.run.torch_threads is not None:
        torch.set_num_threads(cfg.run.torch_threads)
    _, _, runner = build_student(cfg)
    runner.learn()
    return Path(cfg.run.run_dir)
