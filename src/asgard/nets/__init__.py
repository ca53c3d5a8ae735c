"""Neural networks: the actor-critic (later: VAE encoder, LSTM student encoder, expected-state head, monitor)."""

from asgard.nets.actor_critic import (
    ACTION_BOUND,
    Activation,
    ActorCritic,
    ActorCriticConfig,
    FeatureModule,
    InputGroup,
    ObsFeatures,
    ObsPrivilegedFeatures,
    gaussian_entropy,
    gaussian_log_prob,
    mlp,
)

__all__ = [
    "ACTION_BOUND",
    "Activation",
    "ActorCritic",
    "ActorCriticConfig",
    "FeatureModule",
    "InputGroup",
    "ObsFeatures",
    "ObsPrivilegedFeatures",
    "gaussian_entropy",
    "gaussian_log_prob",
    "mlp",
]
