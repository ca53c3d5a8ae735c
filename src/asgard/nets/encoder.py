"""The ASGARD / ARMOR teacher encoder: a VAE over (physical state o_t, privileged attack info x_t).

Paper, Teacher Phase: ``E_teacher(o_t, x_t)`` maps the teacher's full state ``s_t = <o_t, x_t>`` to an
action-attack-aware latent ``l_bar_t``, a reconstruction ``s_hat_t`` of its input and a prediction ``y_hat_t``
of the attack class. Here:

* ``TeacherEncoder.forward(obs, privileged) -> mu`` is the :class:`~asgard.nets.actor_critic.FeatureModule`
  the :class:`~asgard.nets.actor_critic.ActorCritic` calls (``actor_input="custom"``). It returns the *mean*
  latent: deterministic, so the log-probability PPO recomputes at update time is the one of the rollout.
* ``TeacherEncoder.encode(obs, privileged) -> VAEOutput`` adds the VAE's stochastic parts for the auxiliary
  losses: a reparameterised sample ``z``, the decoder's reconstruction of the encoder input from ``z``, and the
  attack-class logits of a classifier head on ``mu``.
* :func:`vae_losses` turns a :class:`VAEOutput` into weighted loss terms (``vae_recon``, ``vae_kl``,
  ``attack_ce``: sum them into the PPO loss) and detached diagnostics (``attack_acc`` ...: log only).

Both inputs arrive already normalised by the ActorCritic's running normalisers (``ActorCritic.normalize``);
the reconstruction target is the same normalised input (:meth:`TeacherEncoder.encoder_input`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
from torch import nn

from asgard.attacks.channels import NUM_ATTACK_CLASSES
from asgard.errors import ConfigError, check_enum
from asgard.nets.actor_critic import Activation, mlp

__all__ = [
    "LOGVAR_RANGE",
    "TeacherEncoder",
    "VAEEncoderConfig",
    "VAELosses",
    "VAEOutput",
    "gaussian_kl",
    "vae_losses",
]

LOGVAR_RANGE: tuple[float, float] = (-10.0, 4.0)
"""The encoder's log-variance is clamped to this range (std 0.0067 to 7.4), so ``exp`` cannot overflow or
collapse the sample early in training; the KL term keeps it well inside the range once trained."""


# ----------------------------------------------------------------------------- config helpers (shared)
def check_widths(field: str, value: Sequence[int], *, allow_empty: bool = True) -> tuple[int, ...]:
    """Return ``value`` as a tuple of positive ints, or raise :class:`ConfigError` naming ``field``."""
    try:
        widths = tuple(value)
    except TypeError:
        raise ConfigError(f"{field}={value!r} must be a sequence of positive integer widths") from None
    if not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in widths):
        raise ConfigError(f"{field}={value!r} must hold positive integer widths")
    if not allow_empty and not widths:
        raise ConfigError(f"{field}={value!r} must hold at least one width")
    return widths


def check_activation(field: str, value: Any) -> Activation:
    """Return ``value`` as an :class:`Activation`, or raise :class:`ConfigError` listing the allowed names."""
    return check_enum(field, value, Activation)


def check_positive_int(field: str, value: Any, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``, or raise :class:`ConfigError` naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{field}={value!r} must be an integer >= {minimum}")
    return int(value)


def check_weight(field: str, value: Any) -> float:
    """Return ``value`` as a finite float >= 0, or raise :class:`ConfigError` naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise ConfigError(f"{field}={value!r} must be a finite number >= 0")
    return float(value)


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class VAEEncoderConfig:
    """Architecture and loss weights of :class:`TeacherEncoder`."""

    latent_dim: int = 15
    """Size of the latent l_bar_t (the paper's 15), units."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the encoder MLP (input -> hidden... -> mu, logvar), units."""
    decoder_hidden: tuple[int, ...] | None = None
    """Hidden widths of the decoder MLP (z -> hidden... -> reconstruction); None mirrors ``hidden``."""
    classifier_hidden: tuple[int, ...] = ()
    """Hidden widths of the attack-class head on mu; the default () is a linear head, so the attack class
    must be *linearly* readable from the latent that the policy and the monitor consume (the encoder's MLP
    does the non-linear work)."""
    activation: Activation = Activation.ELU
    """Hidden-layer nonlinearity of the encoder, decoder and classifier (ELU: smooth, non-saturating, the
    usual choice for privileged-teacher encoders in RMA-style pipelines)."""
    use_privileged: bool = True
    """Feed the privileged info x_t to the encoder (ARMOR and ASGARD teachers do); False gives the
    observation-only ablation (the privileged input is then ignored and not reconstructed)."""
    kl_weight: float = 1e-3
    """Weight of ``vae_kl`` (nats summed over latent dims, mean over the batch). Small, as in a beta-VAE with
    beta << 1: the mean latent is the policy's input, and a strong KL pull toward N(0, I) would erase the
    attack information the policy and monitor need (posterior collapse)."""
    recon_weight: float = 1.0
    """Weight of ``vae_recon`` (MSE per element of the normalised input, so O(1) at the start)."""
    class_weight: float = 1.0
    """Weight of ``attack_ce`` (cross-entropy of the attack class, nats; log(6) = 1.79 at chance)."""
    num_classes: int = NUM_ATTACK_CLASSES
    """Number of attack classes y_t (6: none, pitch, roll, thrust, gain, multi)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "latent_dim", check_positive_int("VAEEncoderConfig.latent_dim", self.latent_dim))
        object.__setattr__(self, "hidden", check_widths("VAEEncoderConfig.hidden", self.hidden))
        if self.decoder_hidden is not None:
            object.__setattr__(
                self, "decoder_hidden", check_widths("VAEEncoderConfig.decoder_hidden", self.decoder_hidden)
            )
        object.__setattr__(
            self, "classifier_hidden", check_widths("VAEEncoderConfig.classifier_hidden", self.classifier_hidden)
        )
        object.__setattr__(self, "activation", check_activation("VAEEncoderConfig.activation", self.activation))
        if not isinstance(self.use_privileged, bool):
            raise ConfigError(f"VAEEncoderConfig.use_privileged={self.use_privileged!r} must be True or False")
        for name in ("kl_weight", "recon_weight", "class_weight"):
            object.__setattr__(self, name, check_weight(f"VAEEncoderConfig.{name}", getattr(self, name)))
        object.__setattr__(self, "num_classes", check_positive_int("VAEEncoderConfig.num_classes", self.num_classes, 2))

    @property
    def decoder_widths(self) -> tuple[int, ...]:
        """The decoder's hidden widths (``decoder_hidden`` or ``hidden`` reversed)."""
        return self.decoder_hidden if self.decoder_hidden is not None else tuple(reversed(self.hidden))


