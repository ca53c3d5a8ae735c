"""The waypoint-following task over a batched simulator state: observation, named reward terms, episode ends.

Observation (20 values, float32, world frame, SI units, unscaled; the learners normalise it; with
``TaskConfig.observe_xy=False``, the default, x and y are 0):
``[x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz, gx - x, gy - y, gz - z, a_prev(4), final]`` = the paper's
12-d physical state o_t, the current target g_t relative to the drone, the policy's previous action (the reward
penalises action changes, so the previous action belongs to the Markov state; under the ``echo`` threat model
the attacker rewrites it and it holds the received action, :mod:`asgard.threat`), and 1 if g_t is the mission's
last waypoint, else 0 (the last one must be reached within the tighter success radius, so the policy has to
know which one it is flying to).

Reward (the paper's Design-section equation, each term named, weighted and logged):
``goal = R_goal exp(-lambda |p - g|)``, ``position_change = -alpha |p_t - p_{t-1}|``, ``tilt = -beta tilt``,
``action_change = -gamma |a_t - a_{t-1}|^2``, ``terminal = w * remaining steps`` on completing the mission,
and two of ours (see docs/paper-mapping.md): ``waypoint`` (a bonus per intermediate waypoint reached) and
``progress`` (potential-based shaping on the distance to go along the path), and an optional ``crash``
penalty (0 by default, as in the paper; the training presets set it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from enum import IntEnum

import numpy as np

from asgard.errors import ConfigError, check_positive
from asgard.layout import OBS, STATE
from asgard.sim.state import SimState
from asgard.tasks.missions import MissionBatch
from asgard.utils.config import ABSENT

OBS_DIM = OBS.dim
"""Size of the policy observation (20; layout :data:`asgard.layout.OBS`)."""
OBS_FIELDS: tuple[str, ...] = OBS.names
"""Names of the observation entries, in order."""


class CrashKind(IntEnum):
    """Why an episode crashed (0: it did not)."""

    NONE = 0
    GROUND = 1
    OUT_OF_VOLUME = 2
    OVER_TILT = 3
    NUMERICAL = 4


CRASH_KINDS: tuple[str, ...] = tuple(k.name.lower() for k in CrashKind)
"""Crash kind names indexed by code: none, ground, out_of_volume, over_tilt, numerical."""


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms."""

    goal: float = 1.0
    """R_goal: per-step reward at zero distance to the target, reward units."""
    goal_sharpness: float = 0.5
    """lambda: decay of the goal term with distance, 1/m."""
    position_change: float = 0.01
    """alpha: penalty per metre moved in one control step, reward units/m."""
    tilt: float = 0.01
    """beta: penalty per radian of tilt (angle between body z and world z), reward units/rad."""
    action_change: float = 0.001
    """gamma: penalty on the squared change of the policy action between steps, reward units."""
    progress: float = 100.0
    """Potential-based shaping: weight times the decrease of the distance to go along the path (to the current
    waypoint, then along the remaining legs) in this step, reward units/m (ours: it telescopes, so it leaves the
    optimal policy unchanged, but gives an immediate signal for moving on instead of hovering near a waypoint;
    at full speed it pays 100 * 0.0083 = 0.83 per step, more than the goal term loses when the target switches)."""
    waypoint: float = 100.0
    """Bonus for reaching each intermediate waypoint, reward units (ours: without it, reaching a waypoint
    lowers the goal term, since the next target is far, and PPO learns to hover short of waypoints)."""
    terminal: float = 1.0
    """Bonus per remaining step of the time limit when the mission is completed, reward units/step."""
    crash: float = 0.0
    """Penalty when the episode ends in a crash, reward units (ours; 0 is the paper's reward; training, i.e.
    ``TrainConfig``'s default env, uses ``TRAIN_CRASH_PENALTY``). Without it, a drone that an attack pushes away
    from its path earns negative progress every step, and with gamma = 0.99 ending the episode on the ground is
    worth more than flying on: measured, an ASGARD teacher learned to descend into the ground under the roll
    attack."""

    def __post_init__(self) -> None:
        for f in fields(self):
            check_positive(f"RewardWeights.{f.name}", getattr(self, f.name), allow_zero=True)


XY_COLUMNS: slice = slice(STATE["pos"].start, STATE["pos"].start + 2)
"""The columns of x and y, m, in the observation and in o_t alike (the observation starts with o_t, o_t with the
position): what ``TaskConfig.observe_xy=False`` hides."""

REWARD_TERMS: tuple[str, ...] = (
    "goal", "position_change", "tilt", "action_change", "progress", "waypoint", "terminal", "crash",
)
"""Names of the reward terms (their sum is the reward)."""


