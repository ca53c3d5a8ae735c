"""The adversarial-training baselines: RARL and action-robust PPO (NR-MDP, PR-MDP), from the shared PPO.

Each trains the deployed policy (the protagonist, an actor-critic like Baseline-RL's) against a second policy,
the adversary, trained by the same PPO code on the negated reward (zero-sum), the two updated in turn
(:class:`~asgard.algos.zero_sum.ZeroSumPPO`). The adversary acts at the env's attack point, between the policy
and the actuators (:class:`~asgard.attacks.learned.LearnedAttackInjector`):

* ``rarl`` (Pinto et al., ICML 2017): ``received = a + b``, the adversary's bias b on all four channels at every
  step, bounded by half of Table 1's range for an attack on all four channels at once (+-0.5 each,
  ``RARL_BOUNDS``: RARL's ``adv_fraction`` 0.5); one iteration each in turn (the authors' code:
  ``n_pro_itr = n_adv_itr = 1``). Why not the whole +-1 (``TABLE1_ALL_BOUNDS``, the preset until 2026-12-16): a
  bias of -a on a channel whose own action a lies in [-1, 1] nulls it, so at +-1 the adversary can stop the drone
  at every step (speed 0.25 |a3 + b| m/s; direction unit(a0..2 + b0..2)) whatever the protagonist does, and the
  game's value is a stall: trained so at the paper's budget (1e7 steps, seed 0) RARL never reached a final
  waypoint (0 % success within 0.5 m clean and under every attack; every clean mission a time-out). At +-0.5 the
  protagonist keeps half its authority on every channel (|a + b| >= 0.5 at |a| = 1), and learns the mission (98 %
  clean at 1e7 steps). Table 1's single-channel
  ranges (``TABLE1_BOUNDS``: pitch 4, roll 1, thrust 5, gain 15) are one ``--set adversary.bound=[4,1,5,15]``
  away; measured, at those bounds the untrained adversary's exploration noise alone (std 0.22 times the bound)
  ended every episode of the untrained protagonist after 3 s on average (1024 episodes of 64 envs in 1500 steps,
  97 % of them over-tilted), so the protagonist has nothing to learn from;
* ``nr-ppo`` (Tessler, Efroni and Mannor, ICML 2019, the noisy action-robust MDP):
  ``received = (1 - alpha) a + alpha a_adv`` with a_adv in the policy's own action range [-1, 1], alpha = 0.1;
* ``pr-ppo`` (the same paper, the probabilistic action-robust MDP): at each step and env, with probability
  alpha = 0.1 the adversary's action a_adv in [-1, 1] is received instead of the policy's.

Tessler et al.'s code updates the protagonist 10 times per adversary update (``--ratio 10``), which their two
presets keep, one PPO iteration per update. At evaluation and deployment there is no adversary: the run's policy
flies exactly as Baseline-RL's does (:func:`~asgard.methods.policy.load_policy`). docs/baselines.md reads the
two papers against what is implemented here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from asgard.algos import PPO, PPOConfig
from asgard.algos.zero_sum import ZeroSumPPO
from asgard.attacks import CHANNELS, get_preset
from asgard.attacks.learned import AdversaryKind, LearnedAttackInjector
from asgard.errors import ConfigError
from asgard.nets import ActorCritic, ActorCriticConfig

__all__ = ["ADVERSARIAL_METHODS", "ADVERSARY_KINDS", "RARL_BOUNDS", "RARL_BOUND_FRACTION", "TABLE1_ALL_BOUNDS",
           "TABLE1_BOUNDS", "AdversaryConfig", "zero_sum_algorithm"]

ADVERSARY_KINDS: dict[str, AdversaryKind] = {
    "rarl": AdversaryKind.ADDITIVE,
    "nr-ppo": AdversaryKind.NOISY,
    "pr-ppo": AdversaryKind.PROBABILISTIC,
}
"""Each adversarial method and how its adversary's action enters the received action."""

ADVERSARIAL_METHODS: tuple[str, ...] = tuple(ADVERSARY_KINDS)
"""Methods built by this module."""

TABLE1_BOUNDS: tuple[float, ...] = tuple(get_preset(ch).bias_range[0][1] for ch in CHANNELS)
"""Largest bias of Table 1's single-channel attacks, per channel [pitch, roll, thrust, gain], action units
(4, 1, 5, 15)."""

