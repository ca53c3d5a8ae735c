"""The ``recompute`` reference defence: the executed action is the policy's own action recomputed from the latent.

``executed = clip(pi(l_t), -1, 1)``: under the paper's threat model the attacker writes the action between the
policy and the monitor and cannot touch the pipeline's latent, so a monitor that reads the latent the policy read
can always recompute the clean action and restore any attack exactly. This defence does just that. It is the
upper bound every learned monitor is measured against, and a shortcut check: a learned monitor that matches it
has learned to re-run the policy, not to infer the bias (docs/paper-mapping.md, threat models).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from asgard.defences.protocol import DefenceContext
from asgard.errors import ConfigError
from asgard.nets.actor_critic import ACTION_BOUND

__all__ = ["RecomputeDefence"]

class RecomputeDefence:
    """Ignores the received action and executes ``clip(actor(latent))``.

    Args:
        actor: the policy head, latent ``(N, D)`` -> action mean ``(N, 4)`` (a trained run's ``ActorCritic.actor``
            or an onboard pipeline's ``actor``).
    """

    def __init__(self, actor: nn.Module) -> None:
        self.actor = actor

    def reset(self, mask: np.ndarray) -> None:
        """No memory."""

    def take_rows(self, rows: np.ndarray) -> None:
        """No memory."""

    @torch.no_grad()
    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The recomputed clean action ``(N, 4)``, float64 (``received`` is not read)."""
        if context.latent is None:
            raise ConfigError("RecomputeDefence: the step's context has no latent; recompute re-runs the policy on "
                              "the latent it read (a pipeline without one cannot use it)")
        return self.actor(context.latent).clamp(-ACTION_BOUND, ACTION_BOUND).numpy().astype(np.float64)
