"""Rollout storage (preallocated ``T x N`` tensors) and generalised advantage estimation.

Episode ends. ``dones[t]`` is True where env n's episode ended at step t (terminated or truncated): the next
observation belongs to a new episode, so neither the value nor the advantage of step t+1 flows back into step
t. The difference between the two kinds of end is handled before GAE, in the reward: on a *truncated* (time
limit) step that did not also terminate, the trainer adds ``gamma * V(final_obs)`` to the reward
(:meth:`RolloutStorage.add_env_step` takes that bootstrap value), which is exactly the missing tail of the
return; on a *terminated* step nothing is added (the true value after a crash is 0).

So, with ``V_T`` the value of the observation after the last stored step::

    delta_t = r_t + gamma * V_{t+1} * (1 - done_t) - V_t
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}
    R_t     = A_t + V_t                       (the critic's regression target)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import torch

from asgard.errors import ConfigError


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    gae_lambda: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and returns (see the module docstring for the formula).

    Args:
        rewards: ``(T, N)`` rewards, truncation bootstrap already added.
        values: ``(T, N)`` critic values of the stored observations.
        dones: ``(T, N)`` bool or 0/1, episode ended at this step (terminated or truncated).
        last_values: ``(N,)`` value of the observation following step T-1.
        gamma: discount factor.
        gae_lambda: GAE lambda.

    Returns:
        ``(advantages, returns)``, both ``(T, N)``.
    """
    T = rewards.shape[0]
    not_done = 1.0 - dones.to(rewards.dtype)
    advantages = torch.empty_like(rewards)
    next_adv = torch.zeros_like(last_values)
    next_value = last_values
    for t in range(T - 1, -1, -1):
        delta = rewards[t] + gamma * next_value * not_done[t] - values[t]
        next_adv = delta + (gamma * gae_lambda) * not_done[t] * next_adv
        advantages[t] = next_adv
        next_value = values[t]
    return advantages, advantages + values


@dataclass
class Batch:
    """A minibatch of flattened rollout samples (``B = T*N / num_minibatches`` rows), handed to aux losses."""

    obs: torch.Tensor
    """``(B, obs_dim)`` normalised observations."""
    privileged: torch.Tensor
    """``(B, priv_dim)`` normalised privileged info."""
    actions: torch.Tensor
    """``(B, act_dim)`` the policy's raw (unclipped) Gaussian samples."""
    clean_actions: torch.Tensor
    """``(B, act_dim)`` the clean actions sent to the env (the raw samples clipped to [-1, 1]; the attack point
    and the defence act after them, in the env)."""
    old_log_probs: torch.Tensor
    """``(B,)`` log-probabilities of ``actions`` at collection time."""
    old_values: torch.Tensor
    """``(B,)`` critic values at collection time."""
    returns: torch.Tensor
    """``(B,)`` GAE returns (critic targets)."""
    advantages: torch.Tensor
    """``(B,)`` advantages (normalised if the config says so)."""
    extras: dict[str, torch.Tensor] = field(default_factory=dict)
    """Registered extra per-step fields, each ``(B, dim)`` (see :class:`RolloutStorage`)."""


