"""The rollout storage of on-policy distillation: the student's inputs and the teacher's labels, ``(T, N, ...)``,
and each env's student state at the rollout's first step (for truncated BPTT over the stored sequences)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

from asgard.errors import ConfigError
from asgard.nets.student import CURRENT_DIM, STEP_DIM, Hidden, StudentEncoderConfig

__all__ = ["DistillData", "DistillRollout", "DistillStorage"]

DistillData = dict[str, torch.Tensor]
"""A flat distillation minibatch: name -> ``(M, ...)`` tensor, one row per (step, env) sample, row ``t * n + j``
(a :class:`DistillRollout`'s fields reshaped)."""


@dataclass(frozen=True)
class DistillRollout:
    """A stored rollout: every field ``(T, n, ...)`` over T steps of n envs, and the envs' initial student state."""

    steps: dict[str, torch.Tensor]
    """Field name -> ``(T, n, ...)``: ``entry``, ``current``, ``done`` (the student's inputs and episode ends), the
    labels and the hooks' fields."""
    hidden: Hidden
    """``(h, c)`` of each env at the rollout's first step, each ``(n, layers, hidden)``."""

    @property
    def num_steps(self) -> int:
        """T."""
        return int(self.steps["done"].shape[0])

    @property
    def num_envs(self) -> int:
        """n."""
        return int(self.steps["done"].shape[1])

    def envs(self, idx: torch.Tensor) -> DistillRollout:
        """The rollout of the envs ``idx`` ``(k,)`` int64, all their steps (a minibatch)."""
        return DistillRollout({k: v[:, idx] for k, v in self.steps.items()}, (self.hidden[0][idx], self.hidden[1][idx]))

    def flat(self) -> DistillData:
        """Every field flat ``(T * n, ...)``, row ``t * n + j``: the order of
        :meth:`~asgard.nets.student.StudentEncoder.forward_sequences`'s output."""
        return {k: v.reshape(-1, *v.shape[2:]) for k, v in self.steps.items()}


class DistillStorage:
    """Preallocated ``(T, N, ...)`` rollout tensors of the student's inputs and the teacher's labels, and the
    student state ``(h, c)`` ``(N, layers, hidden)`` the rollout started from."""

    def __init__(self, n_steps: int, num_envs: int, encoder: StudentEncoderConfig, latent_dim: int,
                 fields: Mapping[str, tuple[tuple[int, ...], torch.dtype]] | None = None) -> None:
        t, n = n_steps, num_envs
        self.n_steps, self.num_envs = t, n
        self.data: DistillData = {
            "entry": torch.zeros(t, n, STEP_DIM),  # raw history entry [o_t, a'_{t-1}]
            "current": torch.zeros(t, n, CURRENT_DIM),  # raw [target - position, previous action, final]
            "done": torch.zeros(t, n, dtype=torch.bool),  # the episode ended at this step
            "teacher_latent": torch.zeros(t, n, latent_dim),  # l_bar
            "teacher_mean": torch.zeros(t, n, 4),  # pi(l_bar), unclipped mean
            "clean_action": torch.zeros(t, n, 4),  # clip(pi(l)), the student's clean action (before the attack)
            "label": torch.zeros(t, n, dtype=torch.int64),  # y_t
        }
        for name, (shape, dtype) in (fields or {}).items():  # a method's hook's fields (asgard.algos.distill)
            if name in self.data:
                raise ConfigError(f"DistillStorage: field {name!r} is already stored; fields: {list(self.data)}")
            self.data[name] = torch.zeros(t, n, *shape, dtype=dtype)
        shape = (n, encoder.lstm_layers, encoder.lstm_hidden)
        self.hidden: Hidden = (torch.zeros(shape), torch.zeros(shape))
        """The student state each env started the rollout from."""
        self.step = 0

    def begin(self, hidden: Hidden) -> None:
        """Store the student state ``(h, c)`` at the rollout's first step (copies)."""
        if self.step != 0:
            raise RuntimeError(f"DistillStorage.begin at step {self.step}; the initial state is stored at step 0")
        for dst, src in zip(self.hidden, hidden, strict=True):
            dst.copy_(src)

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

    def rollout(self) -> DistillRollout:
        """The filled steps as a :class:`DistillRollout` (copies)."""
        return DistillRollout({k: v[: self.step].clone() for k, v in self.data.items()},
                              (self.hidden[0].clone(), self.hidden[1].clone()))

    def clear(self) -> None:
        """Forget the rollout."""
        self.step = 0
