"""The teacher phase: the ASGARD teacher and the ARMOR teacher, assembled from the shared PPO.

Both teachers: a VAE encoder E(o_t, x_t) gives the 15-d latent; the actor acts on the latent (the critic reads
the observation and x_t); the VAE losses (reconstruction, KL, attack classification) are auxiliary losses of
the same PPO update. The ASGARD teacher adds the expected-state head F(latent) (regressed on the clean next
state the env returns) and the monitor M(latent, received action, F(latent)) (regressed on the policy's own
action); the monitor is the rollouts' defence (:class:`~asgard.defences.monitor.MonitorDefence`, after the env's
attack point), so its output is what the drone executes. ARMOR has neither: the received action executes.

What each loss updates (``detach_inputs`` of the heads):
- PPO loss: actor, critic and encoder (the policy gradient flows into the latent, as in ARMOR).
- VAE reconstruction + KL + attack classification: encoder (and its decoder/classifier heads).
- expected-state loss: F only (its input latent is detached), so F cannot bend the policy's latent.
- policy invariance (ASGARD, ours): the actor and E, on synthetic attack contexts only: the policy's mean action
  under an attack's x_t is pulled to its mean action for the same state with a clean x_t (held fixed). The
  monitor is what answers an attack; measured without this term, a trained teacher's policy moved its pitch
  and roll by 0.3 on average when only x_t said "roll attack", and that learned reaction flew drones out of
  the volume even with the bias restored.
- monitor loss (real and synthetic attacks): M and the encoder E (end to end, as the paper trains it), never
  the policy head, the critic or F (F's output enters detached). The latent has to carry the attack's bias
  precisely enough for M to subtract it; measured offline on a trained teacher, fine-tuning M alone left a
  16 % residual of the roll bias, M and E together 10 % and still falling. ``TeacherConfig.monitor`` with
  ``detach_inputs=True`` restores the M-only variant.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from asgard.algos.storage import Batch
from asgard.attacks import AttackSpec, channel_mask
from asgard.defences.monitor import MonitorDefence
from asgard.errors import check_choice, check_positive
from asgard.layout import PRIVILEGED
from asgard.nets import (
    MONITOR_LOSSES,
    ExpectedStateConfig,
    ExpectedStateHead,
    Monitor,
    MonitorConfig,
    TeacherEncoder,
    VAEEncoderConfig,
    monitor_diagnostics,
    monitor_loss,
    vae_losses,
)

TEACHER_METHODS: tuple[str, ...] = ("asgard-teacher", "armor-teacher")
"""Methods built by this module."""


@dataclass(frozen=True)
class TeacherConfig:
    """Networks and loss weights of the teacher phase."""

    encoder: VAEEncoderConfig = field(default_factory=VAEEncoderConfig)
    """The VAE encoder (15-d latent, attack-class head)."""
    expected_state: ExpectedStateConfig = field(default_factory=ExpectedStateConfig)
    """F: latent -> clean next state (ASGARD only)."""
    monitor: MonitorConfig = field(default_factory=lambda: MonitorConfig(gated=True, detach_inputs=False))
    """M: (latent, received action, expected state) -> corrected action (ASGARD only); ``detach_inputs=False``:
    the monitor loss also trains the encoder (the expected state is detached by the teacher's losses). The gated
    form (``gated=True``, :mod:`asgard.nets.monitor`; the student monitor takes the teacher's architecture), not
    the paper's residual one: measured at the quick budgets (4.1e6 teacher steps, 1e6 student steps, seed 0, 32
    missions per attack, 2026-12-16), the deployed ASGARD student succeeded at 0.5 m in 100 / 100 / 100 / 97 /
    100 / 100 % of clean / pitch / roll / thrust / gain / all missions (residual: 62 % clean; within 5 m 97,
    100, 94, 53, 81, 100 %, thrust crashing in 50 %), clean pass-through 0.0001 (residual 0.028); a pitch-only
    gated teacher (2e6 steps) left 1.1 % of unseen thrust and 0.3 % of unseen gain biases (roll 45 %). Under the
    paper's threat model it learns what :class:`~asgard.defences.recompute.RecomputeDefence` computes outright:
    compare the two in every report."""
    state_weight: float = 1.0
    """Weight of the expected-state loss."""
    monitor_weight: float = 10.0
    """Weight of the monitor loss (real and synthetic attacks). 10, not 1: the monitor loss also trains the
    shared encoder, and its weight sets the monitor's share of the encoder's gradient against the VAE, PPO and
    expected-state terms; the roll channel's residual was limited by the encoder's precision. Measured at 1e7
    steps (seed 0, 100 missions per attack), restore ratio weight 1 -> 10: roll 0.136 -> 0.089, pitch 0.041 ->
    0.034, thrust 0.027 -> 0.018, gain 0.008 -> 0.007, all 0.043 -> 0.026; clean success at 0.5 m 93 -> 97 %,
    no crashes, clean pass-through 0.006 -> 0.007. Screened against it at 4.9e6 steps and not kept: a wider
    monitor (128, 128), an L1 loss (see ``monitor_loss``), L1 plus MSE, and L1 on the monitor alone."""
    monitor_loss: str = "mse"
    """Kind of the monitor loss (real and synthetic attacks): "mse" (the paper's regression) or "l1" (mean
    absolute error, the restore ratio's own norm; its gradient does not fade as a residual shrinks). Measured
    at 4.9e6 steps (seed 0, 40 missions per attack), restore ratio MSE -> L1: roll 0.16 -> 0.08, all 0.061 ->
    0.021, gain 0.012 -> 0.009, clean pass-through 0.009 -> 0.005; but pitch 0.050 -> 0.077, and over 100
    missions the L1 teacher crashed in 8 % of clean and 9 % of pitch missions (MSE: 0 and 0): L1's gradient
    has the same size however small the residual, and the monitor loss also trains the encoder the policy
    reads. Hence MSE by default."""
    invariance_weight: float = 1.0
    """Weight of the policy-invariance loss (ASGARD only; 0 turns it off): mean squared difference between the
    policy's mean action under a synthetic attack's x_t and under a clean x_t for the same state."""
    synthetic_attacks: bool = True
    """Also train the monitor on a synthetic attack per minibatch row: an attack drawn from the training
    scenario's presets is written into x_t (the encoder re-encodes it) and added to the policy's action, so the
    monitor sees every bias of the scenario's ranges, not only the ~8 % of rollout steps that are attacked (the
    paper: the teacher sees the attack context through x_t, so no fresh attacks need simulating). Never uses
    presets outside the training scenario, so zero-shot evaluations stay unseen."""

    def __post_init__(self) -> None:
        check_positive("TeacherConfig.state_weight", self.state_weight, allow_zero=True)
        check_positive("TeacherConfig.monitor_weight", self.monitor_weight, allow_zero=True)
        check_positive("TeacherConfig.invariance_weight", self.invariance_weight, allow_zero=True)
        check_choice("TeacherConfig.monitor_loss", self.monitor_loss, MONITOR_LOSSES)


MONITOR_FORMS: dict[str, MonitorConfig] = {
    "gated": TeacherConfig().monitor,
    "residual": MonitorConfig(gated=False, detach_inputs=False),
    "direct": MonitorConfig(residual=False, detach_inputs=False),
}
"""The monitor forms of the ablation (issue 18; :mod:`asgard.nets.monitor`): ``gated``, the default; ``residual``,
the paper's (received + an MLP's correction, zero-initialised), the default until results version 3; ``direct``, an
MLP that outputs the executed action. The student monitor takes its teacher's form."""


