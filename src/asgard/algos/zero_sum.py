"""Two PPO learners in a zero-sum game, updated in turn: the protagonist and an adversary at the attack point.

Both players are :class:`~asgard.algos.ppo.PPO` instances (the code every other method trains with), driven
together by the shared on-policy runner through this one :class:`~asgard.algos.protocol.OnPolicyAlgorithm`:

* act: the protagonist's clean action goes to the env as always; the adversary acts on the same observation, and
  its clean action times its ``bound`` (per channel, action units) is handed to the env's
  :class:`~asgard.attacks.learned.LearnedAttackInjector` for this step. For the probabilistic kind the coin
  (the adversary's turn with probability ``alpha``) is drawn here from torch's global generator, which the
  runner saves with every checkpoint, so a resumed run draws the same coins;
* rewards: the protagonist stores the env's reward r, the adversary -r (zero-sum), with the same episode ends;
* update: each iteration (rollout + PPO update) trains one player only, on a fixed schedule:
  ``protagonist_iterations`` iterations of the protagonist, then ``adversary_iterations`` of the adversary,
  repeated (RARL's alternation, Tessler et al.'s ratio). The other player is frozen for that iteration: eval
  mode (its normalisers and reward scaler stay as they are), no update, its rollout discarded.

The player that learns this iteration is fixed by the updates done so far (saved in each PPO's checkpoint
state), so a resumed run continues the schedule where it stopped. Metrics: the protagonist's under PPO's usual
names, the adversary's under ``adversary/``; the player that did not learn reports NaN for its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from asgard.algos.ppo import PPO
from asgard.attacks.channels import CHANNELS
from asgard.attacks.learned import AdversaryKind, AdversaryStep, LearnedAttackInjector
from asgard.defences.protocol import PolicyOutput
from asgard.errors import ConfigError

__all__ = ["ADVERSARY_PREFIX", "ZeroSumPPO"]

ADVERSARY_PREFIX = "adversary/"
"""Prefix of the adversary's checkpoint tensors and metrics."""


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
        raise ConfigError(f"{name}={value!r} must be a positive integer")
    return int(value)


