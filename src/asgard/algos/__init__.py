"""Learning algorithms: PPO (rollout storage, GAE, update) and its pieces; later, distillation.

Nothing here imports :mod:`asgard.nets` at runtime (the networks import the normaliser from here).
"""

from asgard.algos.hooks import ActionFilter, AuxLoss, StepContext
from asgard.algos.losses import clipped_surrogate, value_loss
from asgard.algos.normalizer import RunningNormalizer
from asgard.algos.ppo import PPO, LrSchedule, PPOConfig
from asgard.algos.protocol import OnPolicyAlgorithm
from asgard.algos.storage import Batch, RolloutStorage, compute_gae

__all__ = [
    "PPO",
    "ActionFilter",
    "AuxLoss",
    "Batch",
    "LrSchedule",
    "OnPolicyAlgorithm",
    "PPOConfig",
    "RolloutStorage",
    "RunningNormalizer",
    "StepContext",
    "clipped_surrogate",
    "compute_gae",
    "value_loss",
]
