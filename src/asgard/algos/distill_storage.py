"""The rollout storage of on-policy distillation: the student's inputs and the teacher's labels, ``(T, N, ...)``."""

from __future__ import annotations

from collections.abc import Mapping

import torch

from asgard.errors import ConfigError
from asgard.nets.student import CURRENT_DIM, STEP_DIM

__all__ = ["DistillData", "DistillStorage"]

DistillData = dict[str, torch.Tensor]
"""A flat distillation dataset: name -> ``(M, ...)`` tensor, one row per (step, env) sample."""


class DistillStorage:
    """Preallocated ``(T, N, ...)`` rollout tensors of the student's inputs and the teacher's labels."""

    def __init__(self, n_steps: int, num_envs: int, history_len: int, latent_dim: int,
                 fields: Mapping[str, tuple[tuple[int, ...], torch.dtype]] | None = None) -> None:
        t, n = n_steps, num_envs
        self.n_steps, self.num_envs = t, n
        self.data: DistillData = {
            "history": torch.zeros(t, n, history_len, STEP_DIM),  # raw window entries
            "length": torch.zeros(t, n, dtype=torch.int64),  # valid entries per window
            "current": torch.zeros(t, n, CURRENT_DIM),  # raw [target - position, previous action]
            "teacher_latent": torch.zeros(t, n, latent_dim),  # l_bar
            "teacher_mean": torch.zeros(t, n, 4),  # pi(l_bar), unclipped mean
            "clean_action": torch.zeros(t, n, 4),  # clip(pi(l)), the student's clean action (before the attack)
            "label": torch.zeros(t, n, dtype=torch.int64),  # y_t
        }
        for name, (shape, dtype) in (fields or {}).items():  # a method's hook's fields (asgard.algos.distill)
            if name in self.data:
                raise ConfigError(f"DistillStorage: field {name!r} is already stored; fields: {list(self.data)}")
            self.data[name] = torch.zeros(t, n, *shape, dtype=dtype)
        self.step = 0

    def row(self) -> DistillData:
        """The current step's fields (views)."""
        return {k: v[self.step] for k, v in self.data.items()}

    def write(self, **values: torch.Tensor) -> None:
        """Write the given fields of the current step."""
        if self.step >= self.n_steps:
            raise RuntimeError(f"DistillStorage is full ({self.n_steps} steps); call update() first")
        for k, v in values.items():
            self.data[k][self.step] = v

    def advance(self) -> None:
        """Close the current step."""
        self.step += 1

    def flat(self) -> DistillData:
        """The filled steps as one flat dataset ``(steps * N, ...)`` (copies)."""
        return {k: v[: self.step].reshape(-1, *v.shape[2:]).clone() for k, v in self.data.items()}

    def clear(self) -> None:
        """Forget the rollout."""
        self.step = 0
