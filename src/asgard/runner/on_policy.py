"""The on-policy training loop shared by every method: collect, update, log, checkpoint, resume.

Run directory (``RunConfig.run_dir``)::

    config.json            resolved configs (run, algorithm, env sizes, and any the caller adds)
    git.json, git.diff     commit / dirty flag and ``git diff HEAD`` of the asgard sources (if in a repository)
    metrics.csv            one row per logged iteration
    tb/                    tensorboard events
    checkpoints/iter_NNNNNN.{safetensors,json}

Exact resume. A checkpoint is taken between iterations and holds the algorithm's state (weights, normalisers,
optimiser), the global RNG states (torch, NumPy, Python), the observation the next rollout starts from, and
the env's own state when the env implements ``state_dict()/load_state_dict()``
(:class:`~asgard.envs.protocol.StatefulEnv`). Resuming restores all of it, so the run continues bit for bit as
if it had never stopped. An env without a state is reset (seeded from the run seed and the iteration) and a
warning says the continuation is not exact.

Seeding. A fresh run calls :func:`~asgard.utils.seeding.seed_everything` with ``RunConfig.seed`` and resets
the env with the same seed; seed (and build) the model before constructing it for reproducible initial weights.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from asgard.algos.protocol import OnPolicyAlgorithm
from asgard.errors import ConfigError
from asgard.runner.checkpoint import (
    checkpoint_stem,
    flatten_env_state,
    latest_checkpoint,
    read_checkpoint,
    unflatten_env_state,
    write_checkpoint,
)
from asgard.runner.config import VOLATILE_RUN_FIELDS, RunConfig
from asgard.runner.logger import MetricsLog, ProgressBar, write_run_files
from asgard.utils.config import to_plain
from asgard.utils.seeding import RngState, capture_rng_state, restore_rng_state, seed_everything

if TYPE_CHECKING:  # the runner needs only the contract, not the env package (sim, gymnasium)
    from asgard.envs.protocol import BatchedEnv

IterationCallback = Callable[["OnPolicyRunner", dict[str, float]], None]
"""Called after every iteration (after logging and checkpointing) with the runner and that iteration's row."""

_EPISODE_CORE = ("return", "length", "done")


def _is_stateful(env: Any) -> bool:
    return callable(getattr(env, "state_dict", None)) and callable(getattr(env, "load_state_dict", None))


