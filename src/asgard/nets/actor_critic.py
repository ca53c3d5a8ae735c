"""MLP actor-critic with a clipped diagonal Gaussian policy, separate actor and critic inputs, and feature hooks.

Inputs. Each head reads a *features module* ``f(obs, privileged) -> (B, out_dim)`` applied to the normalised
observation and privileged info. The defaults pick the observation alone or the observation concatenated with
the privileged info, per head (``ActorCriticConfig.actor_input`` / ``critic_input``): the paper's
"privileged information to the critic only" setting is ``critic_input=OBS_PRIVILEGED``. A later method passes
its own module instead (e.g. the ASGARD teacher's VAE encoder as the actor's features, with ``actor_input=CUSTOM``)
and it is trained by the PPO loss together with the heads; passing the same module to both heads shares it.
A features module must be deterministic (use a VAE's mean latent here), or the PPO ratio is meaningless.

Action distribution: a diagonal Gaussian with a state-independent, learned log-std; the *raw* sample is
what the log-probability is computed for and what the rollout stores, and the action sent onwards is the sample
clipped to [-1, 1] (as SB3 and rsl_rl do at the env boundary). Why this and not tanh-squashing or a Beta: the
log-prob and entropy are exact and closed-form (no atanh of stored actions, no Monte-Carlo entropy), the
"clean action" the monitor is taught to restore is simply the policy's clipped output, and it is the
distribution of the SB3 PPO we check parity against. The cost is a little probability mass piled at the
bounds, which for velocity set-points is harmless. The deterministic (evaluation) action is ``clip(mean)``.

Observation normalisation (running mean/std) is part of this module, so a checkpoint of the model carries it
and a deployed policy (``act_inference``) normalises exactly as in training.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol, runtime_checkable

import torch
from torch import nn

from asgard.algos.normalizer import RunningNormalizer
from asgard.errors import ConfigError, check_enum

ACTION_BOUND = 1.0
"""Actions leave the policy clipped to [-ACTION_BOUND, ACTION_BOUND]."""

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


class InputGroup(str, Enum):
    """What a head's default features module reads."""

    OBS = "obs"
    """The normalised policy observation only (deployable)."""
    OBS_PRIVILEGED = "obs+privileged"
    """Observation concatenated with the normalised privileged info (not deployable)."""
    CUSTOM = "custom"
    """A features module given to the constructor (e.g. an encoder)."""


class Activation(str, Enum):
    """Hidden-layer nonlinearity."""

    TANH = "tanh"
    ELU = "elu"
    RELU = "relu"


_ACTIVATIONS: dict[Activation, type[nn.Module]] = {
    Activation.TANH: nn.Tanh,
    Activation.ELU: nn.ELU,
    Activation.RELU: nn.ReLU,
}


