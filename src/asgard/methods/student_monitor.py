"""The ASGARD student monitor's part of distillation: a :class:`~asgard.algos.distill.DistillHook`.

The student monitor M_s (the teacher monitor's architecture, initialised from its weights) is the rollouts'
defence after the env's attack point, reading the student latent. Per step it stores what it received,
``a'_s = a_s + b_t``, and its target: the teacher monitor's output for that same received action,
``M_t(l_bar, a'_s, F(l_bar))``. The teacher monitor, which knows the attack through x_t, passes a clean ``a'_s``
through and restores an attacked one to ``a_s``. (The paper's literal target, the teacher monitor on the
*teacher's* action plus the same bias, also pulled the student monitor's clean actions toward the teacher's by
0.05 per channel and cut clean success from 34 % to 3 %, measured.) Its losses, both of
``DistillConfig.monitor_loss``'s kind and training the student monitor only (the latent and F's output enter
detached)::

    w_monitor   ||M_s(l, a'_s, F(l)) - M_t(l_bar, a'_s, F(l_bar))||
    w_synthetic ||M_s(l, a_s + b~, F(l)) - M_t(E_t(o_t, x~), a_s + b~, F(E_t(o_t, x~)))||

the second on every row, with a random constant bias b~ of the scenario's presets and its privileged info x~
(``DistillConfig.monitor_synthetic_weight``; the teacher's own synthetic loss is the same idea).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from asgard.algos.distill import DistillConfig, DistillData, FrozenTeacher, as_tensor
from asgard.defences.monitor import MonitorDefence
from asgard.errors import ConfigError
from asgard.methods.teacher import SyntheticAttacks
from asgard.nets import Monitor
from asgard.nets.monitor import monitor_loss
from asgard.nets.student import StudentOutput

__all__ = ["StudentMonitorHook"]


class StudentMonitorHook:
    """The ASGARD student monitor in distillation (see the module docstring).

    Args:
        teacher: the frozen teacher; it must have F and a teacher monitor.
        monitor: the student monitor to train.
        cfg: the distillation config (``monitor_weight``, ``monitor_synthetic_weight``, ``monitor_loss``).
        synthetic: synthetic attacks for the synthetic loss; None (or a zero weight) turns that loss off.
    """

    def __init__(self, teacher: FrozenTeacher, monitor: Monitor, cfg: DistillConfig,
                 synthetic: SyntheticAttacks | None = None) -> None:
        if teacher.head is None or teacher.monitor is None:
            raise ConfigError("StudentMonitorHook: a student monitor is distilled from the teacher monitor, but this "
                              "teacher has no expected-state head / monitor (an ARMOR teacher?)")
        self.teacher, self.monitor, self.cfg = teacher, monitor, cfg
        self.head, self.teacher_monitor = teacher.head, teacher.monitor
        self.synthetic = synthetic if cfg.monitor_synthetic_weight > 0 else None
        """The synthetic attacks (None: no synthetic loss)."""
        self.defence = MonitorDefence(self.head, monitor)
        """The student monitor on the student latent, after the env's attack point."""

    def fields(self) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
        """``received`` (a'_s), ``monitor_target`` (M_t on it) and, with synthetic attacks, ``teacher_obs``."""
        out = {"received": ((4,), torch.float32), "monitor_target": ((4,), torch.float32)}
        if self.synthetic is not None:  # o_t normalised as the teacher does, to re-encode with a synthetic x_t
            out["teacher_obs"] = ((self.teacher.model.obs_dim,), torch.float32)
        return out

    def modules(self) -> dict[str, nn.Module]:
        """The student monitor (checkpoint prefix ``monitor/``)."""
        return {"monitor": self.monitor}

    def weights(self) -> dict[str, float]:
        """``monitor`` and ``monitor_synthetic`` weights (a gated monitor's ``monitor_anchor`` takes the first)."""
        out = {"monitor": self.cfg.monitor_weight, "monitor_synthetic": self.cfg.monitor_synthetic_weight}
        if self.monitor.cfg.gated:
            out["monitor_anchor"] = self.cfg.monitor_weight
        return out

    def on_act(self, teacher_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """The teacher-normalised o_t, for the synthetic loss."""
        return {"teacher_obs": teacher_obs} if self.synthetic is not None else {}

    @torch.no_grad()
    def on_env_step(self, row: DistillData, info: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """The received action and the teacher monitor's output for it."""
        l_bar = row["teacher_latent"]
        received = as_tensor(info["received_action"])
        return {"received": received, "monitor_target": self.teacher_monitor(l_bar, received, self.head(l_bar))}

    def losses(self, batch: DistillData, out: StudentOutput) -> dict[str, torch.Tensor]:
        """``monitor`` and (with synthetic attacks) ``monitor_synthetic``, unweighted."""
        latent = out.mu.detach()  # the monitor losses train the monitor only
        pred, anchor = self.monitor.forward_parts(latent, batch["received"], self.head(latent))
        terms = {"monitor": monitor_loss(pred, batch["monitor_target"], self.cfg.monitor_loss)}
        if anchor is not None:  # the anchor learns the student's own clean action (what its latent implies)
            terms["monitor_anchor"] = monitor_loss(anchor, batch["clean_action"], self.cfg.monitor_loss)
        if self.synthetic is not None:
            terms["monitor_synthetic"] = self._synthetic_loss(batch, latent)
        return terms

    def _synthetic_loss(self, batch: DistillData, latent: torch.Tensor) -> torch.Tensor:
        """The student monitor against the teacher monitor on the student's action plus a synthetic bias; the
        teacher latent is re-encoded from the stored o_t with the synthetic x_t."""
        assert self.synthetic is not None
        model = self.teacher.model
        priv_raw, bias = self.synthetic.sample(latent.shape[0])
        received = batch["clean_action"] + bias
        with torch.no_grad():
            l_bar = model.actor_features(batch["teacher_obs"], model.priv_normalizer(priv_raw))
            target = self.teacher_monitor(l_bar, received, self.head(l_bar))
        return monitor_loss(self.monitor(latent, received, self.head(latent)), target, self.cfg.monitor_loss)

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The synthetic attacks' generator state (``synthetic/rng``)."""
        return {"synthetic/rng": self.synthetic.generator.get_state()} if self.synthetic is not None else {}

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor], source: str) -> None:
        """Restore the synthetic attacks' generator."""
        if self.synthetic is None:
            return
        if "synthetic/rng" not in tensors:
            raise ConfigError(f"{source}: missing key 'synthetic/rng' (saved without synthetic attacks?)")
        self.synthetic.generator.set_state(tensors["synthetic/rng"])
