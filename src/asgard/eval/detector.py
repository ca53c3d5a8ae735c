"""The encoders' attack-class heads as attack detectors: per-step scores recorded alongside the evaluator.

Every ASGARD and ARMOR encoder carries a linear attack-class head on its latent (paper: the prediction
``y_hat_t`` of the attack class; classes :data:`asgard.attacks.channels.ATTACK_CLASSES`, ``none`` first):

* the teacher's :class:`~asgard.nets.encoder.TeacherEncoder` ``classifier``, trained with ``attack_ce`` beside
  PPO. The teacher reads the privileged attack information x_t (its ``active`` flag included), so its head is
  an upper reference, never a deployable detector;
* the deployed student's own :class:`~asgard.nets.student.StudentEncoder` ``classifier``, trained during
  distillation with cross-entropy against the step's attack class (``DistillConfig.attack_weight``). It reads
  only what the drone has: its state history and the received actions. It ships in the onboard artifact, so
  the detector a user deploys is this one, and it is the default (:func:`attack_head`).
  :func:`teacher_attack_head` gives the other choice, the teacher's head applied to the student latent (the
  student latent is distilled to the teacher's, so the teacher's head reads it in the same coordinates).

The detector's score at control step t is ``P(attack) = 1 - P(none)`` of the softmax over the head's logits
on the latent l_t the policy acted on at step t, and its class the argmax. l_t is computed before step t's
attack point, from the history up to the received action a'_{t-1}: a student can first see an attack that
starts at step k in its score of step k + 1.

Recording does not change what is flown: :class:`DetectionRecorder` wraps the controller (its actions,
defence and memory are the wrapped one's, untouched) and is the evaluator's ``on_step`` hook, so the records
of :func:`evaluate_detection` are exactly :func:`asgard.eval.evaluate`'s and detection off is today's
evaluator, unchanged. Metrics over the recorded :class:`DetectionTrace` are in :mod:`asgard.eval.detection`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from asgard.attacks.channels import NUM_ATTACK_CLASSES
from asgard.defences.protocol import Defence, PolicyOutput
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval.evaluate import Controller, EpisodeRecord, StepHook, evaluate_cells
from asgard.nets.invariant import INVARIANT_CHUNK, RowFunction, invariant_rows

__all__ = ["DetectionRecorder", "DetectionTrace", "attack_head", "evaluate_cells_detection", "evaluate_detection",
           "teacher_attack_head"]


# ----------------------------------------------------------------------------- heads
def attack_head(controller: Any) -> nn.Module:
    """The attack-class head of a controller's own encoder: ``latent (B, D) -> logits (B, 6)``.

    The deployed onboard pipeline (:class:`~asgard.deploy.onboard.OnboardBatchController`, a student run as
    ``asgard eval`` flies it): the student encoder's classifier. A teacher pipeline
    (:class:`~asgard.methods.policy.TeacherController`): the teacher encoder's classifier.

    Raises:
        ConfigError: the controller has no encoder with an attack-class head (Baseline-RL, the scripted
            controller); pass a head to :class:`DetectionRecorder` yourself.
    """
    from asgard.deploy.pipeline import OnboardPipeline
    from asgard.nets.encoder import TeacherEncoder

    pipeline = getattr(controller, "pipeline", None)
    if isinstance(pipeline, OnboardPipeline):
        return pipeline.encoder.classifier
    features = getattr(getattr(controller, "model", None), "actor_features", None)
    if isinstance(features, TeacherEncoder):
        return features.classifier
    raise ConfigError(f"{type(controller).__name__} has no encoder with an attack-class head (only the ASGARD and "
                      "ARMOR teachers and students have one); give DetectionRecorder a head")


def teacher_attack_head(teacher_run: Path | str) -> nn.Module:
    """The attack-class head of a teacher run's encoder (to read a student latent with the teacher's head).

    Raises:
        ConfigError: the run is not an ASGARD or ARMOR teacher run with a checkpoint.
    """
    from asgard.methods.policy import TeacherController, load_policy

    controller, cfg = load_policy(Path(teacher_run))
    if not isinstance(controller, TeacherController):
        raise ConfigError(f"{teacher_run} is a {cfg.method} run; a teacher head needs an asgard-teacher or "
                          "armor-teacher run")
    return attack_head(controller)


# ----------------------------------------------------------------------------- the trace
@dataclass(frozen=True)
class DetectionTrace:
    """Per-step detector output of N evaluated episodes over T control steps (step t = column t).

    Every episode starts at step 0; ``recorded`` marks the steps that belong to it (its length), the rest is
    padding.
    """

    score: np.ndarray
    """``(N, T)`` float32 ``P(attack) = 1 - P(none)`` at each step, in [0, 1] (0 on padding)."""
    predicted: np.ndarray
    """``(N, T)`` int64 the head's most probable class (:data:`~asgard.attacks.channels.ATTACK_CLASSES`)."""
    attack_active: np.ndarray
    """``(N, T)`` bool: the attack point altered this step's action (the episode's attack window)."""
    recorded: np.ndarray
    """``(N, T)`` bool: the step belongs to the episode (flown and recorded)."""
    attack_label: np.ndarray
    """``(N,)`` int64 attack class of each episode's window (0: an unattacked episode)."""
    hz: int
    """Control rate, Hz (steps per second)."""

    def __post_init__(self) -> None:
        n, t = np.shape(self.score) if np.ndim(self.score) == 2 else (-1, -1)
        if n < 0:
            raise ConfigError(f"DetectionTrace.score has shape {np.shape(self.score)}; expected (N, T)")
        for name, dtype in (("score", np.float32), ("predicted", np.int64), ("attack_active", bool),
                            ("recorded", bool)):
            value = np.asarray(getattr(self, name))
            if value.shape != (n, t):
                raise ConfigError(f"DetectionTrace.{name} has shape {value.shape}; expected ({n}, {t}) like score")
            object.__setattr__(self, name, value.astype(dtype))
        label = np.asarray(self.attack_label)
        if label.shape != (n,) or label.dtype.kind not in "iu":
            raise ConfigError(f"DetectionTrace.attack_label has shape {label.shape} dtype {label.dtype}; expected "
                              f"({n},) integers")
        object.__setattr__(self, "attack_label", label.astype(np.int64))
        if isinstance(self.hz, bool) or not isinstance(self.hz, int | np.integer) or self.hz < 1:
            raise ConfigError(f"DetectionTrace.hz={self.hz!r} must be an integer >= 1, Hz")
        object.__setattr__(self, "hz", int(self.hz))
        if np.any(self.attack_active & ~self.recorded):
            raise ConfigError("DetectionTrace.attack_active is True on a step outside its episode (recorded False)")
        if np.any(self.attack_active.any(axis=1) & (self.attack_label == 0)):
            raise ConfigError("DetectionTrace: an episode with attack_label 0 (unattacked) has attacked steps")
        s = self.score[self.recorded]
        if not np.all(np.isfinite(s) & (s >= 0) & (s <= 1)):
            raise ConfigError("DetectionTrace.score must be a probability in [0, 1] on every recorded step")

    def muted(self, seconds: float) -> DetectionTrace:
        """The trace of a detector muted for the first ``seconds`` of every episode: scores 0 and class none there
        (a fresh recurrent state can alarm on an episode's first step; measured: the quick ARMOR student gave
        P(attack) 0.72 on average at step 0 of clean flights, 0.23 at step 1)."""
        if isinstance(seconds, bool) or not isinstance(seconds, int | float) or not np.isfinite(seconds) \
                or seconds < 0:
            raise ConfigError(f"mute_s={seconds!r} must be a finite number of seconds >= 0")
        k = int(np.ceil(seconds * self.hz - 1e-9))
        score, predicted = self.score.copy(), self.predicted.copy()
        score[:, :k], predicted[:, :k] = 0.0, 0
        return DetectionTrace(score=score, predicted=predicted, attack_active=self.attack_active,
                              recorded=self.recorded, attack_label=self.attack_label, hz=self.hz)

    @property
    def episodes(self) -> int:
        """N."""
        return int(self.score.shape[0])

    def save(self, path: Path | str) -> Path:
        """Write the trace as a compressed ``.npz`` (no pickle); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            np.savez_compressed(f, score=self.score, predicted=self.predicted.astype(np.int8),
                                attack_active=self.attack_active, recorded=self.recorded,
                                attack_label=self.attack_label, hz=np.array(self.hz))
        return path

    @classmethod
    def load(cls, path: Path | str) -> DetectionTrace:
        """Read a trace written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as z:
            return cls(score=z["score"], predicted=z["predicted"].astype(np.int64), attack_active=z["attack_active"],
                       recorded=z["recorded"], attack_label=z["attack_label"], hz=int(z["hz"]))

    @classmethod
    def concat(cls, traces: Sequence[DetectionTrace]) -> DetectionTrace:
        """The episodes of several traces (e.g. seeds) in one trace, padded to the longest."""
        if not traces:
            raise ConfigError("DetectionTrace.concat: no traces given")
        hz = {t.hz for t in traces}
        if len(hz) != 1:
            raise ConfigError(f"DetectionTrace.concat: traces have control rates {sorted(hz)} Hz; give one rate")
        width = max(t.score.shape[1] for t in traces)

        def cat(name: str) -> np.ndarray:
            return np.concatenate([np.pad(getattr(t, name), ((0, 0), (0, width - t.score.shape[1])))
                                   for t in traces])

        return cls(score=cat("score"), predicted=cat("predicted"), attack_active=cat("attack_active"),
                   recorded=cat("recorded"), attack_label=np.concatenate([t.attack_label for t in traces]),
                   hz=hz.pop())


