"""A trained policy as a batched controller, loaded from a run directory (safetensors + JSON, no pickle)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from asgard.attacks import PRIVILEGED_DIM
from asgard.envs import ActionFilter
from asgard.errors import ConfigError
from asgard.methods.training import TrainConfig, load_train_config
from asgard.nets import ActorCritic
from asgard.runner import latest_checkpoint, load_model_weights
from asgard.tasks.waypoint import OBS_DIM


class PolicyController:
    """Deterministic actions (clipped mean) of a trained actor-critic; no memory, no defence."""

    action_filter: ActionFilter | None = None

    def __init__(self, model: ActorCritic) -> None:
        self.model = model.eval()

    def reset(self, mask: np.ndarray) -> None:
        """No memory to clear."""

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """(N, 4) actions for observations (N, 19)."""
        return self.model.act_inference(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy().astype(np.float64)


def checkpoint_of(run_dir: Path) -> Path:
    """The latest checkpoint of a run, or a ConfigError that says what is missing."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").exists():
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    ckpt = latest_checkpoint(run_dir / "checkpoints")
    if ckpt is None:
        raise ConfigError(f"{run_dir} has no checkpoint yet (checkpoints/ is empty)")
    return ckpt


def load_policy(run_dir: Path) -> tuple[PolicyController, TrainConfig]:
    """The run's latest policy and its resolved training config."""
    ckpt = checkpoint_of(run_dir)
    cfg = load_train_config(run_dir)
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, cfg.model)
    load_model_weights(ckpt, model)
    return PolicyController(model), cfg
