"""Running mean / variance normaliser for observations (a torch module, so its state travels with the model).

The statistics are kept in float64 buffers and merged batch by batch with the parallel-variance formula of
Chan, Golub and LeVeque (the one SB3's ``RunningMeanStd`` uses), so a stream of batches gives the same mean and
(population) variance as NumPy over the concatenated stream. Because ``mean``, ``var`` and ``count`` are
registered buffers they are part of the owning module's ``state_dict`` and are saved as tensors with it.
"""

from __future__ import annotations

import torch
from torch import nn

from asgard.errors import ConfigError


class RunningNormalizer(nn.Module):
    """``y = clip((x - mean) / sqrt(var + eps), -clip, clip)`` with running statistics over dim 0.

    Args:
        dim: feature size; a ``dim`` of 0 is allowed and gives an empty pass-through.
        clip: bound on the normalised value, in standard deviations (``None``: no clipping).
        eps: added to the variance before the square root.
        enabled: when False the module is the identity (and ``update`` does nothing); the buffers still exist so
            checkpoints have the same keys either way.
    """

    def __init__(self, dim: int, *, clip: float | None = 10.0, eps: float = 1e-8, enabled: bool = True) -> None:
        super().__init__()
        if dim < 0:
            raise ConfigError(f"RunningNormalizer.dim={dim} must be >= 0")
        if clip is not None and not clip > 0:
            raise ConfigError(f"RunningNormalizer.clip={clip} must be > 0 or None")
        self.dim = int(dim)
        self.clip = clip
        self.eps = float(eps)
        self.enabled = bool(enabled)
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.mean: torch.Tensor
        self.var: torch.Tensor
        self.count: torch.Tensor

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of the batch ``x`` ``(B, dim)`` into the running ones."""
        if not self.enabled or self.dim == 0 or x.shape[0] == 0:
            return
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ConfigError(f"RunningNormalizer.update: x has shape {tuple(x.shape)}; expected (B, {self.dim})")
        x64 = x.to(torch.float64)
        b = float(x64.shape[0])
        b_mean = x64.mean(dim=0)
        b_var = x64.var(dim=0, unbiased=False)
        n = self.count
        total = n + b
        delta = b_mean - self.mean
        new_mean = self.mean + delta * (b / total)
        m2 = self.var * n + b_var * b + delta.square() * (n * b / total)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Normalise ``x`` ``(..., dim)`` with the current statistics; returns ``x``'s dtype."""
        if not self.enabled or self.dim == 0:
            return x
        mean = self.mean.to(x.dtype)
        std = torch.sqrt(self.var + self.eps).to(x.dtype)
        y = (x - mean) / std
        if self.clip is not None:
            y = y.clamp(-self.clip, self.clip)
        return y

    def extra_repr(self) -> str:
        return f"dim={self.dim}, clip={self.clip}, enabled={self.enabled}"


class RewardScaler(nn.Module):
    """Divides rewards by the running std of each env's discounted return (as SB3's VecNormalize does).

    Keeps value targets of order one whatever the reward's scale, so the critic's gradients do not swamp the
    policy's in the jointly clipped update. Its buffers are saved with the model, so a resumed run continues
    exactly.
    """

    def __init__(self, num_envs: int, gamma: float, eps: float = 1e-8) -> None:
        super().__init__()
        self.gamma = float(gamma)
        self.eps = float(eps)
        self.stats = RunningNormalizer(1, clip=None)
        self.register_buffer("returns", torch.zeros(num_envs, dtype=torch.float64))

    def forward(self, reward: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        """Update the statistics with this step's rewards (N,) and return them scaled; ``done`` resets returns."""
        self.returns.mul_(self.gamma).add_(reward.to(torch.float64))
        self.stats.update(self.returns[:, None])
        scaled = reward.to(torch.float64) / torch.sqrt(self.stats.var[0] + self.eps)
        self.returns.masked_fill_(done.to(torch.bool), 0.0)
        return scaled.to(reward.dtype)
