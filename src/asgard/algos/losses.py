"""The PPO loss terms as pure functions of tensors (so they can be checked against hand-computed numbers)."""

from __future__ import annotations

import torch


def clipped_surrogate(
    log_probs: torch.Tensor, old_log_probs: torch.Tensor, advantages: torch.Tensor, clip: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """PPO's clipped surrogate, as a loss to minimise.

    ``L = -mean(min(rho * A, clip(rho, 1 - clip, 1 + clip) * A))`` with ``rho = exp(log_probs - old_log_probs)``.

    Returns:
        ``(loss, clip_fraction, approx_kl)``: the loss; the fraction of samples with ``|rho - 1| > clip``; and
        the ``k3`` estimate ``mean((rho - 1) - log rho)`` of KL(old || new) (both detached).
    """
    log_ratio = log_probs - old_log_probs
    ratio = torch.exp(log_ratio)
    unclipped = ratio * advantages
    clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * advantages
    loss = -torch.minimum(unclipped, clipped).mean()
    with torch.no_grad():
        clip_frac = ((ratio - 1.0).abs() > clip).float().mean()
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
    return loss, clip_frac, approx_kl


def value_loss(
    values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor, value_clip: float | None
) -> torch.Tensor:
    """Mean squared error to the returns, optionally with PPO2-style value clipping.

    With ``value_clip = c``: ``mean(max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2))``.
    """
    err = (values - returns).square()
    if value_clip is None:
        return err.mean()
    v_clipped = old_values + (values - old_values).clamp(-value_clip, value_clip)
    return torch.maximum(err, (v_clipped - returns).square()).mean()
