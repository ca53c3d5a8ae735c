"""Hyper-parameters of on-policy student distillation (:class:`~asgard.algos.distill.Distillation`).

The ``monitor_*`` fields configure the ASGARD student monitor's part of distillation
(:class:`asgard.methods.student_monitor.StudentMonitorHook`); they live here, with the rest of the student phase's
losses, so a run's ``config.json`` holds every weight of the loss it optimised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asgard.algos.ppo import LrSchedule
from asgard.errors import ConfigError, check_choice
from asgard.nets.encoder import check_positive_int, check_weight
from asgard.nets.monitor import MONITOR_LOSSES

__all__ = ["DistillConfig"]


@dataclass(frozen=True)
class DistillConfig:
    """Hyper-parameters of :class:`Distillation`."""

    n_steps: int = 80
    """Rollout length per env between updates, control steps, and so the truncated-BPTT length: the student's
    LSTM runs on over episodes (its state carried across rollouts), but its gradients reach back at most to the
    rollout's start. 80 is the paper's "80-step history", read as the memory the student is trained on."""
    n_epochs: int = 8
    """Passes over each rollout. 8 (with 8 minibatches), not 4 x 4: a stateful rollout of 80 x 64 steps holds
    5 120 correlated samples in 64 sequences, and at 4 x 4 the student made 16 gradient steps per rollout.
    Measured (2026-12-16, ASGARD student of a 3e6-step teacher, 32 clean missions): 4 x 4 at 3e5 steps, 0 % within
    5 m; 4 x 4 at 1e6, 78 % within 5 m, 38 % at 0.5 m, 16 % crashes; 8 x 8 at 1e6, 94 % within 5 m, 53 % at 0.5 m,
    no crash (3.3 min of distillation at about 5 000 env steps/s under load)."""
    num_minibatches: int = 8
    """Minibatches per epoch: the rollout's envs split into this many groups, each with all its steps (at most
    the number of envs; 8 groups of 8 at the CLI's 64 envs)."""
    lr: float = 1e-3
    """Adam learning rate of the student encoder and the student monitor (at the start, under ``lr_schedule``)."""
    lr_schedule: LrSchedule = LrSchedule.CONSTANT
    """How the learning rate moves over the run: ``constant`` (``lr`` throughout) or ``linear`` (``lr`` times the
    fraction of iterations still to come, as PPO's; it ends near 0). Why ``linear`` exists: at a constant 1e-3 the
    distillation loss does not settle (L_feat swings 0.02-0.2 between iterations late in a 1e6-step run), so where a
    run stops decides the student's precision: of one quick-preset run (2026-12-25, AMD EPYC, 32 clean missions)
    the checkpoints at 5.1e5 and 7.7e5 steps flew every mission to 0.5 m, its last (1e6) 72 %; three linear runs
    of the same teacher flew 100 % at 0.5 m under every Table 2 attack (``asgard.experiments.presets``, quick).
    The quick preset distils with ``linear``; the default stays ``constant``, the schedule of every committed
    paper-scale student (a new default would give them new keys)."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    max_grad_norm: float | None = 1.0
    """Gradient-norm clip per module (encoder; monitor), or None."""
    feat_weight: float = 1.0
    """Weight of L_feat = MSE(l, l_bar) (latent units squared)."""
    act_weight: float = 10.0
    """Weight of L_act = MSE(pi(l), pi(l_bar)), the policy's mean actions (action units squared). Measured at 1
    (3e5 steps): L_feat 0.11 but an ASGARD student flying only 34 % of clean missions, since the latent error that
    matters is the part the policy reads, and the velocity action's unit direction magnifies small action errors
    near waypoints; 10 weights that part up."""
    attack_weight: float = 0.1
    """Weight of L_attack, cross-entropy of the attack class (nats; log 6 = 1.79 at chance). Its gradient
    reaches the latent through the linear attack head, and at weight 1 it outweighs L_feat, whose scale is the
    teacher latent's (measured: with a barely trained teacher, latent variance 0.02, L_feat on a fixed dataset
    *rose* 10x at weight 1 and fell 44 % at 0.1); the teacher latent already carries the attack class linearly,
    so matching it is the main route to the class."""
    kl_weight: float = 1e-3
    """Weight of the temporal VAE's KL(N(mu, exp(logvar)) || N(0, I)) (nats; small, as the teacher's)."""
    monitor_weight: float = 1.0
    """Weight of the student-monitor loss (ASGARD only; action units squared)."""
    monitor_synthetic_weight: float = 1.0
    """Weight of the synthetic-attack student-monitor loss (ASGARD only, when the distillation scenario has
    attacks; 0 turns it off; action units squared): on every row, a constant bias of a random preset is added
    to the student's action, and the student monitor (on the student latent of the real, unattacked history)
    regresses the teacher monitor's output for that action, the teacher latent re-encoded with the matching
    x_t. Measured without it: real attacks cover about 7 % of the distillation steps (p_attack 0.5, most
    windows start after the mission ends), about 1.4 % per channel, and the student monitor left 45-115 % of
    the bias (teacher: 5-32 %). The teacher monitor's own synthetic loss is the same idea."""
    monitor_loss: str = "mse"
    """Kind of both student-monitor losses: "mse" or "l1" (``asgard.nets.monitor_loss``). Unlike the teacher's,
    these losses train the student monitor only (its latent input is detached), so an L1 loss cannot bend the
    latent the policy reads. Measured on the paper-scale seed-0 student (3e5 steps, 100 missions each), MSE ->
    L1: clean success at 0.5 m 13 -> 35 %, clean pass-through 0.042 either way, crashes under thrust 9 -> 11 %
    and under gain 14 -> 10 %; MSE is kept, since the pass-through error it was meant to cut did not move."""
    sample_latent: bool = True
    """Compute L_feat on the reparameterised sample ``z = mu + eps exp(logvar / 2)`` (as the teacher VAE's
    reconstruction does), so the log-variance is trained by L_feat against the KL and carries the student's
    uncertainty; False regresses ``mu`` only (the log-variance then just follows the KL to 0). L_act, the
    attack head and the monitor always read ``mu``, the deployed latent."""

    def __post_init__(self) -> None:
        for name in ("n_steps", "n_epochs", "num_minibatches"):
            object.__setattr__(self, name, check_positive_int(f"DistillConfig.{name}", getattr(self, name)))
        for name in ("lr", "adam_eps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"DistillConfig.{name}={v!r} must be a finite number > 0")
        g = self.max_grad_norm
        if g is not None and (isinstance(g, bool) or not isinstance(g, int | float) or not g > 0):
            raise ConfigError(f"DistillConfig.max_grad_norm={g!r} must be a number > 0 or None")
        for name in ("feat_weight", "act_weight", "attack_weight", "kl_weight", "monitor_weight",
                     "monitor_synthetic_weight"):
            object.__setattr__(self, name, check_weight(f"DistillConfig.{name}", getattr(self, name)))
        check_choice("DistillConfig.monitor_loss", self.monitor_loss, MONITOR_LOSSES)
        object.__setattr__(self, "lr_schedule", LrSchedule.checked("DistillConfig.lr_schedule", self.lr_schedule))
        if not isinstance(self.sample_latent, bool):
            raise ConfigError(f"DistillConfig.sample_latent={self.sample_latent!r} must be True or False")
