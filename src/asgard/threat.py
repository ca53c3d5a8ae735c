"""Threat models: which of the pipeline's own signals an attacker on the action channel can and cannot touch.

The attacker always writes the action between the policy and the defence (``received = attack(clean)``,
:mod:`asgard.defences.protocol`). What else it reaches, and what the defence may read, is the threat model
(docs/threat-models.md states it signal by signal):

* ``paper`` (the paper's setting, the default): the defence sits in the pipeline beside the policy. It reads the
  observation the policy acted on (with the policy's previous command ``a_{t-1}``) and the policy's latent l_t;
  the pipeline's memory (``a_{t-1}`` in the observation, the latent, the student's history) is out of the
  attacker's reach. The student's history records the action the monitor received (the monitor is part of
  the pipeline, so the pipeline knows it).
* ``blind-monitor``: the defence sits on the actuator side of the link, physically apart from the policy, and
  reads only the received command and the sensed state o_t (its own memory of them is its own): no latent, no
  policy output (not ``a_{t-1}``), no target. The policy side never sees the received command, so its memory
  holds its own commands: the student's history records the clean action.

``echo`` is an attacker capability that combines with either: the attacker also rewrites what the pipeline
stores as its previous command, so the ``a_{t-1}`` in the observation and the student's history entry hold the
received action. Under ``paper`` the history held it already; the observation's ``a_{t-1}`` is what changes.

The env applies the model (:class:`asgard.envs.WaypointEnv`: the observation's ``a_{t-1}`` and the defence's
context); the student's memory records :meth:`ThreatModel.history_action` (distillation and the onboard
controller).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asgard.defences.protocol import DefenceContext
from asgard.errors import ConfigError
from asgard.layout import OBS

__all__ = ["THREAT_MODELS", "ThreatModel", "blind_context"]

THREAT_MODELS: tuple[str, ...] = ("paper", "blind-monitor")
"""Names of the threat models (see the module docstring)."""


@dataclass(frozen=True)
class ThreatModel:
    """Where the defence sits and what the attacker reaches (module docstring; docs/threat-models.md)."""

    name: str = "paper"
    """``paper`` (the defence reads the observation and the latent; today's setting) or ``blind-monitor`` (the
    defence reads only the received command and the sensed state)."""
    echo: bool = False
    """The attacker also rewrites the pipeline's stored previous command: the observation's ``a_{t-1}`` and the
    student's history entry hold the received action instead of the clean one."""

    def __post_init__(self) -> None:
        if self.name not in THREAT_MODELS:
            raise ConfigError(f"ThreatModel.name={self.name!r} is unknown; allowed: {list(THREAT_MODELS)}")
        if not isinstance(self.echo, bool):
            raise ConfigError(f"ThreatModel.echo={self.echo!r} must be True or False")

    @property
    def blind(self) -> bool:
        """Whether the defence is blind (``blind-monitor``)."""
        return self.name == "blind-monitor"

    @property
    def label(self) -> str:
        """``paper``, ``paper+echo``, ``blind-monitor`` or ``blind-monitor+echo``."""
        return f"{self.name}+echo" if self.echo else self.name

    @classmethod
    def from_label(cls, label: str) -> ThreatModel:
        """The threat model of a :attr:`label` (``paper``, ``paper+echo``, ``blind-monitor``, ``blind-monitor+echo``).

        Raises:
            ConfigError: another label (the message lists the allowed ones).
        """
        allowed = [f"{name}{tag}" for name in THREAT_MODELS for tag in ("", "+echo")]
        if not isinstance(label, str) or label not in allowed:
            raise ConfigError(f"threat model {label!r} is unknown; allowed: {allowed}")
        name, _, echo = label.partition("+")
        return cls(name=name, echo=bool(echo))

    def observed_prev_action(self, clean: np.ndarray, received: np.ndarray) -> np.ndarray:
        """The previous command ``(N, 4)`` the next observation shows: ``received`` under echo, else ``clean``."""
        return received if self.echo else clean

    def history_action(self, clean: np.ndarray, received: np.ndarray) -> np.ndarray:
        """The action ``(N, 4)`` the student's next history entry holds: ``received`` under ``paper`` (the monitor
        received it inside the pipeline) and under echo; ``clean`` under ``blind-monitor`` without echo (the
        policy side never sees the received command)."""
        return clean if self.blind and not self.echo else received

    def defence_context(self, context: DefenceContext | None) -> DefenceContext | None:
        """What the defence may read: the context unchanged under ``paper``; :func:`blind_context` of it under
        ``blind-monitor``."""
        if context is None or not self.blind:
            return context
        return blind_context(context)


def blind_context(context: DefenceContext) -> DefenceContext:
    """The context a blind monitor gets: the sensed state o_t only. The observation's other columns (target, the
    policy's previous command ``a_{t-1}``, the final flag) are NaN, so a defence that reads them fails loudly
    (its output is NaN), and there is no latent (a defence that needs one raises)."""
    obs = np.array(context.obs, dtype=np.float32, copy=True)
    if obs.ndim != 2 or obs.shape[1] != OBS.dim:
        raise ConfigError(f"blind_context: obs has shape {obs.shape}; expected (N, {OBS.dim}) (asgard.layout.OBS)")
    obs[:, OBS["state"].stop:] = np.nan
    return DefenceContext(obs=obs)