class SyntheticAttacks:
    """Draws constant attacks of a scenario's presets as raw privileged info x_t and action biases (torch)."""

    def __init__(self, specs: tuple[AttackSpec, ...], seed: int = 0) -> None:
        self.low = torch.tensor(np.array([s.low for s in specs]), dtype=torch.float32)  # (P, 4)
        self.high = torch.tensor(np.array([s.high for s in specs]), dtype=torch.float32)
        self.mask = torch.tensor(np.array([channel_mask(s.channels) for s in specs]), dtype=torch.float32)
        self.dur = torch.tensor([[s.min_duration_s, s.max_duration_s] for s in specs], dtype=torch.float32)
        self.generator = torch.Generator().manual_seed(seed)

    def sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x_t (n, 11) raw, bias (n, 4))`` for ``n`` rows, each an active window of a random preset."""
        g = self.generator
        k = torch.randint(len(self.low), (n,), generator=g)
        u = torch.rand(n, 4, generator=g)
        mask = self.mask[k]
        bias = (self.low[k] + u * (self.high[k] - self.low[k])) * mask
        dur = self.dur[k, 0] + torch.rand(n, generator=g) * (self.dur[k, 1] - self.dur[k, 0])
        elapsed = torch.rand(n, generator=g) * dur
        priv = PRIVILEGED.pack(bias=bias, active=torch.ones(n), elapsed_s=elapsed, duration_s=dur,
                               target_channels=mask)
        return priv, bias


class TeacherLosses:
    """The auxiliary losses of a teacher, on one PPO minibatch."""

    def __init__(self, encoder: TeacherEncoder, cfg: TeacherConfig, head: ExpectedStateHead | None = None,
                 monitor: Monitor | None = None, synthetic: SyntheticAttacks | None = None) -> None:
        self.encoder, self.cfg, self.head, self.monitor, self.synthetic = encoder, cfg, head, monitor, synthetic
        self.priv_normalizer: torch.nn.Module | None = None
        self.actor_critic: Any = None

    def bind(self, actor_critic: torch.nn.Module) -> None:
        """Give the losses the actor-critic (its x_t normaliser: synthetic x_t must be normalised like the real;
        its actor: the invariance loss)."""
        self.priv_normalizer = actor_critic.priv_normalizer
        self.actor_critic = actor_critic

    def __call__(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Named loss terms, plus ``diag/...`` diagnostics (logged, not optimised)."""
        labels = batch.extras["attack_label"].squeeze(-1).long()
        out = self.encoder.encode(batch.obs, batch.privileged)
        vae = vae_losses(out, self.encoder.encoder_input(batch.obs, batch.privileged), labels, self.encoder.cfg)
        terms: dict[str, torch.Tensor] = dict(vae.losses)
        terms.update({f"diag/{k}": v for k, v in vae.diagnostics.items()})
        if self.head is None or self.monitor is None:
            return terms
        latent = out.mu
        pred_state = self.head(latent)
        target = self.head.target(batch.extras["state_before"], batch.extras["clean_next_state"])
        terms["expected_state"] = self.cfg.state_weight * self.head.loss(pred_state, target)
        received = batch.extras["received_action"]
        clean = batch.clean_actions  # the policy's clean action (clipped sample) before the attack point
        # the monitor loss never trains F; the gated form's anchor learns the clean action on every row
        corrected, anchor = self.monitor.forward_parts(latent, received, pred_state.detach())
        terms["monitor"] = self.cfg.monitor_weight * monitor_loss(corrected, clean, self.cfg.monitor_loss)
        if anchor is not None:
            terms["monitor_anchor"] = self.cfg.monitor_weight * monitor_loss(anchor, clean, self.cfg.monitor_loss)
        attacked = torch.any(received != clean, dim=-1)
        terms.update({f"diag/{k}": v for k, v in monitor_diagnostics(corrected, received, clean, attacked).items()})
        terms["diag/monitor_attacked_fraction"] = attacked.float().mean()
        if self.synthetic is not None and self.priv_normalizer is not None:
            priv_raw, bias = self.synthetic.sample(clean.shape[0])
            priv_syn = self.priv_normalizer(priv_raw).detach()
            latent_syn = self.encoder(batch.obs, priv_syn)
            corrected_syn, anchor_syn = self.monitor.forward_parts(latent_syn, clean + bias,
                                                                   self.head(latent_syn).detach())
            terms["monitor_synthetic"] = self.cfg.monitor_weight * monitor_loss(corrected_syn, clean,
                                                                                self.cfg.monitor_loss)
            if anchor_syn is not None:
                terms["monitor_synthetic_anchor"] = self.cfg.monitor_weight * monitor_loss(
                    anchor_syn, clean, self.cfg.monitor_loss)
            ratio = (corrected_syn - clean).abs().sum() / bias.abs().sum().clamp_min(1e-9)
            terms["diag/monitor_synthetic_restore_ratio"] = ratio.detach()
            if self.cfg.invariance_weight > 0 and self.actor_critic is not None:
                ac = self.actor_critic
                with torch.no_grad():
                    calm = ac.action_mean(batch.obs, self.priv_normalizer(torch.zeros_like(priv_raw)))
                shift = ac.actor(latent_syn) - calm
                terms["policy_invariance"] = self.cfg.invariance_weight * shift.pow(2).mean()
                terms["diag/policy_attack_shift"] = shift.detach().abs().mean()
        return terms