class OnPolicyRunner:
    """Trains an :class:`~asgard.algos.protocol.OnPolicyAlgorithm` on a :class:`~asgard.envs.protocol.BatchedEnv`.

    Args:
        env: the batched env (``env.num_envs == cfg.num_envs``).
        alg: the algorithm (e.g. :class:`~asgard.algos.ppo.PPO`), built for ``cfg.num_envs`` envs.
        cfg: run configuration.
        configs: further configs to record in config.json and to check on resume (name -> dataclass/mapping),
            e.g. ``{"model": actor_critic_cfg, "env": env_cfg}``.
        callbacks: called after every iteration (see :data:`IterationCallback`).
    """

    def __init__(
        self,
        env: BatchedEnv,
        alg: OnPolicyAlgorithm,
        cfg: RunConfig,
        *,
        configs: Mapping[str, Any] | None = None,
        callbacks: Sequence[IterationCallback] = (),
    ) -> None:
        if env.num_envs != cfg.num_envs:
            raise ConfigError(f"RunConfig.num_envs={cfg.num_envs} but the env has num_envs={env.num_envs}")
        ac = getattr(alg, "ac", None)
        if ac is not None:
            for name in ("obs_dim", "priv_dim", "act_dim"):
                if getattr(ac, name) != getattr(env, name):
                    raise ConfigError(f"env.{name}={getattr(env, name)} but the actor-critic has {getattr(ac, name)}")
        n_alg = getattr(alg, "num_envs", cfg.num_envs)
        if n_alg != cfg.num_envs:
            raise ConfigError(f"RunConfig.num_envs={cfg.num_envs} but the algorithm was built for {n_alg} envs")
        self.env, self.alg, self.cfg = env, alg, cfg
        self.callbacks = list(callbacks)
        self.batch_steps = alg.num_steps * cfg.num_envs
        self.num_iterations = math.ceil(cfg.total_timesteps / self.batch_steps)
        self.iteration = 0
        self.timesteps = 0
        self.run_dir = cfg.run_dir
        self.checkpoint_dir = self.run_dir / "checkpoints"
        self.config = {
            "run": to_plain(cfg),
            "algorithm": to_plain(alg.cfg),
            "env": {
                "class": type(env).__name__,
                "num_envs": env.num_envs,
                "obs_dim": env.obs_dim,
                "act_dim": env.act_dim,
                "priv_dim": env.priv_dim,
            },
            **{name: to_plain(c) for name, c in (configs or {}).items()},
        }
        self._obs = torch.zeros(cfg.num_envs, env.obs_dim)
        self._priv = torch.zeros(cfg.num_envs, env.priv_dim)
        self.last_row: dict[str, float] = {}

    # ---- env I/O ----
    def _set_obs(self, obs: np.ndarray, info: Mapping[str, Any]) -> None:
        self._obs = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        if self.env.priv_dim:
            self._priv = torch.from_numpy(np.asarray(info["privileged"], dtype=np.float32))

    # ---- checkpoints ----
    def _comparable_config(self, config: Mapping[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in config.items() if k != "run"}
        out["run"] = {k: v for k, v in config.get("run", {}).items() if k not in VOLATILE_RUN_FIELDS}
        return out

    def save_checkpoint(self) -> None:
        """Write the checkpoint for the current iteration (see the module docstring for its contents)."""
        tensors, alg_meta = self.alg.save()
        rng = capture_rng_state()
        tensors = dict(tensors)
        tensors["rng/torch"] = rng.torch
        tensors["runner/obs"] = self._obs.clone()
        tensors["runner/privileged"] = self._priv.clone()
        env_tree: Any = None
        stateful = _is_stateful(self.env)
        if stateful:
            env_arrays, env_tree = flatten_env_state(self.env.state_dict())  # type: ignore[attr-defined]
            tensors.update(env_arrays)
        meta = {
            "iteration": self.iteration,
            "timesteps": self.timesteps,
            "num_iterations": self.num_iterations,
            "config": self.config,
            "algorithm": alg_meta,
            "rng": {"numpy": rng.numpy, "python": rng.python},
            "env_stateful": stateful,
            "env_state": env_tree,
            "created_unix_s": time.time(),
        }
        write_checkpoint(checkpoint_stem(self.checkpoint_dir, self.iteration), tensors, meta)

    def load_checkpoint(self, path: Any) -> None:
        """Restore the complete training state from a checkpoint of this run's configuration."""
        tensors, meta = read_checkpoint(path)
        want, got = self._comparable_config(self.config), self._comparable_config(meta.get("config", {}))
        if want != got:
            diffs = sorted(
                f"{sec}.{k}: checkpoint {got.get(sec, {}).get(k)!r} vs now {want.get(sec, {}).get(k)!r}"
                for sec in set(want) | set(got)
                for k in set(want.get(sec, {})) | set(got.get(sec, {}))
                if want.get(sec, {}).get(k) != got.get(sec, {}).get(k)
            )
            raise ConfigError(f"checkpoint {path} was written with a different configuration: {diffs}")
        self.alg.load(tensors, meta["algorithm"], source=str(path))
        for key, want_shape in (("runner/obs", self._obs.shape), ("runner/privileged", self._priv.shape)):
            if key not in tensors:
                raise ConfigError(f"checkpoint {path}: missing key '{key}' (expected shape {tuple(want_shape)})")
            if tensors[key].shape != want_shape:
                raise ConfigError(
                    f"checkpoint {path}: key '{key}' has shape {tuple(tensors[key].shape)} but the env needs "
                    f"{tuple(want_shape)}"
                )
        self.iteration = int(meta["iteration"])
        self.timesteps = int(meta["timesteps"])
        if meta.get("env_stateful") and _is_stateful(self.env):
            self.env.load_state_dict(unflatten_env_state(meta["env_state"], tensors))  # type: ignore[attr-defined]
            self._obs = tensors["runner/obs"].clone()
            self._priv = tensors["runner/privileged"].clone()
        else:
            warnings.warn(
                f"{type(self.env).__name__} cannot save/restore its state; resuming from a fresh reset, so the "
                "continuation is not bit-identical to an uninterrupted run",
                RuntimeWarning,
                stacklevel=2,
            )
            obs, info = self.env.reset(seed=(self.cfg.seed + 1_000_003 * self.iteration) % 2**32)
            self._set_obs(obs, info)
        if "rng/torch" not in tensors:
            raise ConfigError(f"checkpoint {path}: missing key 'rng/torch'")
        restore_rng_state(
            RngState(torch=tensors["rng/torch"], numpy=meta["rng"]["numpy"], python=meta["rng"]["python"])
        )

    # ---- training ----
    def _collect(self) -> tuple[list[np.ndarray], list[np.ndarray], dict[str, list[np.ndarray]]]:
        env, alg = self.env, self.alg
        returns: list[np.ndarray] = []
        lengths: list[np.ndarray] = []
        # an env may declare its episode keys up front, so the metrics columns exist from the first row
        extra: dict[str, list[np.ndarray]] = {k: [] for k in getattr(env, "episode_keys", ()) if k not in _EPISODE_CORE}
        with torch.no_grad():
            for _ in range(alg.num_steps):
                out = alg.act(self._obs, self._priv)
                obs, reward, terminated, truncated, info = env.step(out.clean, alg.defence, out.context)
                alg.process_env_step(reward, terminated, truncated, info)
                self._set_obs(obs, info)
                ep = info.get("episode")
                if ep is not None:
                    if not extra:  # fix the columns even when no episode ends in this rollout
                        extra.update({k: [] for k in ep if k not in _EPISODE_CORE})
                    mask = np.asarray(ep["done"], dtype=bool)
                    if mask.any():
                        returns.append(np.asarray(ep["return"])[mask])
                        lengths.append(np.asarray(ep["length"])[mask])
                        for k, v in ep.items():
                            if k not in _EPISODE_CORE:
                                extra.setdefault(k, []).append(np.asarray(v)[mask])
            alg.compute_returns(self._obs, self._priv)
        return returns, lengths, extra

    def learn(self) -> dict[str, float]:
        """Train until ``total_timesteps`` (resuming first if asked); return the last iteration's metrics."""
        cfg = self.cfg
        if cfg.torch_threads is not None:
            torch.set_num_threads(cfg.torch_threads)
        latest = latest_checkpoint(self.checkpoint_dir)
        if latest is not None and not cfg.resume:
            raise ConfigError(
                f"{self.run_dir} already holds checkpoints (latest {latest.name}); pass resume=True to continue "
                "it or choose another out_dir/run_name"
            )
        resumed = cfg.resume and latest is not None
        if resumed:
            self.load_checkpoint(latest)
            write_run_files(self.run_dir, self.config, save_git=cfg.save_git, tag=f"_resume{self.iteration:06d}")
        else:
            seed_everything(cfg.seed)
            obs, info = self.env.reset(seed=cfg.seed)
            self._set_obs(obs, info)
            write_run_files(self.run_dir, self.config, save_git=cfg.save_git)
        log = MetricsLog(
            self.run_dir,
            tensorboard=cfg.tensorboard,
            resume_iteration=self.iteration if resumed else None,
            resume_step=self.timesteps if resumed else None,
        )
        bar = ProgressBar(cfg.total_timesteps, enabled=cfg.progress, completed=self.timesteps)
        self.alg.train_mode()
        try:
            while self.iteration < self.num_iterations:
                self.alg.set_progress(self.iteration / self.num_iterations)
                t0 = time.perf_counter()
                returns, lengths, extra = self._collect()
                t1 = time.perf_counter()
                metrics = self.alg.update()
                t2 = time.perf_counter()
                self.iteration += 1
                self.timesteps += self.batch_steps
                row = self._row(returns, lengths, extra, metrics, t1 - t0, t2 - t1)
                self.last_row = row
                if self.iteration % cfg.log_every == 0 or self.iteration == self.num_iterations:
                    log.log(row, step=self.timesteps)
                last = self.iteration == self.num_iterations
                if last or (cfg.checkpoint_every and self.iteration % cfg.checkpoint_every == 0):
                    self.save_checkpoint()
                bar.update(self.timesteps, row["train/episode_return"], row["train/steps_per_s"])
                for cb in self.callbacks:
                    cb(self, row)
        finally:
            bar.close()
            log.close()
        return self.last_row

    def _row(
        self,
        returns: list[np.ndarray],
        lengths: list[np.ndarray],
        extra: dict[str, list[np.ndarray]],
        metrics: Mapping[str, float],
        collect_s: float,
        update_s: float,
    ) -> dict[str, float]:
        def mean(chunks: list[np.ndarray]) -> float:
            return float(np.concatenate(chunks).mean()) if chunks else math.nan

        row: dict[str, float] = {
            "iteration": self.iteration,
            "timesteps": self.timesteps,
            "train/episode_return": mean(returns),
            "train/episode_length": mean(lengths),
            "train/episodes": float(sum(len(r) for r in returns)),
        }
        row.update({f"episode/{k}": mean(v) for k, v in sorted(extra.items())})
        row.update(metrics)
        row["train/steps_per_s"] = self.batch_steps / max(collect_s + update_s, 1e-9)
        row["train/collect_s"] = collect_s
        row["train/update_s"] = update_s
        return row