# ----------------------------------------------------------------------------- outputs
class VAEOutput(NamedTuple):
    """What :meth:`TeacherEncoder.encode` returns; all ``(B, ...)``."""

    mu: torch.Tensor
    """``(B, latent_dim)`` mean latent (what ``forward`` returns; the policy's input)."""
    logvar: torch.Tensor
    """``(B, latent_dim)`` log-variance of q(z | input), clamped to :data:`LOGVAR_RANGE`."""
    z: torch.Tensor
    """``(B, latent_dim)`` reparameterised sample ``mu + eps * exp(logvar / 2)``."""
    recon: torch.Tensor
    """``(B, in_dim)`` the decoder's reconstruction of the encoder input from ``z``."""
    class_logits: torch.Tensor
    """``(B, num_classes)`` attack-class logits from ``mu``."""


class VAELosses(NamedTuple):
    """What :func:`vae_losses` returns: terms to optimise, and diagnostics to log only."""

    losses: dict[str, torch.Tensor]
    """Weighted scalar loss terms ``vae_recon``, ``vae_kl``, ``attack_ce``: add every one to the loss (this
    dict can be returned as is by an :class:`~asgard.algos.hooks.AuxLoss`)."""
    diagnostics: dict[str, torch.Tensor]
    """Detached, unweighted scalars ``attack_acc`` (fraction), ``vae_recon_mse``, ``vae_kl_nats``,
    ``attack_ce_nats``, ``latent_std`` (mean posterior std): for logging, never for a loss."""


