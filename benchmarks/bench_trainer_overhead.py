"""Trainer overhead: PPO rollout + update on an env whose step costs almost nothing, 64 envs, one thread.

The trainer alone should exceed 40 000 steps/s, so that with a 150 000 steps/s env the total stays above
1 / (1/40k + 1/150k) = 31.6 k steps/s (the Baseline-RL target is 25 000 with the real env, bench_train.py).
Prints the median over iterations (first excluded), then as its last line one JSON object.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from asgard.algos import PPO, PPOConfig  # noqa: E402
from asgard.nets import ActorCritic, ActorCriticConfig  # noqa: E402
from asgard.runner import OnPolicyRunner, RunConfig  # noqa: E402
from asgard.utils import seed_everything  # noqa: E402


class FastDummyEnv:
    """Quadrotor-sized (obs 18, act 4, privileged 8) env whose step costs almost nothing: it measures the
    trainer's own overhead. Observations are a fixed random pattern; episodes are truncated every 200 steps."""

    def __init__(self, num_envs: int = 64, *, obs_dim: int = 18, act_dim: int = 4, priv_dim: int = 8) -> None:
        self.num_envs, self.obs_dim, self.act_dim, self.priv_dim = num_envs, obs_dim, act_dim, priv_dim
        rng = np.random.default_rng(0)
        self._obs = rng.normal(size=(num_envs, obs_dim)).astype(np.float32)
        self._priv = rng.normal(size=(num_envs, priv_dim)).astype(np.float32)
        self._t = np.zeros(num_envs, dtype=np.int64)
        self._zeros = np.zeros(num_envs, dtype=bool)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._t[:] = 0
        return self._obs, {"privileged": self._priv}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self._t += 1
        truncated = self._t >= 200
        self._t[truncated] = 0
        reward = -np.abs(action).sum(axis=1).astype(np.float32)
        episode = {"return": np.zeros(self.num_envs), "length": np.full(self.num_envs, 200.0), "done": truncated}
        info = {"final_obs": self._obs, "final_privileged": self._priv, "privileged": self._priv, "episode": episode}
        return self._obs, reward, self._zeros, truncated, info


def main() -> None:
    torch.set_num_threads(1)
    env = FastDummyEnv(64)
    seed_everything(0)
    ac = ActorCritic(env.obs_dim, env.priv_dim, env.act_dim, ActorCriticConfig(critic_input="obs+privileged"))
    ppo = PPO(ac, PPOConfig(n_steps=128, n_epochs=5, num_minibatches=4), num_envs=64)
    rows: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        cfg = RunConfig(total_timesteps=64 * 128 * 8, num_envs=64, out_dir=tmp, progress=False, tensorboard=False,
                        checkpoint_every=0)
        OnPolicyRunner(env, ppo, cfg, callbacks=(lambda r, row: rows.append(row),)).learn()
    sps = statistics.median(r["train/steps_per_s"] for r in rows[1:])
    print(f"trainer with a free env: {sps:,.0f} steps/s (target > 40 000)")
    print(json.dumps({"trainer_free_env_steps_per_s_n64": round(sps)}))


if __name__ == "__main__":
    main()