# ----------------------------------------------------------------------------- recording
class DetectionRecorder:
    """A controller that flies exactly as ``controller`` and scores each step with an attack-class head.

    Give it to the evaluator as the controller *and* as its ``on_step`` hook (:func:`evaluate_detection` does).
    ``act`` returns the wrapped controller's output unchanged and, from its latent, computes the step's scores;
    the hook keeps them for the envs whose episode the step belongs to.

    Args:
        controller: the controller to fly (its context latent must be the encoder latent the head reads).
        head: ``latent (B, D) -> logits (B, 6)``; default :func:`attack_head` of ``controller``.
        block: score the rows in consecutive blocks of this many (the cells of a batch flown together, so each
            cell's scores are computed exactly as when it flies alone: the softmax's float64 rounding depends on
            a row's place in its call); None: all rows in one call.
    """

    def __init__(self, controller: Controller, head: nn.Module | None = None, block: int | None = None) -> None:
        self.controller = controller
        self.head = (head if head is not None else attack_head(controller)).eval()
        self._head_rows = RowFunction(self.head, self.head)
        self.block = block
        self._rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._live: np.ndarray | None = None

    @property
    def defence(self) -> Defence | None:
        """The wrapped controller's defence."""
        return self.controller.defence

    def reset(self, mask: np.ndarray) -> None:
        """The wrapped controller's reset."""
        self.controller.reset(mask)

    def begin(self, episodes: int) -> None:
        """Forget what was recorded: the next step is step 0 of ``episodes`` new episodes."""
        self._rows, self._pending, self._live = [], None, np.ones(episodes, dtype=bool)

    @torch.no_grad()
    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """The wrapped controller's output, unchanged; its latent's attack scores are kept for this step."""
        out = self.controller.act(obs, privileged)
        latent = out.context.latent
        if not isinstance(latent, torch.Tensor) or latent.ndim != 2:
            raise ConfigError(f"DetectionRecorder: {type(self.controller).__name__} gave no (N, D) latent tensor "
                              "in its context; the attack head reads one")
        n = latent.shape[0]
        block = n if self.block is None else self.block
        probs = torch.cat([self._probs(latent[s:s + block].float()) for s in range(0, n, block)])
        self._pending = ((1.0 - probs[:, 0]).clamp(0.0, 1.0).numpy(), probs.argmax(-1).numpy())
        return out

    def __call__(self, step: int, obs: np.ndarray, info: dict[str, Any], recording: np.ndarray) -> None:
        """The evaluator's ``on_step``: keep this step's scores for the episodes it belongs to."""
        if self._pending is None or self._live is None:
            raise RuntimeError("DetectionRecorder: on_step before begin() and act(); use evaluate_detection")
        if step != len(self._rows):
            raise RuntimeError(f"DetectionRecorder: step {step} after {len(self._rows)} recorded steps")
        live = self._live  # the envs whose episode this step belongs to (its last step included)
        score, predicted = self._pending
        active = np.asarray(info["attack_active"], dtype=bool) & live
        self._rows.append((np.where(live, score, 0.0), np.where(live, predicted, 0), active, live.copy()))
        self._pending, self._live = None, np.asarray(recording, dtype=bool) & live

    def _probs(self, latent: torch.Tensor) -> torch.Tensor:
        """The head's class probabilities ``(B, 6)`` (float64) of latents ``(B, D)``."""
        logits = invariant_rows(self._head_rows, latent, chunk=INVARIANT_CHUNK)  # (B, 6)
        if logits.shape != (latent.shape[0], NUM_ATTACK_CLASSES):
            raise ConfigError(f"DetectionRecorder: the head gave logits of shape {tuple(logits.shape)}; expected "
                              f"({latent.shape[0]}, {NUM_ATTACK_CLASSES}) (classes none, pitch, ..., multi)")
        return torch.softmax(logits.double(), dim=-1)

    def trace(self, records: Sequence[EpisodeRecord], hz: int) -> DetectionTrace:
        """The recorded steps as a :class:`DetectionTrace` (attack labels from the evaluation's ``records``)."""
        if not self._rows:
            raise RuntimeError("DetectionRecorder: nothing recorded")
        score, predicted, active, recorded = (np.stack(col, axis=1) for col in zip(*self._rows, strict=True))
        return DetectionTrace(score=score.astype(np.float32), predicted=predicted, attack_active=active,
                              recorded=recorded, attack_label=np.array([r.attack_label for r in records]), hz=hz)