@dataclass(frozen=True)
class TaskConfig:
    """Task settings: success and waypoint radii, crash bounds, time limit, reward weights."""

    success_radius_m: float = 0.5
    """The mission succeeds when the drone is this close to the final waypoint, m (the paper uses 5 m)."""
    waypoint_radius_m: float = 1.0
    """An intermediate waypoint counts as reached within this distance, m."""
    max_tilt_deg: float = 60.0
    """A tilt beyond this is a crash (over-tilt), deg."""
    time_limit_factor: float = 2.0
    """Time limit = factor * nominal flight time + margin."""
    time_limit_margin_s: float = 30.0
    """Extra time added to the time limit, s."""
    reward: RewardWeights = field(default_factory=RewardWeights)
    """Reward weights."""
    observe_xy: bool = field(default=False, metadata={ABSENT: True})
    """Whether the observation shows the drone's absolute horizontal position x, y, m (the paper's o_t holds the
    position; it does not say in which frame). False (the default): those two values are 0, so a controller sees
    the target only relative to itself (g - p, in the observation already) and its altitude z. The task is
    invariant to a horizontal shift of the mission (dynamics, reward, success and crash tests, the volume with the
    mission), so nothing is lost, and nothing far from the start (where long missions end) is left for a network
    to fit (docs/paper-mapping.md, "Observation frame"). True: the absolute x, y shown, as every run made before
    the default changed (a saved config without the field rebuilds to True)."""

    def __post_init__(self) -> None:
        if not isinstance(self.observe_xy, bool):
            raise ConfigError(f"TaskConfig.observe_xy={self.observe_xy!r} must be True or False")
        check_positive("TaskConfig.success_radius_m", self.success_radius_m)
        check_positive("TaskConfig.waypoint_radius_m", self.waypoint_radius_m)
        check_positive("TaskConfig.time_limit_margin_s", self.time_limit_margin_s, allow_zero=True)
        if not 0 < self.max_tilt_deg < 180:
            raise ConfigError(f"TaskConfig.max_tilt_deg={self.max_tilt_deg} must lie in (0, 180) deg")
        if not (np.isfinite(self.time_limit_factor) and self.time_limit_factor >= 1.0):
            raise ConfigError(f"TaskConfig.time_limit_factor={self.time_limit_factor} must be a finite number >= 1")


@dataclass
class StepOutcome:
    """What the task says about one control step of every env."""

    reward: np.ndarray
    """(N,) float32 total reward."""
    terms: dict[str, np.ndarray]
    """Per-term rewards, each (N,)."""
    terminated: np.ndarray
    """(N,) bool: success or crash."""
    truncated: np.ndarray
    """(N,) bool: time limit reached (and not terminated)."""
    success: np.ndarray
    """(N,) bool: the final waypoint was reached this step."""
    crash: np.ndarray
    """(N,) int CrashKind code."""
    tracking_error: np.ndarray
    """(N,) distance to the current target before this step's waypoint switch, m."""


