"""The recurrent actor-critic of Recurrent PPO: an LSTM memory under each head of the MLP actor-critic.

What it reads. The policy observation o_t of :data:`asgard.layout.OBS` (20), which already holds the policy's own
previous clean action a_{t-1} (``prev_action``): an LSTM over the observations is an LSTM over (o_t, a_{t-1}).
It never reads the privileged attack information x_t (the critic neither: no privileged critic) nor the action
after the attack point; a persistent attack shows to it only as states that stop following its commands, which
is what it has to infer the bias from.

Structure. :class:`ActorCritic` with a :class:`LSTMFeatures` module as each head's features: the actor and the
critic each have their own LSTM (as rsl_rl's ``ActorCriticRecurrent`` and SB3-contrib's ``RecurrentPPO`` by
default), so the value loss never shapes the deployed memory; with ``RecurrentConfig.obs_skip`` a head reads
``[LSTM output, o_t]``, the Baseline-RL MLP's input plus the memory. The Gaussian, its log-std, the observation
normaliser, the MLP heads and their initialisation are :class:`ActorCritic`'s own.

Two forms of the same function (tested equal to 1e-5):

* stateful, for rollouts and deployment: :meth:`RecurrentActorCritic.step`, one LSTM step per control step from
  each env's carried state (:class:`RecurrentState`), zeroed where an episode ends;
* sequences, for the PPO update: :meth:`RecurrentActorCritic.sequences` over stored ``(L, B)`` chunks from the
  states stored at each chunk's start, the state zeroed after each episode end inside a chunk
  (:func:`asgard.nets.student.lstm_sequences`).

Recurrent state tensors are batch-first, ``(B, layers, hidden)``, as the student's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from asgard.errors import ConfigError
from asgard.nets.actor_critic import ActorCritic, ActorCriticConfig
from asgard.nets.encoder import check_positive_int
from asgard.nets.student import Hidden, lstm_sequences

__all__ = ["LSTMFeatures", "RecurrentActorCritic", "RecurrentConfig", "RecurrentState", "zero_rows"]


@dataclass(frozen=True)
class RecurrentConfig:
    """The memory of Recurrent PPO and the truncated BPTT that trains it."""

    hidden: int = 64
    """LSTM units of each memory (actor and critic)."""
    layers: int = 1
    """Stacked LSTM layers of each memory."""
    bptt_steps: int = 32
    """Truncated-BPTT length, env steps: each env's rollout (``PPOConfig.n_steps``, which it must divide) is cut
    into chunks of this many steps, each run from the recurrent state stored at its start; a minibatch is a group
    of chunks, and gradients reach back at most this far."""
    obs_skip: bool = True
    """Each head reads the normalised observation beside its LSTM's output (False: the LSTM output alone)."""

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "bptt_steps"):
            check_positive_int(f"RecurrentConfig.{name}", getattr(self, name))
        if not isinstance(self.obs_skip, bool):
            raise ConfigError(f"RecurrentConfig.obs_skip={self.obs_skip!r} must be True or False")


class RecurrentState(NamedTuple):
    """The recurrent state of N envs: each memory's ``(h, c)``, every tensor ``(N, layers, hidden)``."""

    actor_h: torch.Tensor
    actor_c: torch.Tensor
    critic_h: torch.Tensor
    critic_c: torch.Tensor

    @property
    def actor(self) -> Hidden:
        """The actor memory's ``(h, c)``."""
        return self.actor_h, self.actor_c

    @property
    def critic(self) -> Hidden:
        """The critic memory's ``(h, c)``."""
        return self.critic_h, self.critic_c

    def rows(self, idx: torch.Tensor) -> RecurrentState:
        """The state of the envs ``idx``."""
        return RecurrentState(*(t.index_select(0, idx) for t in self))

    def reset(self, mask: torch.Tensor) -> RecurrentState:
        """The state with the envs in ``mask`` ``(N,)`` bool zeroed (new episodes), the others unchanged."""
        return RecurrentState(*(zero_rows(t, mask) for t in self))


