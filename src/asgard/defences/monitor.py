"""The ASGARD monitor as a :class:`~asgard.defences.Defence`: ``executed = M(l_t, received, F(l_t))``.

The same object serves the teacher's rollouts (teacher monitor), the evaluation of a teacher, distillation (the
student monitor on the student latent) and the deployed student (:mod:`asgard.deploy.onboard`). It reads the
latent from the :class:`~asgard.defences.DefenceContext`; the expected state F(l_t) is computed from it here.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from asgard.defences.protocol import DefenceContext
from asgard.errors import ConfigError
from asgard.nets.invariant import RowFunction, invariant_rows

__all__ = ["MonitorDefence"]


class MonitorDefence:
    """A monitor M and an expected-state head F as a defence (stateless between steps).

    Args:
        head: F, latent ``(N, D)`` -> expected state ``(N, 12)``.
        monitor: M, ``(latent, received, expected state)`` -> executed ``(N, 4)``.
        chunk: evaluate in fixed chunks of this many rows (:func:`asgard.nets.invariant.invariant_rows`), so a
            drone's executed action does not depend on the batch it flies in (evaluation, deployment); None:
            one call over the batch (training rollouts, where batch invariance is not needed).
    """

    def __init__(self, head: nn.Module, monitor: nn.Module, chunk: int | None = None) -> None:
        self.head, self.monitor, self.chunk = head, monitor, chunk
        self._rows = RowFunction(self._executed, head, monitor)

    def reset(self, mask: np.ndarray) -> None:
        """No memory between steps."""

    def take_rows(self, rows: np.ndarray) -> None:
        """No memory between steps."""

    def _executed(self, latent: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        return self.monitor(latent, received, self.head(latent))

    @torch.no_grad()
    def correct_tensor(self, received: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """The executed action ``(N, 4)`` as a tensor (the torch form, for graphs and batched callers)."""
        if self.chunk is None:
            return self._executed(latent, received)
        return invariant_rows(self._rows, latent, received, chunk=self.chunk)

    @torch.no_grad()
    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The monitor's output for the received actions ``(N, 4)``, float64."""
        if context.latent is None:
            raise ConfigError("MonitorDefence: the step's context has no latent; the monitor reads the policy's "
                              "latent l_t (a pipeline without an encoder cannot run it)")
        rec = torch.from_numpy(np.asarray(received, dtype=np.float32))
        return self.correct_tensor(rec, context.latent).numpy().astype(np.float64)
