"""The blind monitor's part of distillation: a :class:`~asgard.algos.distill.DistillHook` (``blind-monitor``).

Under the ``blind-monitor`` threat model (:mod:`asgard.threat`) the ASGARD student's defence is the blind monitor
(:mod:`asgard.defences.blind`) instead of the student monitor: the rollouts run it after the env's attack point
(the env hands it the blind context: sensed state only, no latent). Per step it stores the window of
(sensed state, received command) pairs the monitor read; its loss, of ``DistillConfig.monitor_loss``'s kind,
regresses the monitor's output on that window to the student's clean action of the step, which is a training
target only (the monitor never reads it)::

    w_monitor || B(window_t) - a_s,t ||

on clean and attacked steps alike (pass clean commands through, restore attacked ones). The window statistics
of its input normaliser are updated from the rollouts. It trains the blind monitor only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from asgard.algos.distill import DistillConfig, DistillData
from asgard.defences.blind import BlindMonitor, BlindMonitorDefence
from asgard.errors import ConfigError
from asgard.nets.monitor import monitor_loss
from asgard.nets.student import StudentOutput

__all__ = ["BlindMonitorHook"]


class BlindMonitorHook:
    """The blind monitor in distillation (see the module docstring).

    Args:
        monitor: the blind monitor to train.
        cfg: the distillation config (``monitor_weight``, ``monitor_loss``).
    """

    def __init__(self, monitor: BlindMonitor, cfg: DistillConfig) -> None:
        self.monitor, self.cfg = monitor, cfg
        self.defence = BlindMonitorDefence(monitor)
        """The blind monitor after the env's attack point in the rollouts."""

    def fields(self) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
        """``blind_window``: the window the monitor read at the step."""
        return {"blind_window": ((self.monitor.cfg.input_dim,), torch.float32)}

    def modules(self) -> dict[str, nn.Module]:
        """The blind monitor (checkpoint prefix ``blind_monitor/``)."""
        return {"blind_monitor": self.monitor}

    def weights(self) -> dict[str, float]:
        """``blind_monitor`` weight (``DistillConfig.monitor_weight``)."""
        return {"blind_monitor": self.cfg.monitor_weight}

    def on_act(self, teacher_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """Nothing at act time."""
        return {}

    @torch.no_grad()
    def on_env_step(self, row: DistillData, info: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """The window the monitor read this step; its statistics enter the normaliser."""
        window = self.defence.last_window
        if window is None:
            raise RuntimeError("BlindMonitorHook: the env did not run the blind monitor this step (pass the "
                               "algorithm's defence to env.step)")
        self.monitor.normalizer.update(window)
        return {"blind_window": window}

    def losses(self, batch: DistillData, out: StudentOutput) -> dict[str, torch.Tensor]:
        """``blind_monitor``: the monitor's output against the clean action (unweighted)."""
        pred = self.monitor(batch["blind_window"])
        return {"blind_monitor": monitor_loss(pred, batch["clean_action"], self.cfg.monitor_loss)}

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """The rollouts' windows (``blind_monitor_state/window``), for an exact resume."""
        return {"blind_monitor_state/window": torch.from_numpy(self.defence.window.copy())}

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor], source: str) -> None:
        """Restore the rollouts' windows."""
        key = "blind_monitor_state/window"
        if key not in tensors:
            raise ConfigError(f"{source}: missing key {key!r} (saved without the blind monitor?)")
        self.defence.window = tensors[key].numpy().astype(np.float32).copy()