@dataclass(frozen=True)
class ActorCriticConfig:
    """Architecture of :class:`ActorCritic`."""

    actor_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the actor MLP, units."""
    critic_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer widths of the critic MLP, units."""
    activation: Activation = Activation.TANH
    """Hidden-layer nonlinearity of both MLPs."""
    actor_input: InputGroup = InputGroup.OBS
    """What the actor reads; CUSTOM requires an ``actor_features`` module."""
    critic_input: InputGroup = InputGroup.OBS
    """What the critic reads; OBS_PRIVILEGED is the "privileged to the critic only" setting."""
    init_log_std: float = 0.0
    """Initial log standard deviation of the Gaussian, log of action units (0 gives std 1)."""
    init_action_mean: tuple[float, ...] | None = None
    """Initial action mean (the actor's output bias), one value per action dimension (None: zeros). For the
    velocity action the gain channel enters as abs(a3), so a mean of 0 is a saddle where PPO gets no gradient
    toward moving; the Baseline-RL preset starts it at 1 (full speed), which measured faster than 0.5."""
    ortho_init: bool = True
    """Orthogonal weight init (gain sqrt(2) hidden, 0.01 actor output, 1 critic output), zero biases."""
    normalize_obs: bool = True
    """Normalise the observation with running mean/std."""
    normalize_privileged: bool = False
    """Normalise the privileged info with running mean/std (off by default: it often holds flags and labels)."""
    normalizer_clip: float | None = 10.0
    """Bound on normalised inputs, standard deviations (None: no clipping)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "actor_hidden", tuple(int(h) for h in self.actor_hidden))
        object.__setattr__(self, "critic_hidden", tuple(int(h) for h in self.critic_hidden))
        for name, enum_t in (("activation", Activation), ("actor_input", InputGroup), ("critic_input", InputGroup)):
            object.__setattr__(self, name, check_enum(f"ActorCriticConfig.{name}", getattr(self, name), enum_t))
        for name in ("actor_hidden", "critic_hidden"):
            if any(h <= 0 for h in getattr(self, name)):
                raise ConfigError(f"ActorCriticConfig.{name}={getattr(self, name)} must hold positive widths")
        if self.init_action_mean is not None:
            object.__setattr__(self, "init_action_mean", tuple(float(v) for v in self.init_action_mean))
            if not all(math.isfinite(v) for v in self.init_action_mean):
                raise ConfigError(f"ActorCriticConfig.init_action_mean={self.init_action_mean} must be finite")
        if not math.isfinite(self.init_log_std):
            raise ConfigError(f"ActorCriticConfig.init_log_std={self.init_log_std} must be finite")
        if self.normalizer_clip is not None and not self.normalizer_clip > 0:
            raise ConfigError(f"ActorCriticConfig.normalizer_clip={self.normalizer_clip} must be > 0 or None")


@runtime_checkable
class FeatureModule(Protocol):
    """A module mapping normalised ``(obs (B, obs_dim), privileged (B, priv_dim))`` to ``(B, out_dim)``."""

    out_dim: int
    """Size of the features."""

    def __call__(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor: ...

    def parameters(self, recurse: bool = True) -> Any: ...


class ObsFeatures(nn.Module):
    """Features = the observation (no parameters)."""

    def __init__(self, obs_dim: int) -> None:
        super().__init__()
        self.out_dim = int(obs_dim)

    def forward(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        return obs


class ObsPrivilegedFeatures(nn.Module):
    """Features = ``[obs, privileged]`` concatenated (no parameters)."""

    def __init__(self, obs_dim: int, priv_dim: int) -> None:
        super().__init__()
        self.out_dim = int(obs_dim + priv_dim)

    def forward(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        return torch.cat((obs, privileged), dim=-1)


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: Activation = Activation.TANH) -> nn.Sequential:
    """A plain MLP ``in_dim -> hidden... -> out_dim`` with ``activation`` between layers (none at the end)."""
    act = _ACTIVATIONS[Activation(activation)]
    layers: list[nn.Module] = []
    last = in_dim
    for h in hidden:
        # ELU in place: the Linear's backward needs its input, not its output, so overwriting the output is safe;
        # measured 3-4 % more ASGARD-teacher training throughput (ELU is the slowest op of the update on CPU)
        layers += [nn.Linear(last, h), act(inplace=True) if act is nn.ELU else act()]
        last = h
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


def _ortho_init(net: nn.Sequential, out_gain: float) -> None:
    linears = [m for m in net if isinstance(m, nn.Linear)]
    for i, lin in enumerate(linears):
        nn.init.orthogonal_(lin.weight, gain=out_gain if i == len(linears) - 1 else math.sqrt(2.0))
        nn.init.zeros_(lin.bias)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log density of a diagonal Gaussian, summed over the last dim: ``(B, A) -> (B,)``."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z.square() - log_std - _LOG_SQRT_2PI).sum(dim=-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian with the given log-std ``(A,)``, summed over dims (a scalar), nats."""
    return (0.5 + _LOG_SQRT_2PI + log_std).sum()


