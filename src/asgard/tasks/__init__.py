"""Waypoint missions and the waypoint-following task (observation, named reward terms, episode ends)."""

from asgard.tasks.missions import FIXED_MISSIONS, Mission, MissionBatch, MissionConfig, MissionGenerator
from asgard.tasks.waypoint import CRASH_KINDS, CrashKind, RewardWeights, TaskConfig, WaypointTask

__all__ = [
    "CRASH_KINDS",
    "FIXED_MISSIONS",
    "CrashKind",
    "Mission",
    "MissionBatch",
    "MissionConfig",
    "MissionGenerator",
    "RewardWeights",
    "TaskConfig",
    "WaypointTask",
]
