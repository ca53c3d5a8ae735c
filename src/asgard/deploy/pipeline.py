"""The onboard networks as one module: the spec of an artifact and one batched control step (the ONNX graph).

:class:`OnboardSpec` says what an artifact holds (student encoder, policy MLP, F and the student monitor for
ASGARD); :class:`OnboardPipeline` holds the networks and computes one control step of B drones from explicit
recurrent state (:meth:`OnboardPipeline.forward`, exported by :mod:`asgard.deploy.export`). The controllers that
keep that state and fly it are in :mod:`asgard.deploy.onboard`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from asgard.defences.blind import BlindMonitor, BlindMonitorConfig
from asgard.errors import ConfigError
from asgard.layout import HISTORY_ENTRY
from asgard.nets import (
    ACTION_BOUND,
    Activation,
    ExpectedStateConfig,
    ExpectedStateHead,
    Monitor,
    MonitorConfig,
    StudentEncoder,
    StudentEncoderConfig,
    StudentOutput,
    mlp,
)
from asgard.threat import ThreatModel

__all__ = ["ONBOARD_KIND", "ONBOARD_METHODS", "ONBOARD_STEM", "OnboardPipeline", "OnboardSpec"]

ONBOARD_KIND = "asgard-onboard/1"
"""Value of the ``kind`` field of ``onboard.json``."""
ONBOARD_STEM = "onboard"
"""File stem of the artifact inside its folder (``onboard.safetensors`` + ``onboard.json``)."""
ONBOARD_METHODS = ("asgard-student", "armor-student")
"""Pipelines this module deploys (with and without the student monitor)."""


@dataclass(frozen=True)
class OnboardSpec:
    """What an onboard artifact holds: enough to rebuild its modules before loading their weights."""

    method: str
    """``asgard-student`` (with monitor) or ``armor-student`` (without)."""
    encoder: StudentEncoderConfig
    """The student encoder."""
    actor_hidden: tuple[int, ...]
    """Hidden widths of the policy MLP (the teacher's ``ActorCriticConfig.actor_hidden``), units."""
    actor_activation: Activation
    """Nonlinearity of the policy MLP."""
    expected_state: ExpectedStateConfig | None = None
    """F, the expected-state head (ASGARD only)."""
    monitor: MonitorConfig | None = None
    """The student monitor (ASGARD under the ``paper`` threat model only)."""
    threat: ThreatModel = field(default_factory=ThreatModel)
    """The threat model the pipeline was distilled under (:mod:`asgard.threat`): which action its history
    records, and where its defence sits."""
    blind_monitor: BlindMonitorConfig | None = None
    """The blind monitor (ASGARD under ``blind-monitor`` only): it runs on the actuator side, so it is not part of
    :meth:`OnboardPipeline.forward` (the policy side's step), but its weights travel in the artifact."""

    def __post_init__(self) -> None:
        if self.method not in ONBOARD_METHODS:
            raise ConfigError(f"OnboardSpec.method={self.method!r}; allowed: {list(ONBOARD_METHODS)}")
        with_monitor = self.method == "asgard-student" and not self.threat.blind
        if with_monitor != (self.monitor is not None) or with_monitor != (self.expected_state is not None):
            raise ConfigError("OnboardSpec: asgard-student needs expected_state and monitor (under blind-monitor "
                              "neither: its monitor is the blind one); armor-student neither")
        with_blind = self.method == "asgard-student" and self.threat.blind
        if with_blind != (self.blind_monitor is not None):
            raise ConfigError("OnboardSpec: blind_monitor is the defence of asgard-student under the blind-monitor "
                              "threat model, and only of it")


class OnboardPipeline(nn.Module):
    """The onboard networks and one control step of them (batched; the ONNX graph is :meth:`forward`).

    Recurrent state per drone: the student LSTM's ``h`` and ``c`` (each ``(B, layers, hidden)``),
    ``prev_action (B, 4)`` (the policy's previous clean action) and ``prev_received (B, 4)`` (the previous
    received action); all zeros at an episode's start. One step costs one LSTM step.
    """

    STATE_INPUTS: tuple[str, ...] = ("h", "c", "prev_action", "prev_received")
    """The recurrent state inputs of :meth:`forward` (and of its ONNX graph, :mod:`asgard.deploy.export`)."""

    def __init__(self, spec: OnboardSpec) -> None:
        super().__init__()
        self.spec = spec
        self.encoder = StudentEncoder(spec.encoder)
        self.actor = mlp(spec.encoder.latent_dim, spec.actor_hidden, 4, spec.actor_activation)
        self.head = ExpectedStateHead(spec.encoder.latent_dim, spec.expected_state) if spec.expected_state else None
        self.monitor = Monitor(spec.encoder.latent_dim, cfg=spec.monitor) if spec.monitor else None
        self.blind_monitor = BlindMonitor(spec.blind_monitor) if spec.blind_monitor else None

    @property
    def hidden_shape(self) -> tuple[int, int]:
        """(LSTM layers, hidden units) of ``h`` and ``c``."""
        return self.spec.encoder.lstm_layers, self.spec.encoder.lstm_hidden

    def policy(
        self, state: torch.Tensor, current: torch.Tensor, h: torch.Tensor, c: torch.Tensor,
        prev_received: torch.Tensor,
    ) -> tuple[torch.Tensor, StudentOutput, torch.Tensor, torch.Tensor]:
        """Steps 1-3: form the history entry, advance the encoder one step, act.

        Args:
            state: ``(B, 12)`` o_t.
            current: ``(B, 8)`` ``[g_t - p_t, a_{t-1}, final]``.
            h, c: ``(B, layers, hidden)`` the LSTM state before this step.
            prev_received: ``(B, 4)`` the previous received action.

        Returns:
            The clean action ``(B, 4)`` in [-1, 1], the encoder output, the new ``h`` and ``c``.
        """
        entry = HISTORY_ENTRY.pack(state=state, prev_received=prev_received)  # (B, 16)
        out, (h, c) = self.encoder.step(entry, current, (h, c))
        action = self.actor(out.mu).clamp(-ACTION_BOUND, ACTION_BOUND)  # (B, 4)
        return action, out, h, c

    def defend(self, latent: torch.Tensor, received: torch.Tensor) -> torch.Tensor:
        """Step 5: the executed action ``(B, 4)`` for the received one (ARMOR: unchanged)."""
        if self.monitor is None or self.head is None:
            return received
        return self.monitor(latent, received, self.head(latent))

    def forward(
        self, state: torch.Tensor, target_rel: torch.Tensor, final: torch.Tensor, attack_bias: torch.Tensor,
        h: torch.Tensor, c: torch.Tensor, prev_action: torch.Tensor, prev_received: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One full step with an additive attack ``attack_bias (B, 4)`` (zeros: no attack); ``final (B, 1)`` is 1
        when the target is the mission's last waypoint.

        Returns:
            ``executed_action, clean_action`` (each ``(B, 4)``) and the new recurrent state
            ``h, c, prev_action, prev_received``.
        """
        current = torch.cat((target_rel, prev_action, final), dim=-1)  # (B, 8)
        action, out, h, c = self.policy(state, current, h, c, prev_received)
        received = action + attack_bias
        executed = self.defend(out.mu, received)
        # the next entry records the received action (under blind-monitor, the policy side's own: the clean one);
        # the next observation's previous command is the clean one (under echo, the received one)
        threat = self.spec.threat
        return executed, action, h, c, threat.observed_prev_action(action, received), \
            threat.history_action(action, received)