TABLE1_ALL_BOUNDS: tuple[float, ...] = tuple(hi for _, hi in get_preset("all").bias_range)
"""Largest bias per channel of Table 1's attack on all four channels at once ("all"), action units (1, 1, 1, 1)."""

RARL_BOUND_FRACTION: float = 0.5
"""RARL's ``adv_fraction``: the rarl preset's adversary bound as a fraction of :data:`TABLE1_ALL_BOUNDS` (below 1,
so that no bias can null a channel the protagonist drives at full range; see the module docstring)."""

RARL_BOUNDS: tuple[float, ...] = tuple(RARL_BOUND_FRACTION * b for b in TABLE1_ALL_BOUNDS)
"""The rarl preset's adversary bound per channel, action units (0.5, 0.5, 0.5, 0.5)."""


@dataclass(frozen=True)
class AdversaryConfig:
    """The adversary of rarl, nr-ppo and pr-ppo (unused by the other methods); it trains with ``TrainConfig.ppo``."""

    bound: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    """The adversary's action per channel [pitch, roll, thrust, gain] lies in [-bound, bound], action units: its
    policy's clean action (in [-1, 1]) times this. 1 is the policy's own action range, Tessler et al.'s a_adv
    (nr-ppo, pr-ppo), and Table 1's bound on an all-channel attack (``TABLE1_ALL_BOUNDS``); the rarl preset sets
    half of it (``RARL_BOUNDS``). 0 leaves a channel alone (additive kind)."""
    alpha: float = 0.1
    """nr-ppo: the adversary's weight in the executed mixture; pr-ppo: the probability, per step and env, that the
    adversary's action is received instead of the policy's; in [0, 1], unitless (Tessler et al.: 0.1 for both;
    not read by rarl)."""
    protagonist_iterations: int = 1
    """PPO iterations (rollout + update) of the protagonist, the adversary frozen, before the adversary's turn
    (RARL's N_mu; Tessler et al.'s ratio: their presets set 10)."""
    adversary_iterations: int = 1
    """PPO iterations of the adversary, the protagonist frozen, before the protagonist's turn (RARL's N_nu)."""
    model: ActorCriticConfig = field(default_factory=lambda: ActorCriticConfig(init_log_std=-1.5))
    """The adversary's actor-critic on the policy's observation (its mean starts at 0: no perturbation; the
    exploration noise of the protagonist's preset)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "bound", tuple(float(b) for b in self.bound))
        if len(self.bound) != len(CHANNELS) or not all(math.isfinite(b) and b >= 0 for b in self.bound):
            raise ConfigError(f"AdversaryConfig.bound={list(self.bound)} must be {len(CHANNELS)} finite values >= 0 "
                              f"(channels {list(CHANNELS)}), action units")
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"AdversaryConfig.alpha={self.alpha!r} must lie in [0, 1]")
        for name in ("protagonist_iterations", "adversary_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value <= 0:
                raise ConfigError(f"AdversaryConfig.{name}={value!r} must be a positive integer")


def zero_sum_algorithm(method: str, protagonist: ActorCritic, attack_point: LearnedAttackInjector,
                       cfg: AdversaryConfig, ppo: PPOConfig, num_envs: int) -> ZeroSumPPO:
    """The two-player algorithm of ``method`` (``ADVERSARIAL_METHODS``): the protagonist's PPO and an adversary's
    PPO (built here, seeded by the global generators) with the same hyperparameters, sharing ``attack_point``."""
    if method not in ADVERSARY_KINDS:
        raise ConfigError(f"zero_sum_algorithm: method={method!r} is not adversarial; allowed: "
                          f"{list(ADVERSARIAL_METHODS)}")
    adversary = ActorCritic(protagonist.obs_dim, protagonist.priv_dim, len(CHANNELS), cfg.model)
    return ZeroSumPPO(PPO(protagonist, ppo, num_envs=num_envs), PPO(adversary, ppo, num_envs=num_envs), attack_point,
                      kind=ADVERSARY_KINDS[method], bound=cfg.bound, alpha=cfg.alpha,
                      protagonist_iterations=cfg.protagonist_iterations,
                      adversary_iterations=cfg.adversary_iterations)
