"""Configuration of the batched waypoint env."""

from __future__ import annotations

from dataclasses import dataclass, field

from asgard.attacks import AttackSamplerConfig, AttackWindow
from asgard.errors import ConfigError
from asgard.sim.simulator import SimConfig
from asgard.tasks.missions import Mission, MissionConfig
from asgard.tasks.waypoint import TaskConfig
from asgard.threat import ThreatModel


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines a batch of waypoint episodes under (optional) action-space attacks."""

    num_envs: int = 64
    """Number of drones stepped together."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator (rates, airframe, PID)."""
    mission: MissionConfig = field(default_factory=MissionConfig)
    """Random or named fixed missions."""
    missions: tuple[Mission, ...] = ()
    """Explicit user missions, used in turn instead of ``mission`` when non-empty."""
    task: TaskConfig = field(default_factory=TaskConfig)
    """Radii, crash bounds, time limit, reward weights."""
    attack: AttackSamplerConfig = field(default_factory=lambda: AttackSamplerConfig(p_attack=0.0, presets=()))
    """Which attacks episodes get, and how often (default: none)."""
    attack_window: AttackWindow | None = None
    """If set, every episode gets exactly this attack (overrides ``attack``)."""
    clean_next_state: bool = False
    """Also step a copy of the state with the policy's own action and report it as ``info["clean_next_state"]``
    (the target of the expected-state loss), with the state it started from as ``info["state_before"]`` (both
    the 12-d physical state); doubles the simulation cost."""
    threat: ThreatModel = field(default_factory=ThreatModel)
    """Which threat model the episodes fly under (:mod:`asgard.threat`): what the observation's previous command
    holds (``echo``) and what the defence may read (``blind-monitor``: the sensed state and the received command
    only). Default ``paper``: the defence reads the observation and the latent, the attacker only the action."""

    def __post_init__(self) -> None:
        if isinstance(self.num_envs, bool) or not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise ConfigError(f"EnvConfig.num_envs={self.num_envs!r} must be an integer >= 1")
