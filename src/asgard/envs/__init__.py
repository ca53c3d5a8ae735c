"""Environments: the batched waypoint env and its gymnasium adapters."""

from asgard.envs.batched import WaypointEnv
from asgard.envs.config import EnvConfig


def make(num_envs: int = 64, **kwargs: object) -> WaypointEnv:
    """Build a batched :class:`WaypointEnv`; ``kwargs`` are :class:`EnvConfig` fields."""
    from asgard.errors import check_known_keys

    check_known_keys(EnvConfig, {"num_envs": num_envs, **kwargs})
    return WaypointEnv(EnvConfig(num_envs=num_envs, **kwargs))  # type: ignore[arg-type]


from asgard.envs.gym_env import WaypointGymEnv, WaypointVectorEnv, env_config  # noqa: E402


def _register() -> None:
    import gymnasium as gym

    if "asgard/Waypoint-v0" not in gym.registry:
        gym.register(id="asgard/Waypoint-v0", entry_point="asgard.envs.gym_env:WaypointGymEnv")
        gym.register_envs  # noqa: B018  (present in gymnasium >= 1.0)


_register()

__all__ = ["EnvConfig", "WaypointEnv", "WaypointGymEnv", "WaypointVectorEnv", "env_config", "make"]