@dataclass
class TeacherParts:
    """What a teacher method adds to the shared actor-critic and PPO (see :func:`teacher_parts`)."""

    encoder: TeacherEncoder
    """The VAE encoder E(o_t, x_t): the actor's features module."""
    aux_losses: list[TeacherLosses]
    """PPO's auxiliary losses (VAE terms; ASGARD: expected state, monitor, invariance)."""
    extras: dict[str, int]
    """Per-step rollout fields the losses read from the env's info, name -> size."""
    head: ExpectedStateHead | None = None
    """F (ASGARD only)."""
    monitor: Monitor | None = None
    """The teacher monitor M (ASGARD only)."""

    @property
    def extra_modules(self) -> dict[str, torch.nn.Module]:
        """Modules PPO trains and checkpoints besides the actor-critic (``extra/<name>.``)."""
        if self.head is None or self.monitor is None:
            return {}
        return {"expected_state": self.head, "monitor": self.monitor}

    @property
    def defence(self) -> MonitorDefence | None:
        """The rollouts' defence after the attack point: the monitor (None for ARMOR)."""
        if self.head is None or self.monitor is None:
            return None
        return MonitorDefence(self.head, self.monitor)


def teacher_parts(method: str, obs_dim: int, priv_dim: int, cfg: TeacherConfig,
                  attack_specs: tuple[AttackSpec, ...] = (), seed: int = 0) -> TeacherParts:
    """The networks, auxiliary losses and rollout extras of a teacher method.

    ``attack_specs`` are the training scenario's attacks (for the monitor's synthetic attacks).
    """
    encoder = TeacherEncoder(obs_dim, priv_dim, cfg.encoder)
    if method == "armor-teacher":
        return TeacherParts(encoder, [TeacherLosses(encoder, cfg)], {"attack_label": 1})
    head = ExpectedStateHead(encoder.out_dim, cfg.expected_state)
    monitor = Monitor(encoder.out_dim, cfg=cfg.monitor)
    synthetic = SyntheticAttacks(attack_specs, seed) if cfg.synthetic_attacks and attack_specs else None
    return TeacherParts(
        encoder,
        [TeacherLosses(encoder, cfg, head, monitor, synthetic)],
        {"attack_label": 1, "received_action": 4, "clean_next_state": 12, "state_before": 12},
        head,
        monitor,
    )
