"""The interface the on-policy runner drives; PPO implements it, later algorithms may too."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import torch

from asgard.defences.protocol import Defence, PolicyOutput


@runtime_checkable
class OnPolicyAlgorithm(Protocol):
    """Collect with :meth:`act` / :meth:`process_env_step`, then :meth:`compute_returns` and :meth:`update`."""

    cfg: Any
    """The algorithm's (dataclass) config, recorded in the run directory."""
    defence: Defence | None
    """The defence after the env's attack point during collection (None: the received action executes)."""

    @property
    def num_steps(self) -> int:
        """Rollout length per env, steps."""
        ...

    def act(self, obs: torch.Tensor, privileged: torch.Tensor) -> PolicyOutput:
        """Choose and record actions for raw ``obs`` ``(N, obs_dim)``; return the clean action and what the
        defence may read (``env.step(out.clean, alg.defence, out.context)``)."""
        ...

    def process_env_step(
        self, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]
    ) -> None:
        """Record the env's answer to the last :meth:`act`."""
        ...

    def compute_returns(self, last_obs: torch.Tensor, last_privileged: torch.Tensor) -> None:
        """Bootstrap from the observation after the rollout and compute advantages and returns."""
        ...

    def update(self) -> dict[str, float]:
        """Optimise on the collected rollout, clear it, and return metrics (``loss/...``, ``train/...``)."""
        ...

    def set_progress(self, progress: float) -> None:
        """Tell the algorithm the fraction of training done (0..1), e.g. for a learning-rate schedule."""
        ...

    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Return (flat name -> tensor, JSON-ready metadata) describing the complete learnable state."""
        ...

    def load(self, tensors: dict[str, torch.Tensor], meta: dict[str, Any], source: str = "checkpoint") -> None:
        """Restore from :meth:`save`'s output; a missing key or wrong shape raises ConfigError."""
        ...

    def train_mode(self) -> None:
        """Modules in training mode; statistics (normaliser) are updated during collection."""
        ...

    def eval_mode(self) -> None:
        """Modules in eval mode; no statistics are updated."""
        ...