def zero_rows(t: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``t`` ``(N, ...)`` with the rows in ``mask`` ``(N,)`` bool set to 0 (where, not a product: a NaN row is
    cleared too)."""
    m = mask.to(torch.bool).view(-1, *([1] * (t.ndim - 1)))
    return torch.where(m, 0.0, t)


class LSTMFeatures(nn.Module):
    """A head's memory: ``[LSTM output, x]`` (``obs_skip``) or the LSTM output, one step or over chunks.

    Args:
        in_dim: input size (the normalised observation).
        cfg: units, layers and the skip connection.
    """

    def __init__(self, in_dim: int, cfg: RecurrentConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.in_dim = check_positive_int("LSTMFeatures.in_dim", in_dim)
        self.lstm = nn.LSTM(in_dim, cfg.hidden, cfg.layers)  # time first
        self.out_dim = cfg.hidden + (in_dim if cfg.obs_skip else 0)

    def zero_hidden(self, batch: int) -> Hidden:
        """A zero ``(h, c)``, each ``(batch, layers, hidden)``."""
        shape = (batch, self.cfg.layers, self.cfg.hidden)
        return torch.zeros(shape), torch.zeros(shape)

    def _out(self, memory: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return torch.cat((memory, x), dim=-1) if self.cfg.obs_skip else memory

    def step(self, x: torch.Tensor, hidden: Hidden) -> tuple[torch.Tensor, Hidden]:
        """Features ``(B, out_dim)`` of one step of inputs ``x (B, in_dim)`` from ``hidden``, and the new state."""
        h, c = (t.transpose(0, 1).contiguous() for t in hidden)  # (layers, B, hidden)
        out, (h, c) = self.lstm(x[None], (h, c))  # (1, B, hidden)
        return self._out(out[0], x), (h.transpose(0, 1), c.transpose(0, 1))

    def sequences(self, x: torch.Tensor, hidden: Hidden, dones: torch.Tensor) -> torch.Tensor:
        """Features of every step of ``x (L, B, in_dim)``, flat ``(L * B, out_dim)`` in row ``t * B + b``: the
        LSTM run from ``hidden`` (each ``(B, layers, hidden)``), zeroed after each step where ``dones (L, B)``."""
        memory = lstm_sequences(self.lstm, x, hidden, dones)
        return self._out(memory, x.reshape(-1, x.shape[-1]))

    def forward(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """Refused: the features depend on the recurrent state (use :meth:`step` or :meth:`sequences`)."""
        raise ConfigError("LSTMFeatures is recurrent: call step(x, hidden) or sequences(x, hidden, dones), "
                          "(RecurrentActorCritic.step / .sequences), not the stateless forward")


class RecurrentActorCritic(ActorCritic):
    """:class:`ActorCritic` whose actor and critic each read an LSTM memory of the observations.

    Args:
        obs_dim, priv_dim, act_dim: sizes (``priv_dim`` is stored for the rollout's shapes; never read).
        cfg: the MLP heads, the Gaussian and the normaliser; ``actor_input`` and ``critic_input`` must be
            ``custom`` (the memories are the features modules).
        memory: the LSTMs.
    """

    actor_features: LSTMFeatures
    critic_features: LSTMFeatures

    def __init__(self, obs_dim: int, priv_dim: int, act_dim: int, cfg: ActorCriticConfig,
                 memory: RecurrentConfig | None = None) -> None:
        memory = memory or RecurrentConfig()
        super().__init__(obs_dim, priv_dim, act_dim, cfg, actor_features=LSTMFeatures(obs_dim, memory),
                         critic_features=LSTMFeatures(obs_dim, memory))
        self.memory_cfg = memory

    def zero_state(self, batch: int) -> RecurrentState:
        """The state of ``batch`` envs at an episode's start (zeros)."""
        return RecurrentState(*self.actor_features.zero_hidden(batch), *self.critic_features.zero_hidden(batch))

    def check_state(self, state: RecurrentState, batch: int, where: str) -> RecurrentState:
        """``state`` as a :class:`RecurrentState`, or a ConfigError naming the shapes."""
        want = (batch, self.memory_cfg.layers, self.memory_cfg.hidden)
        if len(state) != 4 or any(tuple(t.shape) != want for t in state):
            raise ConfigError(f"{where}: state has shapes {[tuple(t.shape) for t in state]}; expected 4 tensors "
                              f"(actor h, c, critic h, c), each {want} (B, RecurrentConfig.layers, .hidden)")
        return RecurrentState(*state)

    def step(self, obs: torch.Tensor, state: RecurrentState
             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, RecurrentState]:
        """One step from normalised ``obs (B, obs_dim)``: the actor's features, the action mean ``(B, A)``, the
        value ``(B,)`` and the new state."""
        state = self.check_state(state, obs.shape[0], "RecurrentActorCritic.step")
        fa, actor = self.actor_features.step(obs, state.actor)
        fc, critic = self.critic_features.step(obs, state.critic)
        return fa, self.actor(fa), self.critic(fc).squeeze(-1), RecurrentState(*actor, *critic)

    def value_step(self, obs: torch.Tensor, state: RecurrentState) -> torch.Tensor:
        """The value ``(B,)`` of normalised ``obs`` read one step after ``state`` (the state is not advanced)."""
        state = self.check_state(state, obs.shape[0], "RecurrentActorCritic.value_step")
        fc, _ = self.critic_features.step(obs, state.critic)
        return self.critic(fc).squeeze(-1)

    def sequences(self, obs: torch.Tensor, state: RecurrentState, dones: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor]:
        """The action means ``(L * B, A)`` and values ``(L * B,)`` of chunks of normalised ``obs (L, B, obs_dim)``
        (row ``t * B + b``), run from ``state`` at the chunks' start, zeroed after each step where ``dones``."""
        if obs.ndim != 3 or obs.shape[2] != self.obs_dim or dones.shape != obs.shape[:2]:
            raise ConfigError(f"RecurrentActorCritic.sequences: obs {tuple(obs.shape)} and dones {tuple(dones.shape)} "
                              f"must be (L, B, {self.obs_dim}) and (L, B)")
        state = self.check_state(state, obs.shape[1], "RecurrentActorCritic.sequences")
        fa = self.actor_features.sequences(obs, state.actor, dones)
        fc = self.critic_features.sequences(obs, state.critic, dones)
        return self.actor(fa), self.critic(fc).squeeze(-1)