class RolloutStorage:
    """``num_steps x num_envs`` buffers for one on-policy rollout, written step by step, read as minibatches.

    A step is written in two halves: :meth:`add_policy_step` (what the policy saw and did) then
    :meth:`add_env_step` (what the env answered), which advances the step counter.

    Args:
        num_steps: rollout length T per env.
        num_envs: number of envs N.
        obs_dim, priv_dim, act_dim: sizes.
        extras: name -> size of further per-step float fields a method wants kept (e.g. the received action,
            the clean next state); they are filled each step from the env's info.
    """

    def __init__(
        self,
        num_steps: int,
        num_envs: int,
        obs_dim: int,
        priv_dim: int,
        act_dim: int,
        extras: Mapping[str, int] | None = None,
    ) -> None:
        if num_steps <= 0 or num_envs <= 0:
            raise ConfigError(f"RolloutStorage: num_steps={num_steps} and num_envs={num_envs} must be > 0")
        T, N = num_steps, num_envs
        self.num_steps, self.num_envs = T, N
        self.obs = torch.zeros(T, N, obs_dim)
        self.privileged = torch.zeros(T, N, priv_dim)
        self.actions = torch.zeros(T, N, act_dim)
        self.clean_actions = torch.zeros(T, N, act_dim)
        self.log_probs = torch.zeros(T, N)
        self.values = torch.zeros(T, N)
        self.rewards = torch.zeros(T, N)
        self.dones = torch.zeros(T, N, dtype=torch.bool)
        self.time_outs = torch.zeros(T, N, dtype=torch.bool)
        self.advantages = torch.zeros(T, N)
        self.returns = torch.zeros(T, N)
        self.extras: dict[str, torch.Tensor] = {}
        for name, dim in (extras or {}).items():
            if dim <= 0:
                raise ConfigError(f"RolloutStorage: extra {name!r} has size {dim}; sizes must be > 0")
            self.extras[name] = torch.zeros(T, N, int(dim))
        self.step = 0
        self._half = False

    @property
    def full(self) -> bool:
        """True once all T steps are written."""
        return self.step == self.num_steps

    def clear(self) -> None:
        """Start a new rollout (buffers are overwritten, not reallocated)."""
        self.step = 0
        self._half = False

    def add_policy_step(
        self,
        obs: torch.Tensor,
        privileged: torch.Tensor,
        actions: torch.Tensor,
        clean_actions: torch.Tensor,
        log_probs: torch.Tensor,
        values: torch.Tensor,
    ) -> None:
        """Write the policy half of the current step (all ``(N, ...)``)."""
        if self.full:
            raise RuntimeError("RolloutStorage is full; call compute_returns/update (which clears it) first")
        if self._half:
            raise RuntimeError("RolloutStorage: add_policy_step called twice without add_env_step")
        t = self.step
        self.obs[t].copy_(obs)
        self.privileged[t].copy_(privileged)
        self.actions[t].copy_(actions)
        self.clean_actions[t].copy_(clean_actions)
        self.log_probs[t].copy_(log_probs)
        self.values[t].copy_(values)
        self._half = True

    def add_extra(self, name: str, value: torch.Tensor) -> None:
        """Write a registered extra field for the current step (``(N, dim)``)."""
        buf = self.extras.get(name)
        if buf is None:
            raise ConfigError(f"RolloutStorage: extra {name!r} is not registered; registered: {list(self.extras)}")
        buf[self.step].copy_(value.reshape(buf.shape[1:]))

    def add_env_step(
        self,
        rewards: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        bootstrap: torch.Tensor | None = None,
    ) -> None:
        """Write the env half of the current step and advance.

        Args:
            rewards: ``(N,)`` rewards.
            terminated: ``(N,)`` bool, episode ended by the task (no bootstrap).
            truncated: ``(N,)`` bool, episode cut by a time limit.
            bootstrap: ``(N,)`` value to add to the reward, ``gamma * V(final_obs)`` where truncated and not
                terminated and 0 elsewhere (None: nothing added).
        """
        if not self._half:
            raise RuntimeError("RolloutStorage: add_env_step called before add_policy_step")
        t = self.step
        self.rewards[t].copy_(rewards)
        if bootstrap is not None:
            self.rewards[t].add_(bootstrap)
        self.dones[t].copy_(terminated | truncated)
        self.time_outs[t].copy_(truncated & ~terminated)
        self.step += 1
        self._half = False

    def compute_returns(
        self, last_values: torch.Tensor, gamma: float, gae_lambda: float, normalize_advantage: bool
    ) -> None:
        """Fill ``advantages`` and ``returns`` by GAE; optionally normalise advantages over the whole rollout."""
        if not self.full:
            raise RuntimeError(f"RolloutStorage: compute_returns after {self.step}/{self.num_steps} steps")
        adv, ret = compute_gae(self.rewards, self.values, self.dones, last_values, gamma, gae_lambda)
        self.returns.copy_(ret)
        if normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        self.advantages.copy_(adv)

    def minibatches(self, num_minibatches: int, generator: torch.Generator | None = None) -> Iterator[Batch]:
        """Yield ``num_minibatches`` random, disjoint minibatches covering the whole rollout once."""
        total = self.num_steps * self.num_envs
        size = total // num_minibatches
        perm = torch.randperm(total, generator=generator)
        flat = {
            "obs": self.obs.view(total, -1),
            "privileged": self.privileged.view(total, -1),
            "actions": self.actions.view(total, -1),
            "clean_actions": self.clean_actions.view(total, -1),
            "old_log_probs": self.log_probs.view(total),
            "old_values": self.values.view(total),
            "returns": self.returns.view(total),
            "advantages": self.advantages.view(total),
        }
        extras = {k: v.view(total, -1) for k, v in self.extras.items()}
        for i in range(num_minibatches):
            idx = perm[i * size : (i + 1) * size]
            yield Batch(
                **{k: v.index_select(0, idx) for k, v in flat.items()},
                extras={k: v.index_select(0, idx) for k, v in extras.items()},
            )