def gaussian_kl(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag exp(logvar)) || N(0, I)) per row, nats: ``(B, D), (B, D) -> (B,)``."""
    return 0.5 * (mu.square() + logvar.exp() - 1.0 - logvar).sum(dim=-1)


# ----------------------------------------------------------------------------- module
class TeacherEncoder(nn.Module):
    """VAE teacher encoder; a :class:`~asgard.nets.actor_critic.FeatureModule` whose features are the mean latent.

    Args:
        obs_dim: policy observation size (19 for the waypoint task).
        priv_dim: privileged info size (11 from the attack injector; may be 0 only with
            ``use_privileged=False``).
        cfg: architecture and loss weights.

    Attributes:
        out_dim: the feature size the ActorCritic reads (``cfg.latent_dim``).
        in_dim: the encoder input size (``obs_dim + priv_dim``, or ``obs_dim`` without privileged info).
    """

    def __init__(self, obs_dim: int, priv_dim: int, cfg: VAEEncoderConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or VAEEncoderConfig()
        if isinstance(obs_dim, bool) or not isinstance(obs_dim, int) or obs_dim <= 0:
            raise ConfigError(f"TeacherEncoder: obs_dim={obs_dim!r} must be a positive integer")
        if isinstance(priv_dim, bool) or not isinstance(priv_dim, int) or priv_dim < 0:
            raise ConfigError(f"TeacherEncoder: priv_dim={priv_dim!r} must be an integer >= 0")
        if cfg.use_privileged and priv_dim == 0:
            raise ConfigError(
                "TeacherEncoder: VAEEncoderConfig.use_privileged=True but priv_dim=0; give the privileged info "
                "size or set use_privileged=False"
            )
        self.cfg = cfg
        self.obs_dim, self.priv_dim = int(obs_dim), int(priv_dim)
        self.in_dim = self.obs_dim + (self.priv_dim if cfg.use_privileged else 0)
        self.out_dim = cfg.latent_dim
        # One MLP whose last layer holds both heads: [mu, logvar] = split(posterior(x)).
        self.posterior = mlp(self.in_dim, cfg.hidden, 2 * cfg.latent_dim, cfg.activation)
        self.decoder = mlp(cfg.latent_dim, cfg.decoder_widths, self.in_dim, cfg.activation)
        self.classifier = mlp(cfg.latent_dim, cfg.classifier_hidden, cfg.num_classes, cfg.activation)
        # (obs, privileged, versions, grad mode, mu, logvar) of the last posterior, see _cached_posterior
        self._last: tuple[Any, ...] | None = None

    def encoder_input(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """The encoder's input and the reconstruction target: ``[obs, privileged]`` ``(B, in_dim)``
        (``obs`` alone with ``use_privileged=False``)."""
        if obs.ndim != 2 or obs.shape[-1] != self.obs_dim:
            raise ConfigError(f"TeacherEncoder: obs has shape {tuple(obs.shape)}; expected (B, {self.obs_dim})")
        if not self.cfg.use_privileged:
            return obs
        if privileged.shape != (obs.shape[0], self.priv_dim):
            raise ConfigError(
                f"TeacherEncoder: privileged has shape {tuple(privileged.shape)}; "
                f"expected ({obs.shape[0]}, {self.priv_dim})"
            )
        return torch.cat((obs, privileged), dim=-1)

    def _posterior(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = self.posterior(x).chunk(2, dim=-1)  # (B, D), (B, D)
        return mu, logvar.clamp(*LOGVAR_RANGE)

    def _weights_version(self) -> int:
        """Changes whenever a posterior weight is modified in place (an optimiser step, a load)."""
        return sum(p._version for p in self.posterior.parameters())

    def forward(self, obs: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """Mean latent ``(B, latent_dim)`` of normalised ``obs (B, obs_dim)``, ``privileged (B, priv_dim)``.

        The posterior of the last call is reused by the next call (this or :meth:`encode`) on the *same* input
        tensor objects with unchanged weights and the same autograd mode: the same values and the same graph,
        one pass less (a PPO minibatch's forward and its VAE losses; a rollout step's policy and monitor)."""
        return self._cached_posterior(obs, privileged)[0]

    def _cached_posterior(self, obs: torch.Tensor, privileged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The posterior, reused from the last call when nothing it depends on changed; with autograd on, a
        kept graph is handed out once only (a second backward through it would fail)."""
        grad = torch.is_grad_enabled()
        version = (self._weights_version(), obs._version, privileged._version)
        last, self._last = self._last, None
        if last is not None and last[0] is obs and last[1] is privileged and last[2] == version and last[3] == grad:
            if not grad:
                self._last = last
            return last[4], last[5]
        mu, logvar = self._posterior(self.encoder_input(obs, privileged))
        self._last = (obs, privileged, version, grad, mu, logvar)
        return mu, logvar

    def encode(self, obs: torch.Tensor, privileged: torch.Tensor) -> VAEOutput:
        """Full VAE pass (sample drawn with torch's global generator); inputs as in :meth:`forward`."""
        mu, logvar = self._cached_posterior(obs, privileged)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)  # (B, D)
        return VAEOutput(mu=mu, logvar=logvar, z=z, recon=self.decoder(z), class_logits=self.classifier(mu))

    def losses(self, obs: torch.Tensor, privileged: torch.Tensor, labels: torch.Tensor) -> VAELosses:
        """:meth:`encode` then :func:`vae_losses` against this encoder's own input and ``labels (B,)``."""
        out = self.encode(obs, privileged)
        return vae_losses(out, self.encoder_input(obs, privileged), labels, self.cfg)