class ActorCritic(nn.Module):
    """Actor and critic MLPs on top of (possibly different, possibly learned) features.

    Args:
        obs_dim: policy observation size.
        priv_dim: privileged info size (0 if none).
        act_dim: action size.
        cfg: architecture.
        actor_features: a :class:`FeatureModule` for the actor; requires ``cfg.actor_input == CUSTOM``.
        critic_features: likewise for the critic; may be the same object as ``actor_features`` (shared).
    """

    def __init__(
        self,
        obs_dim: int,
        priv_dim: int,
        act_dim: int,
        cfg: ActorCriticConfig | None = None,
        *,
        actor_features: nn.Module | None = None,
        critic_features: nn.Module | None = None,
    ) -> None:
        super().__init__()
        cfg = cfg or ActorCriticConfig()
        if obs_dim <= 0 or act_dim <= 0 or priv_dim < 0:
            raise ConfigError(
                f"ActorCritic: obs_dim={obs_dim}, act_dim={act_dim} must be > 0 and priv_dim={priv_dim} >= 0"
            )
        self.cfg = cfg
        self.obs_dim, self.priv_dim, self.act_dim = int(obs_dim), int(priv_dim), int(act_dim)
        self.obs_normalizer = RunningNormalizer(obs_dim, clip=cfg.normalizer_clip, enabled=cfg.normalize_obs)
        self.priv_normalizer = RunningNormalizer(
            priv_dim, clip=cfg.normalizer_clip, enabled=cfg.normalize_privileged
        )
        self.actor_features = self._features("actor", cfg.actor_input, actor_features)
        self.critic_features = self._features("critic", cfg.critic_input, critic_features)
        self._shared_features = self.critic_features is self.actor_features
        self.actor = mlp(self.actor_features.out_dim, cfg.actor_hidden, act_dim, cfg.activation)
        self.critic = mlp(self.critic_features.out_dim, cfg.critic_hidden, 1, cfg.activation)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(cfg.init_log_std)))
        if cfg.ortho_init:
            _ortho_init(self.actor, 0.01)
            _ortho_init(self.critic, 1.0)
        if cfg.init_action_mean is not None:
            if len(cfg.init_action_mean) != act_dim:
                raise ConfigError(
                    f"ActorCriticConfig.init_action_mean has {len(cfg.init_action_mean)} values; "
                    f"expected act_dim={act_dim}"
                )
            with torch.no_grad():
                self.actor[-1].bias.copy_(torch.tensor(cfg.init_action_mean, dtype=torch.float32))

    def _features(self, head: str, group: InputGroup, module: nn.Module | None) -> nn.Module:
        if (group is InputGroup.CUSTOM) != (module is not None):
            raise ConfigError(
                f"ActorCritic: {head}_input={group.value!r} but {head}_features is "
                f"{'given' if module is not None else 'missing'}; use {head}_input='custom' exactly when "
                f"passing a {head}_features module"
            )
        if module is not None:
            if not isinstance(getattr(module, "out_dim", None), int):
                raise ConfigError(f"ActorCritic: {head}_features must have an integer attribute out_dim")
            return module
        if group is InputGroup.OBS_PRIVILEGED:
            if self.priv_dim == 0:
                raise ConfigError(f"ActorCritic: {head}_input='obs+privileged' but the env has priv_dim=0")
            return ObsPrivilegedFeatures(self.obs_dim, self.priv_dim)
        return ObsFeatures(self.obs_dim)

    # ---- inputs ----
    def normalize(
        self, obs: torch.Tensor, privileged: torch.Tensor, *, update: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Normalise raw inputs, first merging them into the running statistics when ``update``."""
        if update:
            self.obs_normalizer.update(obs)
            self.priv_normalizer.update(privileged)
        return self.obs_normalizer(obs), self.priv_normalizer(privileged)

    # ---- heads (all take normalised inputs) ----
    def action_mean(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """Mean of the Gaussian ``(B, act_dim)``, unbounded."""
        return self.actor(self.actor_features(obs, privileged))

    def value(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """State value ``(B,)``."""
        return self.critic(self.critic_features(obs, privileged)).squeeze(-1)

    def mean_and_value(self, obs: torch.Tensor, privileged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both heads at once (computes a shared features module once)."""
        _, mean, value = self.features_mean_and_value(obs, privileged)
        return mean, value

    def features_mean_and_value(
        self, obs: torch.Tensor, privileged: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actor's features ``(B, F)`` (an encoder's latent), the action mean ``(B, A)`` and the value ``(B,)``."""
        fa = self.actor_features(obs, privileged)
        fc = fa if self._shared_features else self.critic_features(obs, privileged)
        return fa, self.actor(fa), self.critic(fc).squeeze(-1)

    # ---- distribution ----
    def sample(self, mean: torch.Tensor) -> torch.Tensor:
        """A raw (unclipped) Gaussian sample around ``mean`` (uses torch's global generator)."""
        return mean + torch.randn_like(mean) * torch.exp(self.log_std)

    def log_prob(self, raw_action: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Log-probability ``(B,)`` of raw (unclipped) actions."""
        return gaussian_log_prob(raw_action, mean, self.log_std)

    def entropy(self) -> torch.Tensor:
        """Entropy of the (state-independent) Gaussian, nats (scalar)."""
        return gaussian_entropy(self.log_std)

    @staticmethod
    def bound(raw_action: torch.Tensor) -> torch.Tensor:
        """The action sent onwards: the raw sample clipped to [-1, 1]."""
        return raw_action.clamp(-ACTION_BOUND, ACTION_BOUND)

    # ---- deployment ----
    @torch.no_grad()
    def act_inference(self, obs: torch.Tensor, privileged: torch.Tensor | None = None) -> torch.Tensor:
        """Deterministic action ``clip(mean)`` from *raw* inputs (normalised here, statistics not updated)."""
        if privileged is None:
            privileged = obs.new_zeros((obs.shape[0], self.priv_dim))
        obs_n, priv_n = self.normalize(obs, privileged)
        return self.bound(self.action_mean(obs_n, priv_n))
