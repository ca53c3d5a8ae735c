"""Rollout storage of a recurrent policy: :class:`~asgard.algos.storage.RolloutStorage` read as sequence chunks.

The rollout's ``T`` steps per env are cut into ``C = T / L`` chunks of ``L`` steps (``L``: the truncated-BPTT
length). While collecting, the policy's recurrent state at each chunk's first step is stored
(:meth:`RecurrentStorage.begin_chunk`); the update reads minibatches of whole chunks (:class:`SequenceBatch`:
a random group of ``N * C / num_minibatches`` chunks, every step of each), which the policy reruns from those
stored states, its state zeroed after each step where an episode ended (``dones``). Returns and advantages are
the parent's (GAE over the whole rollout, normalised over it).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import torch

from asgard.algos.storage import Batch, RolloutStorage
from asgard.errors import ConfigError

__all__ = ["RecurrentStorage", "SequenceBatch"]


@dataclass(kw_only=True)
class SequenceBatch(Batch):
    """A minibatch of ``B`` whole chunks of ``L`` steps; every per-sample field of :class:`Batch` is flat
    ``(L * B, ...)`` in row ``t * B + b`` (step t of chunk b)."""

    dones: torch.Tensor
    """``(L, B)`` bool: the episode ended at this step (the state is zeroed before the next)."""
    state: tuple[torch.Tensor, ...]
    """The recurrent state at each chunk's first step, each tensor ``(B, ...)``."""
    seq_len: int
    """L, steps per chunk."""


class RecurrentStorage(RolloutStorage):
    """A :class:`RolloutStorage` that also keeps the recurrent state at every chunk start and yields chunks.

    Args:
        num_steps, num_envs, obs_dim, priv_dim, act_dim, extras: as :class:`RolloutStorage`.
        state_shapes: per-env shape of each recurrent state tensor (e.g. four ``(layers, hidden)``: h and c of
            two LSTMs).
        bptt_steps: L, steps per chunk; must divide ``num_steps``.
    """

    def __init__(self, num_steps: int, num_envs: int, obs_dim: int, priv_dim: int, act_dim: int,
                 state_shapes: Sequence[tuple[int, ...]], bptt_steps: int,
                 extras: Mapping[str, int] | None = None) -> None:
        super().__init__(num_steps, num_envs, obs_dim, priv_dim, act_dim, extras)
        if bptt_steps <= 0 or num_steps % bptt_steps:
            raise ConfigError(f"RecurrentStorage: the rollout's {num_steps} steps per env are not a whole number of "
                              f"chunks of bptt_steps={bptt_steps}; choose a divisor of PPOConfig.n_steps")
        self.bptt_steps = int(bptt_steps)
        self.num_chunks = num_steps // self.bptt_steps
        self.chunk_states = tuple(torch.zeros(self.num_chunks, num_envs, *shape) for shape in state_shapes)
        """Each recurrent state tensor at every chunk's first step, ``(C, N, ...)``."""
        self._begun = -1

    @property
    def num_sequences(self) -> int:
        """Chunks in the rollout, ``N * C``."""
        return self.num_envs * self.num_chunks

    @property
    def at_chunk_start(self) -> bool:
        """The next step to write is a chunk's first."""
        return self.step % self.bptt_steps == 0 and not self._half and not self.full

    def clear(self) -> None:
        """Start a new rollout."""
        super().clear()
        self._begun = -1

    def begin_chunk(self, state: Sequence[torch.Tensor]) -> None:
        """Store the recurrent state (each ``(N, ...)``) the chunk starting at the current step starts from."""
        if not self.at_chunk_start:
            raise RuntimeError(f"RecurrentStorage.begin_chunk at step {self.step}: chunks start every "
                               f"{self.bptt_steps} steps, before the step's policy half")
        c = self.step // self.bptt_steps
        for buf, t in zip(self.chunk_states, state, strict=True):
            buf[c].copy_(t)
        self._begun = c

    def add_policy_step(self, obs: torch.Tensor, privileged: torch.Tensor, actions: torch.Tensor,
                        clean_actions: torch.Tensor, log_probs: torch.Tensor, values: torch.Tensor) -> None:
        """As :meth:`RolloutStorage.add_policy_step`; refused at a chunk start whose state was not stored."""
        if not self.full and self.step % self.bptt_steps == 0 and self._begun != self.step // self.bptt_steps:
            raise RuntimeError(f"RecurrentStorage: step {self.step} starts a chunk; store its recurrent state with "
                               "begin_chunk first")
        super().add_policy_step(obs, privileged, actions, clean_actions, log_probs, values)

    def _chunks(self, x: torch.Tensor) -> torch.Tensor:
        """``(T, N, ...)`` -> ``(L, C * N, ...)``, chunk ``s = c * N + n``."""
        c, n, rest = self.num_chunks, self.num_envs, x.shape[2:]
        return x.view(c, self.bptt_steps, n, *rest).transpose(0, 1).reshape(self.bptt_steps, c * n, *rest)

    def minibatches(self, num_minibatches: int, generator: torch.Generator | None = None) -> Iterator[SequenceBatch]:
        """Yield ``num_minibatches`` random, disjoint groups of whole chunks covering the rollout once."""
        total = self.num_sequences
        if num_minibatches <= 0 or total % num_minibatches:
            raise ConfigError(f"RecurrentStorage: {self.num_envs} envs x {self.num_chunks} chunks = {total} chunks are "
                              f"not divisible into num_minibatches={num_minibatches} groups")
        size = total // num_minibatches
        length = self.bptt_steps
        perm = torch.randperm(total, generator=generator)
        fields = {
            "obs": self.obs, "privileged": self.privileged, "actions": self.actions,
            "clean_actions": self.clean_actions, "old_log_probs": self.log_probs, "old_values": self.values,
            "returns": self.returns, "advantages": self.advantages,
        }
        chunked = {k: self._chunks(v) for k, v in fields.items()}
        extras = {k: self._chunks(v) for k, v in self.extras.items()}
        dones = self._chunks(self.dones)
        states = [s.reshape(total, *s.shape[2:]) for s in self.chunk_states]

        def pick(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
            return x.index_select(1, idx).reshape(length * size, *x.shape[2:])

        for i in range(num_minibatches):
            idx = perm[i * size : (i + 1) * size]
            yield SequenceBatch(
                **{k: pick(v, idx) for k, v in chunked.items()},
                extras={k: pick(v, idx) for k, v in extras.items()},
                dones=dones.index_select(1, idx),
                state=tuple(s.index_select(0, idx) for s in states),
                seq_len=length,
            )
