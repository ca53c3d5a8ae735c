"""Recurrent PPO: the shared :class:`~asgard.algos.ppo.PPO` on a :class:`~asgard.nets.RecurrentActorCritic`.

Only what carries the recurrent state differs from PPO; the losses, epochs, minibatch loop, KL stop, gradient
clipping, reward scaling, GAE and checkpoints are PPO's own code:

* collection: each env's state (:class:`~asgard.nets.recurrent_actor_critic.RecurrentState`) is carried from step
  to step, across rollouts too, and zeroed exactly where an episode ended (terminated or truncated); the state at
  every chunk start is stored (:class:`~asgard.algos.recurrent_storage.RecurrentStorage`);
* bootstraps: the value of a truncated episode's final observation, and of the observation after the rollout, is
  read one step after the env's current state (the history that led to it);
* update: a minibatch is a group of whole chunks (``RecurrentConfig.bptt_steps`` steps each) rerun from their
  stored states, the state zeroed after each episode end inside a chunk (truncated BPTT); at the first minibatch
  of an update it recomputes the rollout's own log-probabilities and values (tested to 1e-5).

A checkpoint adds the rollout state (``memory/``), so a resumed run continues exactly.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from asgard.algos.ppo import PPO, PPOConfig
from asgard.algos.recurrent_storage import RecurrentStorage, SequenceBatch
from asgard.algos.storage import Batch
from asgard.errors import ConfigError
from asgard.nets.recurrent_actor_critic import RecurrentActorCritic, RecurrentState

__all__ = ["RecurrentPPO"]


class RecurrentPPO(PPO):
    """PPO of a recurrent actor-critic with truncated BPTT over stored chunks.

    Args:
        actor_critic: the recurrent actor-critic (its ``memory_cfg.bptt_steps`` is the chunk length).
        cfg: PPO's hyper-parameters; ``num_envs * n_steps / bptt_steps`` chunks must split into
            ``num_minibatches`` equal groups.
        num_envs: number of parallel envs N.
        kwargs: PPO's hooks (aux losses, extra modules, defence, extras).
    """

    ac: RecurrentActorCritic
    storage: RecurrentStorage

    def __init__(self, actor_critic: RecurrentActorCritic, cfg: PPOConfig | None = None, *, num_envs: int,
                 **kwargs: Any) -> None:
        if not isinstance(actor_critic, RecurrentActorCritic):
            raise ConfigError(f"RecurrentPPO needs a RecurrentActorCritic, got {type(actor_critic).__name__}; "
                              "use PPO for a stateless actor-critic")
        super().__init__(actor_critic, cfg, num_envs=num_envs, **kwargs)
        if self.storage.num_sequences % self.cfg.num_minibatches:
            raise ConfigError(f"RecurrentPPO: {self.num_envs} envs x {self.storage.num_chunks} chunks of "
                              f"{self.storage.bptt_steps} steps = {self.storage.num_sequences} chunks are not "
                              f"divisible by PPOConfig.num_minibatches={self.cfg.num_minibatches}")
        self.state = actor_critic.zero_state(self.num_envs)
        """Each env's recurrent state before its next step (zeros at an episode's start)."""

    # ---- the recurrent forms of PPO's hooks ----
    def _new_storage(self, extras: Mapping[str, int] | None) -> RecurrentStorage:
        m = self.ac.memory_cfg
        return RecurrentStorage(self.cfg.n_steps, self.num_envs, self.ac.obs_dim, self.ac.priv_dim, self.ac.act_dim,
                                [(m.layers, m.hidden)] * len(RecurrentState._fields), m.bptt_steps, extras)

    def _policy_step(self, obs_n: torch.Tensor, priv_n: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if self.storage.at_chunk_start:
            self.storage.begin_chunk(self.state)
        features, mean, value, self.state = self.ac.step(obs_n, self.state)
        return features, mean, value

    def _value_of(self, obs_n: torch.Tensor, priv_n: torch.Tensor, idx: torch.Tensor | None) -> torch.Tensor:
        return self.ac.value_step(obs_n, self.state if idx is None else self.state.rows(idx))

    def _end_episodes(self, done: torch.Tensor) -> None:
        if bool(done.any()):
            self.state = self.state.reset(done)

    def _minibatch_forward(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        if not isinstance(batch, SequenceBatch):
            raise ConfigError(f"RecurrentPPO: minibatches must be SequenceBatch chunks, got {type(batch).__name__}")
        obs = batch.obs.view(batch.seq_len, -1, batch.obs.shape[-1])  # (L, B, obs_dim)
        return self.ac.sequences(obs, RecurrentState(*batch.state), batch.dones)

    # ---- state ----
    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """PPO's tensors and metadata, and the rollout state (``memory/<actor_h|actor_c|critic_h|critic_c>``)."""
        tensors, meta = super().save()
        tensors.update({f"memory/{name}": t.clone() for name, t in self.state._asdict().items()})
        return tensors, meta

    def load(self, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any], source: str = "checkpoint") -> None:
        """Restore :meth:`save` output; a missing key or a wrong shape raises ConfigError."""
        super().load(tensors, meta, source)
        restored = []
        for name, want in self.state._asdict().items():
            key = f"memory/{name}"
            if key not in tensors:
                raise ConfigError(f"{source}: missing key {key!r} (shape {tuple(want.shape)})")
            if tensors[key].shape != want.shape or tensors[key].dtype != want.dtype:
                raise ConfigError(f"{source}: key {key!r} has shape {tuple(tensors[key].shape)} {tensors[key].dtype}; "
                                  f"expected {tuple(want.shape)} {want.dtype}")
            restored.append(tensors[key].clone())
        self.state = RecurrentState(*restored)
