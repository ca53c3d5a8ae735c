"""SB3 parity (dev only): Stable-Baselines3 PPO on the same attack-free task with matched hyperparameters.

SB3 drives our batched env through an SB3 ``VecEnv`` adapter (``terminal_observation`` and
``TimeLimit.truncated`` give it the same truncation bootstrap), with ``VecNormalize`` for the observation and
reward normalisation our PPO does itself, the same network (64-64 tanh, orthogonal init), initial log-std and
gain-channel prior. It writes ``metrics.csv`` in our runner's format so the same curve code reads both, then
compares the plateaus (mean return over the last 10 % of training) with our runs.

    python benchmarks/sb3_parity.py --timesteps 5000000 --seeds 0 --ours runs/baseline-rl_nominal_seed0 ...

Last line: {"sb3_plateau_return": ..., "asgard_plateau_return": ..., "asgard_over_sb3": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecNormalize  # noqa: E402

from asgard.envs import EnvConfig, WaypointEnv  # noqa: E402
from asgard.envs.gym_env import ACT_SPACE, OBS_SPACE  # noqa: E402
from asgard.methods import baseline_rl  # noqa: E402
from asgard.report.curves import load_curve, plateau  # noqa: E402


class BatchedVecEnv(VecEnv):
    """Our batched env as an SB3 VecEnv; keeps the raw episode returns for the curve."""

    def __init__(self, config: EnvConfig, seed: int) -> None:
        self.env = WaypointEnv(config)
        super().__init__(config.num_envs, OBS_SPACE, ACT_SPACE)
        self._seed = seed
        self._actions = np.zeros((config.num_envs, 4))
        self.finished: list[tuple[float, float]] = []

    def reset(self) -> np.ndarray:
        obs, _ = self.env.reset(seed=self._seed)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.clip(actions, -1.0, 1.0)

    def step_wait(self):
        obs, reward, term, trunc, info = self.env.step(self._actions)
        done = term | trunc
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": bool(trunc[i])}
            self.finished.append((float(info["episode"]["return"][i]), float(info["episode"]["length"][i])))
        return obs, reward, done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name)] * self.num_envs

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


class CurveLog(BaseCallback):
    """Writes one metrics.csv row per rollout: timesteps and the mean return of the episodes that ended."""

    def __init__(self, venv: BatchedVecEnv, path: Path) -> None:
        super().__init__()
        self.venv, self.path = venv, path
        self.rows: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        eps = self.venv.finished
        self.venv.finished = []
        self.rows.append({
            "timesteps": self.num_timesteps,
            "train/episode_return": np.mean([r for r, _ in eps]) if eps else float("nan"),
            "train/episode_length": np.mean([n for _, n in eps]) if eps else float("nan"),
        })
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(self.rows[0]))
            w.writeheader()
            w.writerows(self.rows)


def run_sb3(seed: int, timesteps: int, out: Path) -> Path:
    """Train SB3 PPO with the Baseline-RL preset's hyperparameters; return its run folder."""
    torch.set_num_threads(1)
    cfg = baseline_rl("nominal", seed=seed).resolved()
    p, m = cfg.ppo, cfg.model
    run_dir = out / f"sb3_nominal_seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    raw = BatchedVecEnv(cfg.env, seed)
    venv = VecNormalize(raw, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=p.gamma)
    model = PPO(
        "MlpPolicy", venv, learning_rate=p.lr, n_steps=p.n_steps,
        batch_size=p.n_steps * cfg.env.num_envs // p.num_minibatches, n_epochs=p.n_epochs, gamma=p.gamma,
        gae_lambda=p.gae_lambda, clip_range=p.clip, ent_coef=p.entropy_coef, vf_coef=p.value_coef,
        max_grad_norm=p.max_grad_norm, seed=seed, device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": list(m.actor_hidden), "vf": list(m.critic_hidden)},
                       "activation_fn": torch.nn.Tanh, "log_std_init": m.init_log_std, "ortho_init": True},
    )
    with torch.no_grad():
        model.policy.action_net.bias.copy_(torch.tensor(m.init_action_mean, dtype=torch.float32))
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=CurveLog(raw, run_dir / "metrics.csv"))
    (run_dir / "wall_s.txt").write_text(f"{time.perf_counter() - t0:.1f}\n")
    return run_dir


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=5_000_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", type=Path, default=Path("runs"))
    parser.add_argument("--ours", type=Path, nargs="*", default=[], help="our Baseline-RL run directories")
    args = parser.parse_args()
    sb3_runs = [run_sb3(s, args.timesteps, args.out) for s in args.seeds]
    sb3_curve = load_curve("SB3 PPO", sb3_runs)
    figures = {"sb3_plateau_return": round(plateau(sb3_curve)[0], 1)}
    print(f"SB3 plateau return: {figures['sb3_plateau_return']} ({len(sb3_runs)} seeds)")
    if args.ours:
        ours = load_curve("asgard PPO", args.ours)
        figures["asgard_plateau_return"] = round(plateau(ours)[0], 1)
        figures["asgard_over_sb3"] = round(figures["asgard_plateau_return"] / figures["sb3_plateau_return"], 3)
        print(f"asgard plateau return: {figures['asgard_plateau_return']} ({len(args.ours)} seeds)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
