"""Learning algorithms: PPO (rollout storage, GAE, update) and its pieces, and on-policy distillation.

The PPO modules import :mod:`asgard.nets` only for type checking (the networks import the normaliser from here);
distillation (:mod:`asgard.algos.distill`) reads the student encoder and the monitor losses from it at runtime,
so it is imported from its module, not here.
"""

from asgard.algos.hooks import AuxLoss
from asgard.algos.losses import clipped_surrogate, value_loss
from asgard.algos.normalizer import RunningNormalizer
from asgard.algos.ppo import PPO, LrSchedule, PPOConfig
from asgard.algos.protocol import OnPolicyAlgorithm
from asgard.algos.storage import Batch, RolloutStorage, compute_gae

__all__ = [
    "PPO",
    "AuxLoss",
    "Batch",
    "LrSchedule",
    "OnPolicyAlgorithm",
    "PPOConfig",
    "RolloutStorage",
    "RunningNormalizer",
    "clipped_surrogate",
    "compute_gae",
    "value_loss",
]
