"""Toy batched envs implementing :class:`asgard.envs.protocol.BatchedEnv` (and ``StatefulEnv``), for tests.

``PointMassEnv``: N point masses in ``dim`` dimensions must reach a random target. Each episode draws a
constant "wind" acceleration that the policy cannot see but the critic may (privileged info). Leaving the box
``|x| > bound`` terminates the episode with a penalty; ``max_steps`` truncates it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from asgard.defences.protocol import Defence, DefenceContext, apply_defence


class PointMassEnv:
    """Reach-the-target point masses with masked auto-reset.

    obs = [x - g, v] (2*dim), action = acceleration command in [-1, 1] (dim), privileged = wind (dim).
    reward = -|x - g|_1 per step, and ``crash_penalty`` on leaving the box.
    """

    def __init__(
        self,
        num_envs: int = 16,
        dim: int = 1,
        *,
        max_steps: int = 40,
        dt: float = 0.1,
        max_acc: float = 2.0,
        wind: float = 0.5,
        bound: float = 3.0,
        crash_penalty: float = 10.0,
        seed: int | None = None,
    ) -> None:
        self.num_envs, self.dim = num_envs, dim
        self.obs_dim, self.act_dim, self.priv_dim = 2 * dim, dim, dim
        self.max_steps, self.dt, self.max_acc = max_steps, dt, max_acc
        self.wind_scale, self.bound, self.crash_penalty = wind, bound, crash_penalty
        self.rng = np.random.default_rng(seed)
        shape = (num_envs, dim)
        self.pos = np.zeros(shape)
        self.vel = np.zeros(shape)
        self.target = np.zeros(shape)
        self.wind = np.zeros(shape)
        self.t = np.zeros(num_envs, dtype=np.int64)
        self.ep_return = np.zeros(num_envs)
        self.steps_taken = 0

    # ---- helpers ----
    def _reset_where(self, mask: np.ndarray) -> None:
        n = int(mask.sum())
        if n == 0:
            return
        d = self.dim
        self.pos[mask] = self.rng.uniform(-1.0, 1.0, (n, d))
        self.vel[mask] = 0.0
        self.target[mask] = self.rng.uniform(-1.0, 1.0, (n, d))
        self.wind[mask] = self.rng.uniform(-self.wind_scale, self.wind_scale, (n, d))
        self.t[mask] = 0
        self.ep_return[mask] = 0.0

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.pos - self.target, self.vel], axis=1).astype(np.float32)

    def _priv(self) -> np.ndarray:
        return self.wind.astype(np.float32)

    # ---- protocol ----
    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_where(np.ones(self.num_envs, dtype=bool))
        return self._obs(), {"privileged": self._priv()}

    def step(self, clean: np.ndarray, defence: Defence | None = None, context: DefenceContext | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        received = np.asarray(clean, dtype=np.float64).reshape(self.num_envs, self.dim)  # no attack point
        executed = apply_defence(defence, received, context)
        a = np.clip(executed, -1.0, 1.0)
        self.vel += self.dt * (self.max_acc * a + self.wind)
        self.pos += self.dt * self.vel
        self.t += 1
        self.steps_taken += 1
        dist = np.abs(self.pos - self.target).sum(axis=1)
        terminated = np.abs(self.pos).max(axis=1) > self.bound
        reward = -dist - self.crash_penalty * terminated
        truncated = (self.t >= self.max_steps) & ~terminated
        self.ep_return += reward
        done = terminated | truncated
        final_obs = self._obs()
        final_priv = self._priv()
        episode = {
            "return": self.ep_return.copy(),
            "length": self.t.astype(np.float64),
            "done": done.copy(),
            "crash": terminated.astype(np.float64),
        }
        self._reset_where(done)
        info = {
            "final_obs": final_obs,
            "final_privileged": final_priv,
            "privileged": self._priv(),
            "episode": episode,
            "executed_action": executed,
        }
        return self._obs(), reward.astype(np.float32), terminated, truncated, info

    # ---- StatefulEnv ----
    def state_dict(self) -> dict[str, Any]:
        return {
            "pos": self.pos.copy(),
            "vel": self.vel.copy(),
            "target": self.target.copy(),
            "wind": self.wind.copy(),
            "t": self.t.copy(),
            "ep_return": self.ep_return.copy(),
            "steps_taken": self.steps_taken,
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("pos", "vel", "target", "wind", "t", "ep_return"):
            getattr(self, name)[...] = state[name]
        self.steps_taken = int(state["steps_taken"])
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = state["rng"]


class StatelessPointMassEnv(PointMassEnv):
    """The same task without ``state_dict``/``load_state_dict`` (cannot be resumed exactly)."""

    state_dict = None  # type: ignore[assignment]
    load_state_dict = None  # type: ignore[assignment]
