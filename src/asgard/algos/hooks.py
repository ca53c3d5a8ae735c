"""Extension points of the PPO update, so later methods (VAE encoder, expected-state head, monitor) reuse it.

- **Auxiliary losses** (:class:`AuxLoss`): callables ``aux_loss(batch) -> {name: scalar tensor}``. Every term is
  added (unweighted: weight inside the callable) to the PPO loss of each minibatch and logged as
  ``loss/<name>``; a name starting with ``diag/`` is a diagnostic, logged under that name and not optimised.
  Parameters they train live either in the actor-critic (e.g. an encoder used as its features
  module) or in ``extra_modules`` given to :class:`~asgard.algos.ppo.PPO`, which adds them to the optimiser and
  to the checkpoint.
- **Action filter** (:class:`ActionFilter`): a callable between the policy and the env,
  ``filter(action, ctx) -> executed action``. ``action`` is the policy's clean action (its sample clipped to
  [-1, 1]); the rollout still stores the policy's own raw sample and its log-probability, so the PPO ratio is
  the policy's; the executed action is stored separately (``Batch.executed_actions``). A filter may also
  record per-step tensors for its own loss by writing ``ctx.store[name] = tensor (N, dim)`` for a name
  registered as an extra of the PPO storage.
- **Env-side filter**: an algorithm may expose ``env_filter`` (received action (N, 4) numpy -> executed action);
  the runner passes it to ``env.step(action, env_filter)``, so it acts *after* the env's attack injector (the
  ASGARD monitor). PPO's own ``action_filter`` acts before the env, i.e. before any attack.
- **Features module**: see :mod:`asgard.nets.actor_critic` (the actor's input may be an encoder's output).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import torch

from asgard.algos.storage import Batch


class AuxLoss(Protocol):
    """An extra loss on a PPO minibatch; returns named scalar tensors that are summed into the loss."""

    def __call__(self, batch: Batch) -> dict[str, torch.Tensor]: ...


@dataclass
class StepContext:
    """What an action filter may read (and record) at one rollout step; all tensors ``(N, ...)``."""

    obs: torch.Tensor
    """Raw observation from the env."""
    privileged: torch.Tensor
    """Raw privileged info."""
    obs_normalized: torch.Tensor
    """The observation as the policy saw it (normalised)."""
    privileged_normalized: torch.Tensor
    """The privileged info as the policy saw it."""
    store: dict[str, torch.Tensor] = field(default_factory=dict)
    """Write here per-step tensors to keep in the rollout (names must be registered extras)."""


class ActionFilter(Protocol):
    """Maps the policy's clean action ``(N, act_dim)`` to the action sent to the env (e.g. attack + monitor)."""

    def __call__(self, action: torch.Tensor, ctx: StepContext) -> torch.Tensor: ...