class ZeroSumPPO:
    """The protagonist and the adversary (two PPOs) as one algorithm for the runner (see the module docstring).

    Args:
        protagonist: the policy that is deployed; its model is what the run's checkpoint holds under ``model/``.
        adversary: the opponent, a PPO on the same observations whose 4 actions act at the attack point.
        attack_point: the env's attack point, where the adversary's action is handed over each step.
        kind: how the adversary's action enters the received action.
        bound: ``(4,)`` the adversary's clean action (in [-1, 1]) is multiplied by this, per channel, action units.
        alpha: the adversary's weight (noisy) or probability of acting (probabilistic), in [0, 1].
        protagonist_iterations: iterations the protagonist trains before the adversary's turn.
        adversary_iterations: iterations the adversary trains before the protagonist's turn.
    """

    def __init__(
        self,
        protagonist: PPO,
        adversary: PPO,
        attack_point: LearnedAttackInjector,
        *,
        kind: AdversaryKind,
        bound: Sequence[float],
        alpha: float,
        protagonist_iterations: int,
        adversary_iterations: int,
    ) -> None:
        if protagonist.num_envs != adversary.num_envs or protagonist.num_steps != adversary.num_steps:
            raise ConfigError(f"ZeroSumPPO: the adversary collects {adversary.num_steps} steps x {adversary.num_envs} "
                              f"envs, the protagonist {protagonist.num_steps} x {protagonist.num_envs}; they share "
                              "one rollout")
        if adversary.defence is not None:
            raise ConfigError("ZeroSumPPO: the adversary acts at the attack point; it has no defence")
        self.protagonist, self.adversary = protagonist, adversary
        self.attack_point = attack_point
        self.kind = AdversaryKind(kind)
        self.bound = np.asarray(bound, dtype=np.float64)
        if self.bound.shape != (len(CHANNELS),) or not np.all(np.isfinite(self.bound)) or np.any(self.bound < 0):
            raise ConfigError(f"ZeroSumPPO: bound={list(bound)} must be {len(CHANNELS)} finite values >= 0")
        if not 0.0 <= alpha <= 1.0:
            raise ConfigError(f"ZeroSumPPO: alpha={alpha!r} must lie in [0, 1]")
        self.alpha = float(alpha)
        self.protagonist_iterations = _positive_int("ZeroSumPPO: protagonist_iterations", protagonist_iterations)
        self.adversary_iterations = _positive_int("ZeroSumPPO: adversary_iterations", adversary_iterations)
        self.cfg = protagonist.cfg
        """The PPO hyperparameters (both players train with them)."""
        self.ac = protagonist.ac
        """The protagonist's actor-critic (the deployed policy)."""
        self.num_envs = protagonist.num_envs
        self.defence = protagonist.defence
        """The protagonist's defence (None for the methods that use this: the received action executes)."""
        self._training = True
        self._action_abs = np.zeros(len(CHANNELS))
        self._taken = 0.0
        self._samples = 0
        self._keys: tuple[str, ...] | None = None

    # ---- schedule ----
    @property
    def num_steps(self) -> int:
        """Rollout length per env, steps (shared by both players)."""
        return self.protagonist.num_steps

    @property
    def adversary_learns(self) -> bool:
        """Whether the iteration now being collected updates the adversary (else the protagonist)."""
        done = self.protagonist.n_updates + self.adversary.n_updates
        return done % (self.protagonist_iterations + self.adversary_iterations) >= self.protagonist_iterations

    def _players(self) -> tuple[PPO, PPO]:
        """(the player that learns this iteration, the frozen one)."""
        if self.adversary_learns:
            return self.adversary, self.protagonist
        return self.protagonist, self.adversary

    def _set_modes(self) -> None:
        learner, frozen = self._players()
        if self._training:
            learner.train_mode()
        else:
            learner.eval_mode()
        frozen.eval_mode()

    def train_mode(self) -> None:
        """The learning player in train mode, the frozen one in eval mode (statistics left alone)."""
        self._training = True
        self._set_modes()

    def eval_mode(self) -> None:
        """Both players in eval mode."""
        self._training = False
        self._set_modes()

    def set_progress(self, progress: float) -> None:
        """Fraction of training done, for both players' learning-rate schedules."""
        self.protagonist.set_progress(progress)
        self.adversary.set_progress(progress)

    # ---- collection ----
    @torch.no_grad()
    def act(self, obs: torch.Tensor, privileged: torch.Tensor | None = None) -> PolicyOutput:
        """Both players act on ``obs``; the adversary's step goes to the attack point, the protagonist's
        clean action and context are returned (for ``env.step``)."""
        out = self.protagonist.act(obs, privileged)
        adversary = self.adversary.act(obs, privileged)
        action = np.asarray(adversary.clean, dtype=np.float64) * self.bound  # (N, 4) action units
        take = None
        if self.kind is AdversaryKind.PROBABILISTIC:
            take = (torch.rand(self.num_envs) < self.alpha).numpy()  # (N,) the adversary's turn
            self._taken += float(take.sum())
        self.attack_point.set_next(AdversaryStep(self.kind, action, self.alpha, take))
        self._action_abs += np.abs(action).sum(axis=0)
        self._samples += action.shape[0]
        return out

    @torch.no_grad()
    def process_env_step(self, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]) -> None:
        """The protagonist records the reward r, the adversary -r; both the same episode ends."""
        self.protagonist.process_env_step(reward, terminated, truncated, info)
        self.adversary.process_env_step(-reward, terminated, truncated, info)

    @torch.no_grad()
    def compute_returns(self, last_obs: torch.Tensor, last_privileged: torch.Tensor | None = None) -> None:
        """GAE for the learning player (the frozen one's rollout is discarded)."""
        learner, _ = self._players()
        learner.compute_returns(last_obs, last_privileged)

    # ---- optimisation ----
    def update(self) -> dict[str, float]:
        """Update the learning player, discard the frozen one's rollout, move the schedule on."""
        adversary_learned = self.adversary_learns
        learner, frozen = self._players()
        metrics = learner.update()
        frozen.storage.clear()
        keys = self._keys = self._keys or tuple(metrics)
        own = {k: metrics.get(k, math.nan) for k in keys}
        idle = dict.fromkeys(keys, math.nan)
        pro, adv = (idle, own) if adversary_learned else (own, idle)
        row = {**pro, **{f"{ADVERSARY_PREFIX}{k}": v for k, v in adv.items()}}
        row[f"{ADVERSARY_PREFIX}learned"] = float(adversary_learned)
        n = max(self._samples, 1)
        for name, total in zip(CHANNELS, self._action_abs, strict=True):
            row[f"{ADVERSARY_PREFIX}abs_{name}"] = float(total) / n
        if self.kind is AdversaryKind.PROBABILISTIC:
            row[f"{ADVERSARY_PREFIX}turn_rate"] = self._taken / n
        self._action_abs[:] = 0.0
        self._taken, self._samples = 0.0, 0
        self._set_modes()
        return row

    # ---- state ----
    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """The protagonist's state as a plain PPO's (``model/``, ``extra/``, ``optim/``: the run loads as a policy
        like Baseline-RL's), the adversary's under ``adversary/``."""
        tensors, meta = self.protagonist.save()
        adv_tensors, adv_meta = self.adversary.save()
        tensors = {**tensors, **{ADVERSARY_PREFIX + k: v for k, v in adv_tensors.items()}}
        return tensors, {**meta, "adversary": adv_meta}

    def load(self, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any], source: str = "checkpoint") -> None:
        """Restore both players from :meth:`save`'s output (strictly, as :meth:`PPO.load`)."""
        if "adversary" not in meta:
            raise ConfigError(f"{source}: metadata has no 'adversary' entry (not a zero-sum run's checkpoint)")
        own = {k: v for k, v in tensors.items() if not k.startswith(ADVERSARY_PREFIX)}
        adv = {k[len(ADVERSARY_PREFIX):]: v for k, v in tensors.items() if k.startswith(ADVERSARY_PREFIX)}
        self.protagonist.load(own, {k: v for k, v in meta.items() if k != "adversary"}, source)
        self.adversary.load(adv, meta["adversary"], f"{source} ({ADVERSARY_PREFIX})")
        self._set_modes()
