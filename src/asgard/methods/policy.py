"""Trained runs as batched controllers, loaded from a run directory (safetensors + JSON, no pickle)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from asgard.algos.state import load_module_tensors
from asgard.attacks import PRIVILEGED_DIM
from asgard.defences.monitor import MonitorDefence
from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput, take_defence_rows
from asgard.errors import ConfigError
from asgard.methods.teacher import TEACHER_METHODS, teacher_parts
from asgard.methods.training import RECURRENT_METHOD, TrainConfig, load_train_config
from asgard.nets import ActorCritic
from asgard.nets.invariant import INVARIANT_CHUNK, RowFunction, invariant_rows
from asgard.runner import IMPORTED_MARKER, latest_checkpoint, read_checkpoint
from asgard.tasks.waypoint import OBS_DIM

if TYPE_CHECKING:
    from asgard.deploy.recurrent import RecurrentBatchController


class PolicyController:
    """Deterministic actions (clipped mean) of a trained actor-critic; no memory, no defence.

    The networks run through :func:`~asgard.nets.invariant.invariant_rows` (here and in the teacher's monitor):
    an episode's actions do not depend on the batch it is evaluated in."""

    defence: Defence | None = None
    """The defence after the attack point (None: the received action executes)."""

    def __init__(self, model: ActorCritic) -> None:
        self.model = model.eval()
        self._rows = RowFunction(self._latent_and_clean, self.model)

    def reset(self, mask: np.ndarray) -> None:
        """Start new episodes in ``mask`` (a stateless policy; the defence, if any, is reset)."""
        if self.defence is not None:
            self.defence.reset(mask)

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the envs ``rows`` (indices; a repeated one is copied): a stateless policy; the
        defence's memory, if any."""
        take_defence_rows(self.defence, rows)

    @torch.no_grad()
    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """Clean actions (N, 4) for observations (N, 20) (and x_t (N, 11), which only a teacher's encoder reads),
        with the actor's features as the context's latent."""
        obs_t = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        if privileged is None:
            priv_t = torch.zeros(obs_t.shape[0], self.model.priv_dim)
        else:
            priv_t = torch.from_numpy(np.asarray(privileged, dtype=np.float32))
        latent, clean = invariant_rows(self._rows, obs_t, priv_t, chunk=INVARIANT_CHUNK)
        return PolicyOutput(clean.numpy().astype(np.float64), DefenceContext(obs=np.asarray(obs), latent=latent))

    def _latent_and_clean(self, obs: torch.Tensor, privileged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's features ``(B, F)`` and the clean action ``(B, 4)`` for raw inputs."""
        obs_n, priv_n = self.model.normalize(obs, privileged)
        latent = self.model.actor_features(obs_n, priv_n)
        return latent, self.model.bound(self.model.actor(latent))


class TeacherController(PolicyController):
    """A teacher pipeline: encoder(o_t, x_t) -> policy -> [attack point] -> monitor (ASGARD) or nothing (ARMOR)."""

    def __init__(self, model: ActorCritic, head: nn.Module | None = None, monitor: nn.Module | None = None) -> None:
        super().__init__(model)
        self.head, self.monitor = head, monitor
        with_monitor = head is not None and monitor is not None
        self.defence = MonitorDefence(head, monitor, chunk=INVARIANT_CHUNK) if with_monitor else None

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """As :meth:`PolicyController.act`; a teacher's encoder needs x_t."""
        if privileged is None:
            raise ConfigError("a teacher needs the privileged attack information x_t (pass privileged=)")
        return super().act(obs, privileged)


def checkpoint_of(run_dir: Path) -> Path:
    """The latest checkpoint of a run, or a ConfigError that says what is missing."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").exists():
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    ckpt = latest_checkpoint(run_dir / "checkpoints")
    if ckpt is None and (run_dir / IMPORTED_MARKER).is_file():
        raise ConfigError(f"{run_dir} was imported from records (its curve only) and has no checkpoint; delete the "
                          "folder to train the run")
    if ckpt is None:
        raise ConfigError(f"{run_dir} has no checkpoint yet (checkpoints/ is empty)")
    return ckpt


def load_policy(run_dir: Path) -> tuple[PolicyController | RecurrentBatchController, TrainConfig]:
    """The run's latest controller (a teacher pipeline for teacher runs; for recurrent-ppo its deployed pipeline,
    stateful per env) and its resolved training config."""
    ckpt = checkpoint_of(run_dir)
    cfg = load_train_config(run_dir)
    if cfg.method == RECURRENT_METHOD:
        from asgard.deploy.recurrent import RecurrentOnboardController

        return RecurrentOnboardController.from_run(run_dir).batched(), cfg
    tensors, _ = read_checkpoint(ckpt)
    source = str(ckpt)
    if cfg.method in TEACHER_METHODS:
        parts = teacher_parts(cfg.method, OBS_DIM, PRIVILEGED_DIM, cfg.teacher)
        model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, cfg.model, actor_features=parts.encoder)
        load_module_tensors(model, tensors, "model/", source)
        for name, module in parts.extra_modules.items():
            load_module_tensors(module, tensors, f"extra/{name}.", source)
            module.eval()
        return TeacherController(model, parts.head, parts.monitor), cfg
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, cfg.model)
    load_module_tensors(model, tensors, "model/", source)
    return PolicyController(model), cfg