def evaluate_detection(
    controller: Controller,
    env_config: EnvConfig,
    episodes: int,
    seed: int = 0,
    max_steps: int | None = None,
    head: nn.Module | None = None,
    on_step: StepHook | None = None,
) -> tuple[list[EpisodeRecord], DetectionTrace]:
    """:func:`asgard.eval.evaluate` with the attack-class head's scores recorded at every step.

    Arguments as :func:`~asgard.eval.evaluate`; ``head`` as :class:`DetectionRecorder`. The records are those
    :func:`~asgard.eval.evaluate` gives without detection (the same flight).
    """
    (records, trace), = evaluate_cells_detection(controller, [env_config], episodes, seed, max_steps, head,
                                                 None if on_step is None else [on_step])
    return records, trace


def evaluate_cells_detection(
    controller: Controller,
    env_configs: Sequence[EnvConfig],
    episodes: int,
    seed: int = 0,
    max_steps: int | None = None,
    head: nn.Module | None = None,
    on_step: Sequence[StepHook | None] | None = None,
) -> list[tuple[list[EpisodeRecord], DetectionTrace]]:
    """:func:`asgard.eval.evaluate_cells` (several cells of one controller as one batch) with the attack-class
    head's scores recorded at every step: per cell, its records (those it gives alone) and its trace, that of
    :func:`evaluate_detection` of the cell alone, bitwise (the head scores each cell's rows in a call of their own,
    and the batch's steps after the cell's last episode ended are cut off)."""
    cells = len(env_configs)
    hooks = list(on_step) if on_step is not None else [None] * cells
    if len(hooks) != cells:
        raise ConfigError(f"evaluate_cells_detection: {len(hooks)} on_step hooks for {cells} cells; give one per cell")
    recorder = DetectionRecorder(controller, head, block=episodes)
    recorder.begin(cells * episodes)
    flown = evaluate_cells(recorder, env_configs, episodes, seed, max_steps, hooks, on_batch_step=recorder)
    whole = recorder.trace([r for records in flown for r in records], env_configs[0].sim.ctrl_hz)
    out = []
    for g, records in enumerate(flown):
        rows = slice(g * episodes, (g + 1) * episodes)
        steps = int(np.flatnonzero(whole.recorded[rows].any(axis=0)).max()) + 1
        out.append((records, DetectionTrace(score=whole.score[rows, :steps], predicted=whole.predicted[rows, :steps],
                                            attack_active=whole.attack_active[rows, :steps],
                                            recorded=whole.recorded[rows, :steps],
                                            attack_label=whole.attack_label[rows], hz=whole.hz)))
    return out
