"""Recurrent PPO deployed: its actor as one onboard pipeline, its artifact, and the controllers that carry its state.

Per control step of one drone (:meth:`RecurrentOnboardController.step`), the action path of
:mod:`asgard.defences.protocol`:

1. the observation ``o_t = [state, g_t - p_t, a_{t-1}, final]`` (:data:`asgard.layout.OBS`; ``a_{t-1}`` the
   policy's previous clean action, 0 after :meth:`~RecurrentOnboardController.reset`) is normalised with the
   training run's statistics;
2. the actor's LSTM advances its ``(h, c)`` by that one step and the policy reads ``[LSTM output, o_t]``
   (``RecurrentConfig.obs_skip``): the clean action ``a_t = clip(pi, -1, 1)``;
3. the attack point (``bias=`` or ``attack=``, as :class:`~asgard.deploy.onboard.OnboardController`);
4. no defence: the received action executes (a user's :class:`~asgard.defences.Defence` may be given).

These are the training network's own modules (:class:`~asgard.nets.recurrent_actor_critic.LSTMFeatures` and the
actor MLP, with the weights and observation statistics of the run's checkpoint): the deployed step is the
rollouts' deterministic step. Recurrent state per drone: ``h``, ``c`` ``(B, layers, hidden)`` and, in the
one-drone controller and the ONNX graph, ``prev_action`` ``(B, 4)``; all zeros at an episode's start.

:class:`RecurrentBatchController` is the pipeline for N drones behind the evaluator's
:class:`~asgard.eval.evaluate.Controller` protocol (the env's observation carries ``a_{t-1}``, so it keeps only
``h`` and ``c``; ``reset(mask)`` zeroes exactly the masked drones'); :class:`RecurrentOnboardController` is a
batch of one of it, so ``asgard eval``, ``asgard fly``, the one-drone step and (to float32 rounding) the ONNX graph
(:func:`asgard.deploy.export.export_onnx`, state inputs ``h``, ``c``, ``prev_action``) fly one function; the
networks run through :func:`~asgard.nets.invariant.invariant_rows`, as every evaluation controller's.

Artifact: ``onboard.safetensors`` + ``onboard.json`` of kind :data:`RECURRENT_ONBOARD_KIND` (the student's file
names; :func:`asgard.deploy.onboard.load_onboard` reads the kind and builds the right controller).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from asgard.algos.normalizer import RunningNormalizer
from asgard.algos.state import load_module_tensors
from asgard.attacks.channels import NUM_CHANNELS
from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput, apply_defence, take_defence_rows
from asgard.deploy.onboard import OnboardArtifact, artifact_json, attack_point, one_drone_obs
from asgard.errors import ConfigError, check_enum, check_rows
from asgard.layout import OBS
from asgard.nets import ACTION_BOUND, Activation, mlp
from asgard.nets.invariant import INVARIANT_CHUNK, RowFunction, invariant_rows
from asgard.nets.recurrent_actor_critic import LSTMFeatures, RecurrentConfig, zero_rows
from asgard.runner.checkpoint import read_checkpoint

__all__ = ["RECURRENT_ONBOARD_KIND", "RecurrentBatchController", "RecurrentOnboardController",
           "RecurrentOnboardPipeline", "RecurrentOnboardSpec", "is_recurrent_run"]

RECURRENT_ONBOARD_KIND = "asgard-recurrent-onboard/1"
"""Value of the ``kind`` field of a Recurrent PPO artifact's ``onboard.json``."""