def vae_losses(out: VAEOutput, target_input: torch.Tensor, labels: torch.Tensor, cfg: VAEEncoderConfig) -> VAELosses:
    """Weighted VAE and attack-class loss terms, plus detached diagnostics.

    Args:
        out: an :meth:`TeacherEncoder.encode` result.
        target_input: ``(B, in_dim)`` what the decoder should reconstruct (the encoder input,
            :meth:`TeacherEncoder.encoder_input`).
        labels: ``(B,)`` integer attack classes y_t in ``[0, num_classes)``.
        cfg: the encoder's config (loss weights).

    Returns:
        ``VAELosses(losses, diagnostics)``. ``losses``: ``vae_recon = recon_weight * MSE`` (mean over rows and
        input dims), ``vae_kl = kl_weight * mean_b KL(q(z|x_b) || N(0, I))`` (summed over latent dims),
        ``attack_ce = class_weight * cross_entropy``. ``diagnostics`` (detached, never to be optimised):
        ``attack_acc``, ``vae_recon_mse``, ``vae_kl_nats``, ``attack_ce_nats``, ``latent_std``.

    Raises:
        ConfigError: mismatched shapes or non-integer labels.
    """
    if target_input.shape != out.recon.shape:
        raise ConfigError(
            f"vae_losses: target_input has shape {tuple(target_input.shape)}; expected {tuple(out.recon.shape)}"
        )
    if labels.shape != out.class_logits.shape[:1] or labels.dtype.is_floating_point or labels.dtype == torch.bool:
        raise ConfigError(
            f"vae_losses: labels have shape {tuple(labels.shape)} and dtype {labels.dtype}; expected integer "
            f"class indices of shape ({out.class_logits.shape[0]},)"
        )
    labels = labels.long()
    recon = nn.functional.mse_loss(out.recon, target_input)
    kl = gaussian_kl(out.mu, out.logvar).mean()
    ce = nn.functional.cross_entropy(out.class_logits, labels)
    losses = {
        "vae_recon": cfg.recon_weight * recon,
        "vae_kl": cfg.kl_weight * kl,
        "attack_ce": cfg.class_weight * ce,
    }
    with torch.no_grad():
        diagnostics = {
            "attack_acc": (out.class_logits.argmax(dim=-1) == labels).float().mean(),
            "vae_recon_mse": recon.detach(),
            "vae_kl_nats": kl.detach(),
            "attack_ce_nats": ce.detach(),
            "latent_std": torch.exp(0.5 * out.logvar).mean(),
        }
    return VAELosses(losses=losses, diagnostics=diagnostics)
