"""Methods as presets of one training config: Baseline-RL, the ASGARD and ARMOR teachers, Recurrent PPO."""

from asgard.methods.scenarios import SCENARIOS, scenario_attacks
from asgard.methods.teacher import TEACHER_METHODS, TeacherConfig
from asgard.methods.training import (
    METHODS,
    TrainConfig,
    armor_teacher,
    asgard_teacher,
    baseline_rl,
    build,
    load_train_config,
    preset,
    recurrent_ppo,
    train,
)

__all__ = ["METHODS", "SCENARIOS", "TEACHER_METHODS", "TeacherConfig", "TrainConfig", "armor_teacher",
           "asgard_teacher", "baseline_rl", "build", "load_train_config", "preset", "recurrent_ppo", "scenario_attacks",
           "train"]