@dataclass(frozen=True)
class RecurrentOnboardSpec:
    """What a Recurrent PPO artifact holds: enough to rebuild its modules before loading their weights."""

    memory: RecurrentConfig
    """The actor's LSTM (the run's ``TrainConfig.recurrent``)."""
    actor_hidden: tuple[int, ...]
    """Hidden widths of the policy MLP (the run's ``ActorCriticConfig.actor_hidden``), units."""
    actor_activation: Activation
    """Nonlinearity of the policy MLP."""
    normalize_obs: bool = True
    """The observation is normalised with the run's running statistics (``ActorCriticConfig.normalize_obs``)."""
    normalizer_clip: float | None = 10.0
    """Bound on the normalised observation, standard deviations (``ActorCriticConfig.normalizer_clip``)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "actor_hidden", tuple(int(h) for h in self.actor_hidden))
        object.__setattr__(self, "actor_activation",
                           check_enum("RecurrentOnboardSpec.actor_activation", self.actor_activation, Activation))

    @property
    def method(self) -> str:
        """The method deployed (``recurrent-ppo``)."""
        from asgard.methods.training import RECURRENT_METHOD

        return RECURRENT_METHOD


class RecurrentOnboardPipeline(nn.Module):
    """Recurrent PPO's actor: observation normaliser -> LSTM -> policy MLP; one control step (the ONNX graph is
    :meth:`forward`)."""

    STATE_INPUTS: tuple[str, ...] = ("h", "c", "prev_action")
    """The recurrent state inputs of :meth:`forward` (and of its ONNX graph, :mod:`asgard.deploy.export`)."""

    def __init__(self, spec: RecurrentOnboardSpec) -> None:
        super().__init__()
        self.spec = spec
        self.obs_normalizer = RunningNormalizer(OBS.dim, clip=spec.normalizer_clip, enabled=spec.normalize_obs)
        self.memory = LSTMFeatures(OBS.dim, spec.memory)
        self.actor = mlp(self.memory.out_dim, spec.actor_hidden, NUM_CHANNELS, spec.actor_activation)

    @property
    def hidden_shape(self) -> tuple[int, int]:
        """(LSTM layers, hidden units) of ``h`` and ``c``."""
        return self.spec.memory.layers, self.spec.memory.hidden

    def policy(self, obs: torch.Tensor, h: torch.Tensor, c: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The clean action ``(B, 4)``, the actor's features and the new ``h``, ``c`` for raw observations
        ``obs (B, 20)`` and the LSTM state before this step (each ``(B, layers, hidden)``)."""
        features, (h, c) = self.memory.step(self.obs_normalizer(obs), (h, c))
        return self.actor(features).clamp(-ACTION_BOUND, ACTION_BOUND), features, h, c

    def forward(self, state: torch.Tensor, target_rel: torch.Tensor, final: torch.Tensor, attack_bias: torch.Tensor,
                h: torch.Tensor, c: torch.Tensor, prev_action: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """One full step with an additive attack ``attack_bias (B, 4)`` (zeros: no attack); ``final (B, 1)`` is 1
        when the target is the mission's last waypoint.

        Returns:
            ``executed_action, clean_action`` (each ``(B, 4)``; executed = received, no monitor) and the new state
            ``h, c, prev_action``.
        """
        obs = OBS.pack(state=state, target_rel=target_rel, prev_action=prev_action, final=final)  # (B, 20)
        action, _, h, c = self.policy(obs, h, c)
        return action + attack_bias, action, h, c, action


class RecurrentBatchController:
    """Recurrent PPO's actor for N drones as an evaluator :class:`~asgard.eval.evaluate.Controller`.

    Args:
        pipeline: the networks (frozen here).
        defence: a defence after the attack point (default None: the received action executes).
    """

    def __init__(self, pipeline: RecurrentOnboardPipeline, defence: Defence | None = None) -> None:
        self.pipeline = pipeline.eval().requires_grad_(False)
        self._policy = RowFunction(self.pipeline.policy, self.pipeline)
        self.defence = defence
        """The defence after the attack point (None: Recurrent PPO has no monitor)."""
        self.h: torch.Tensor | None = None
        """``(N, layers, hidden)`` each drone's LSTM hidden state (allocated by the first :meth:`reset` or
        :meth:`act`)."""
        self.c: torch.Tensor | None = None
        """``(N, layers, hidden)`` each drone's LSTM cell state."""

    def reset(self, mask: np.ndarray) -> None:
        """Zero the LSTM state of the drones in ``mask`` (N,) (allocates it for N drones on first use)."""
        m = torch.as_tensor(np.asarray(mask, dtype=bool))
        if self.h is None or self.h.shape[0] != m.shape[0]:
            self.h, self.c = (torch.zeros(m.shape[0], *self.pipeline.hidden_shape) for _ in range(2))
        self.h, self.c = zero_rows(self.h, m), zero_rows(self.c, m)
        if self.defence is not None:
            self.defence.reset(np.asarray(mask, dtype=bool))

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the drones ``rows`` (indices; a repeated one is copied), their LSTM state and the defence's
        memory, in that order."""
        if self.h is None or self.c is None:
            raise RuntimeError("RecurrentBatchController.take_rows before reset() or act()")
        idx = torch.from_numpy(check_rows("RecurrentBatchController.take_rows", rows, self.h.shape[0]))
        self.h, self.c = self.h[idx], self.c[idx]
        take_defence_rows(self.defence, rows)

    @torch.no_grad()
    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """Clean actions ``(N, 4)`` and the actor's features; ``privileged`` is ignored (never read)."""
        obs_t = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        if self.h is None:
            self.reset(np.ones(obs_t.shape[0], dtype=bool))
        assert self.h is not None and self.c is not None
        if obs_t.shape != (self.h.shape[0], OBS.dim):
            raise ConfigError(f"RecurrentBatchController.act: obs has shape {tuple(obs_t.shape)}; expected "
                              f"({self.h.shape[0]}, {OBS.dim}) (asgard.layout.OBS)")
        action, features, self.h, self.c = invariant_rows(self._policy, obs_t, self.h, self.c,
                                                          chunk=INVARIANT_CHUNK)
        return PolicyOutput(action.numpy().astype(np.float64), DefenceContext(obs=np.asarray(obs), latent=features))


class RecurrentOnboardController(OnboardArtifact):
    """Recurrent PPO deployed on one drone, with its LSTM state and previous action inside (see module docstring);
    ``save``, ``load``, ``step_towards`` and the size as :class:`~asgard.deploy.onboard.OnboardController`'s.

    Args:
        pipeline: the networks (frozen here).
        source: where they came from (recorded in saved artifacts).
        defence: a defence after the attack point (default None).
    """

    KIND = RECURRENT_ONBOARD_KIND
    PIPELINE = RecurrentOnboardPipeline
    SPEC = RecurrentOnboardSpec

    def __init__(self, pipeline: RecurrentOnboardPipeline, source: str = "", defence: Defence | None = None) -> None:
        self._batch = RecurrentBatchController(pipeline, defence)
        self.pipeline = self._batch.pipeline
        self.spec = pipeline.spec
        self.source = source
        self.reset()

    @property
    def defence(self) -> Defence | None:
        """The defence after the attack point (None: the received action executes)."""
        return self._batch.defence

    @property
    def hidden(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM state ``(h, c)``, each ``(1, layers, hidden)``."""
        assert self._batch.h is not None and self._batch.c is not None
        return self._batch.h, self._batch.c

    def reset(self) -> None:
        """Forget the episode: zero LSTM state, zero previous action."""
        self._batch.reset(np.ones(1, dtype=bool))
        self.prev_action = np.zeros(NUM_CHANNELS)

    @torch.no_grad()
    def step(self, state: np.ndarray, target_rel: np.ndarray, *, final: bool = False, bias: np.ndarray | None = None,
             attack: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
        """The executed action ``(4,)`` [pitch, roll, thrust, gain] for this control step (arguments as
        :meth:`asgard.deploy.onboard.OnboardController.step`)."""
        obs = one_drone_obs("RecurrentOnboardController.step", state, target_rel, self.prev_action, final)
        receive = attack_point("RecurrentOnboardController.step", bias, attack)
        out = self._batch.act(obs)
        self.prev_action = out.clean[0]
        return apply_defence(self.defence, receive(out.clean[0])[None], out.context)[0]

    def batched(self) -> RecurrentBatchController:
        """The same networks behind the evaluator's batched Controller protocol (a fresh state)."""
        return RecurrentBatchController(self.pipeline)

    def copy(self) -> RecurrentOnboardController:
        """An independent controller with the same weights and a fresh state."""
        return RecurrentOnboardController(copy.deepcopy(self.pipeline), self.source)

    @classmethod
    def from_run(cls, run_dir: Path | str) -> RecurrentOnboardController:
        """The deployed actor of a ``recurrent-ppo`` run's latest checkpoint."""
        from asgard.methods.policy import checkpoint_of
        from asgard.methods.training import RECURRENT_METHOD, load_train_config

        cfg = load_train_config(Path(run_dir))
        if cfg.method != RECURRENT_METHOD or cfg.recurrent is None:
            raise ConfigError(f"{run_dir} is a {cfg.method} run, not a {RECURRENT_METHOD} run")
        m = cfg.model
        spec = RecurrentOnboardSpec(memory=cfg.recurrent, actor_hidden=m.actor_hidden, actor_activation=m.activation,
                                    normalize_obs=m.normalize_obs, normalizer_clip=m.normalizer_clip)
        ckpt = checkpoint_of(Path(run_dir))
        tensors, _ = read_checkpoint(ckpt)
        pipeline = RecurrentOnboardPipeline(spec)
        for module, prefix in ((pipeline.obs_normalizer, "model/obs_normalizer."),
                               (pipeline.memory, "model/actor_features."), (pipeline.actor, "model/actor.")):
            load_module_tensors(module, tensors, prefix, str(ckpt))
        return cls(pipeline, source=str(ckpt))


def is_recurrent_run(path: Path | str) -> bool:
    """Whether ``path`` is a ``recurrent-ppo`` run directory."""
    from asgard.methods.training import RECURRENT_METHOD

    config = Path(path) / "config.json"
    if not config.is_file():
        return False
    data = json.loads(config.read_text())
    return isinstance(data.get("train"), dict) and data["train"].get("method") == RECURRENT_METHOD


def load_recurrent(source: Path | str) -> RecurrentOnboardController | None:
    """Recurrent PPO's controller from an artifact of its kind or a ``recurrent-ppo`` run (None: neither)."""
    p = Path(source)
    json_path = artifact_json(p)
    if json_path.is_file():
        kind = json.loads(json_path.read_text()).get("kind")
        return RecurrentOnboardController.load(json_path) if kind == RECURRENT_ONBOARD_KIND else None
    return RecurrentOnboardController.from_run(p) if is_recurrent_run(p) else None
