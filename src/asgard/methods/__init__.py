"""Methods as presets of one training config: Baseline-RL (later: ASGARD and ARMOR teachers and students)."""

from asgard.methods.scenarios import SCENARIOS, scenario_attacks
from asgard.methods.training import METHODS, TrainConfig, baseline_rl, build, load_train_config, train

__all__ = ["METHODS", "SCENARIOS", "TrainConfig", "baseline_rl", "build", "load_train_config", "scenario_attacks",
           "train"]
