"""gymnasium adapters over the batched env: a single-drone ``gym.Env`` and a ``VectorEnv``.

``asgard/Waypoint-v0`` is the single env; pass ``attack=`` (a preset name such as ``"pitch"`` or
``"attack-mix"``) and ``p_attack=`` for its attacked variants, or any :class:`EnvConfig` field by name.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from asgard.attacks import MIXES, AttackSamplerConfig, get_mix, get_preset
from asgard.envs.batched import WaypointEnv
from asgard.envs.config import EnvConfig
from asgard.errors import check_known_keys
from asgard.tasks.waypoint import OBS_DIM

OBS_SPACE = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
ACT_SPACE = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)


def env_config(num_envs: int = 1, attack: str | None = None, p_attack: float = 1.0, **fields: Any) -> EnvConfig:
    """An :class:`EnvConfig` from keyword arguments; ``attack`` names a preset or a training mix."""
    check_known_keys(EnvConfig, {"num_envs": num_envs, **fields})
    cfg = EnvConfig(num_envs=num_envs, **fields)
    if attack is not None:
        cfg = replace(cfg, attack=AttackSamplerConfig(p_attack=p_attack, presets=preset_names(attack)))
    return cfg


def preset_names(attack: str) -> tuple[str, ...]:
    """The presets of a training mix (``"attack-mix"``, ``"pitch-only"`` ...) or of one preset name."""
    if attack in MIXES:
        return get_mix(attack)
    return (get_preset(attack).name,)


def _unbatch(info: dict[str, Any], i: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _unbatch(v, i)
        elif isinstance(v, np.ndarray) and v.ndim >= 1:
            out[k] = v[i]
        else:
            out[k] = v
    return out


class WaypointGymEnv(gym.Env):
    """One drone on a waypoint mission, as a standard gymnasium env."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        cfg = config if config is not None else env_config(**kwargs)
        self.env = WaypointEnv(replace(cfg, num_envs=1))
        self.observation_space = OBS_SPACE
        self.action_space = ACT_SPACE

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and self.env.state is None:
            seed = int(self.np_random.integers(2**31))
        obs, info = self.env.reset(seed=seed)
        return obs[0], _unbatch(info, 0)

    def step(self, action: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float64)[None])
        if terminated[0] or truncated[0]:
            obs = info["final_obs"]
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), _unbatch(info, 0)


class WaypointVectorEnv(VectorEnv):
    """N drones as a gymnasium ``VectorEnv`` (same-step autoreset, ``final_obs``/``final_info`` in info)."""

    def __init__(self, config: EnvConfig | None = None, **kwargs: Any) -> None:
        self.env = WaypointEnv(config if config is not None else env_config(**kwargs))
        self.num_envs = self.env.num_envs
        self.single_observation_space = OBS_SPACE
        self.single_action_space = ACT_SPACE
        self.observation_space = batch_space(OBS_SPACE, self.num_envs)
        self.action_space = batch_space(ACT_SPACE, self.num_envs)
        self.metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, list):
            seed = seed[0]
        obs, info = self.env.reset(seed=seed)
        return obs, info

    def step(self, actions: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(actions, dtype=np.float64))
        if "final_obs" in info:
            done = terminated | truncated
            info["_final_obs"] = done
            info["_final_info"] = done
            info["final_info"] = info["episode"]
        return obs, reward, terminated, truncated, info