class WaypointTask:
    """Per-env mission progress and episode bookkeeping for N envs."""

    def __init__(self, config: TaskConfig, num_envs: int, ctrl_hz: int) -> None:
        self.config = config
        self.n = num_envs
        self.ctrl_hz = ctrl_hz
        self.missions: MissionBatch | None = None
        self.target_idx = np.zeros(num_envs, dtype=np.int64)
        self.step_count = np.zeros(num_envs, dtype=np.int64)
        self.time_limit = np.ones(num_envs, dtype=np.int64)
        self.prev_pos = np.zeros((num_envs, 3))
        self.prev_action = np.zeros((num_envs, 4))  # the policy's previous clean action (the reward's a_{t-1})
        self.prev_observed = np.zeros((num_envs, 4))  # the previous command the observation shows (echo: received)
        self.remaining = np.zeros((num_envs, 1))  # (N, W) path length after each waypoint, m
        self.prev_togo = np.zeros(num_envs)  # distance to go along the path at the previous step, m
        self.cos_max_tilt = np.cos(np.deg2rad(config.max_tilt_deg))

    def reset(self, mask: np.ndarray, missions: MissionBatch, state: SimState) -> None:
        """Start new episodes for the envs in ``mask``; ``missions`` holds all N missions (already updated)."""
        self.missions = missions
        self.target_idx[mask] = 0
        self.step_count[mask] = 0
        limit_s = self.config.time_limit_factor * missions.nominal_s[mask] + self.config.time_limit_margin_s
        self.time_limit[mask] = np.ceil(limit_s * self.ctrl_hz).astype(np.int64)
        self.prev_pos[mask] = state.pos[mask]
        self.prev_action[mask] = 0.0
        self.prev_observed[mask] = 0.0
        legs = np.linalg.norm(np.diff(missions.waypoints, axis=1), axis=2)  # (N, W - 1); padding adds 0
        remaining = np.concatenate([np.cumsum(legs[:, ::-1], axis=1)[:, ::-1], np.zeros((self.n, 1))], axis=1)
        if self.remaining.shape != remaining.shape:
            self.remaining = np.zeros_like(remaining)
        self.remaining[mask] = remaining[mask]
        self.prev_togo[mask] = self.distance_to_go(state.pos)[mask]

    def distance_to_go(self, pos: np.ndarray) -> np.ndarray:
        """(N,) distance to the current waypoint plus the length of the legs after it, m."""
        near = np.linalg.norm(self.target() - pos, axis=1)
        return near + self.remaining[np.arange(self.n), self.target_idx]

    def target(self) -> np.ndarray:
        """(N, 3) current target waypoint g_t, m."""
        assert self.missions is not None
        return self.missions.waypoints[np.arange(self.n), self.target_idx]

    def observe(self, state: SimState) -> np.ndarray:
        """(N, 20) float32 policy observation (see module docstring)."""
        assert self.missions is not None
        kinematics = state.kinematics()
        if not self.config.observe_xy:
            kinematics[:, XY_COLUMNS] = 0.0
        return OBS.pack(state=kinematics, target_rel=self.target() - state.pos, prev_action=self.prev_observed,
                        final=self.target_idx >= self.missions.count - 1)

    def evaluate(self, state: SimState, clean: np.ndarray, fault: np.ndarray,
                 observed: np.ndarray | None = None) -> StepOutcome:
        """Score the step that led to ``state``, advance waypoints, decide episode ends.

        Args:
            state: state after the control step.
            clean: (N, 4) the policy's clean action this step (before the attack point); the reward's
                action-change term compares it with the previous clean action.
            fault: (N,) bool numerical fault reported by the simulator.
            observed: (N, 4) the previous command the next observation shows (:meth:`asgard.threat.ThreatModel.
                observed_prev_action`: the received action under echo); None: ``clean``.
        """
        assert self.missions is not None
        cfg, w, m = self.config, self.config.reward, self.missions
        self.step_count += 1
        pos = state.pos
        dist = np.linalg.norm(self.target() - pos, axis=1)
        tilt = np.arccos(np.clip(state.rot()[:, 2, 2], -1.0, 1.0))
        last = self.target_idx >= m.count - 1
        reached = dist <= np.where(last, cfg.success_radius_m, cfg.waypoint_radius_m)
        success = reached & last & ~fault
        advanced = reached & ~last & ~fault
        self.target_idx += advanced
        crash = np.zeros(self.n, dtype=np.int64)
        outside = np.any((pos < m.volume_low) | (pos > m.volume_high), axis=1)
        crash[np.cos(tilt) < self.cos_max_tilt] = CrashKind.OVER_TILT
        crash[outside] = CrashKind.OUT_OF_VOLUME
        crash[state.contact] = CrashKind.GROUND
        crash[fault] = CrashKind.NUMERICAL
        success &= crash == CrashKind.NONE
        remaining = np.maximum(self.time_limit - self.step_count, 0)
        togo = self.distance_to_go(pos)
        progress = np.where(fault, 0.0, self.prev_togo - togo)
        self.prev_togo = np.where(fault, self.prev_togo, togo)
        terms = {
            "goal": w.goal * np.exp(-w.goal_sharpness * dist),
            "position_change": -w.position_change * np.linalg.norm(pos - self.prev_pos, axis=1),
            "tilt": -w.tilt * tilt,
            "action_change": -w.action_change * np.sum((clean - self.prev_action) ** 2, axis=1),
            "progress": w.progress * progress,
            "waypoint": w.waypoint * advanced,
            "terminal": w.terminal * remaining * success,
            "crash": -w.crash * (crash != CrashKind.NONE),
        }
        for name in ("goal", "position_change", "tilt", "action_change"):  # a faulty drone scores 0
            terms[name] = np.where(fault, 0.0, terms[name])
        reward = np.sum(list(terms.values()), axis=0).astype(np.float32)
        terminated = success | (crash != CrashKind.NONE)
        truncated = (self.step_count >= self.time_limit) & ~terminated
        self.prev_pos[:] = pos
        self.prev_action[:] = np.where(np.isfinite(clean), clean, 0.0)
        shown = clean if observed is None else observed
        self.prev_observed[:] = np.where(np.isfinite(shown), shown, 0.0)
        return StepOutcome(reward, terms, terminated, truncated, success, crash, dist)
