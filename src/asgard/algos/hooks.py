"""Extension points of the PPO update, so later methods (VAE encoder, expected-state head, monitor) reuse it.

- **Auxiliary losses** (:class:`AuxLoss`): callables ``aux_loss(batch) -> {name: scalar tensor}``. Every term is
  added (unweighted: weight inside the callable) to the PPO loss of each minibatch and logged as
  ``loss/<name>``; a name starting with ``diag/`` is a diagnostic, logged under that name and not optimised.
  Parameters they train live either in the actor-critic (e.g. an encoder used as its features
  module) or in ``extra_modules`` given to :class:`~asgard.algos.ppo.PPO`, which adds them to the optimiser and
  to the checkpoint.
- **Defence**: a :class:`~asgard.defences.Defence` given to :class:`~asgard.algos.ppo.PPO` acts in the env,
  after its attack point (the ASGARD monitor): :meth:`~asgard.algos.ppo.PPO.act` returns the clean action with
  the step's :class:`~asgard.defences.DefenceContext` (the raw observation and the actor's features, the
  latent), and the runner calls ``env.step(out.clean, alg.defence, out.context)``. The rollout stores the policy's
  raw sample and its log-probability (the PPO ratio is the policy's) and the clean action
  (``Batch.clean_actions``); per-step fields a loss needs from the env (the received action, the clean next
  state) are registered as ``extras`` and read from the env's ``info``.
- **Features module**: see :mod:`asgard.nets.actor_critic` (the actor's input may be an encoder's output).
"""

from __future__ import annotations

from typing import Protocol

import torch

from asgard.algos.storage import Batch


class AuxLoss(Protocol):
    """An extra loss on a PPO minibatch; returns named scalar tensors that are summed into the loss."""

    def __call__(self, batch: Batch) -> dict[str, torch.Tensor]: ...
