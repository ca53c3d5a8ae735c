"""The onboard pipeline: student encoder -> policy -> [attack point] -> student monitor, as one deployable object.

Per control step of one drone (:meth:`OnboardController.step`), the action path of :mod:`asgard.defences.protocol`:

1. the new history entry ``[o_t, a'_{t-1}]`` is formed (``a'_{t-1}`` is the action the monitor received on the
   previous step; 0 after :meth:`reset`);
2. the student encoder advances its LSTM state by that one entry and reads ``[g_t - p_t, a_{t-1}, final]``
   (target relative to the drone, the policy's previous clean action, the final-target flag): the latent l_t;
3. the policy gives its clean action ``a_t = clip(pi(l_t), -1, 1)``;
4. the attack point: by default nothing (``a'_t = a_t``); ``bias=`` adds a bias, ``attack=`` calls any
   function ``a_t -> a'_t`` (to test the defence);
5. the defence turns the received action into the executed one: ASGARD's student monitor
   ``M_s(l_t, a'_t, F(l_t))`` (:class:`~asgard.defences.monitor.MonitorDefence`), ARMOR none (``a'_t`` executes),
   or any :class:`~asgard.defences.Defence` given to the controller.

Inputs of :meth:`OnboardController.step`, matching the env's observation layout (:data:`asgard.layout.OBS`):
``state`` is the 12-d physical state o_t ``[x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz]`` (world frame;
m, rad, m/s, rad/s) and ``target_rel`` the current target waypoint minus the drone's position ``g_t - p_t`` (m);
:meth:`OnboardController.step_towards` takes the target position instead. The previous clean action, the
previous received action and the LSTM state are kept inside.

:class:`OnboardBatchController` is the same pipeline for N drones behind the evaluator's
:class:`~asgard.eval.evaluate.Controller` protocol (``reset(mask)``, ``act(obs) -> PolicyOutput``, ``defence``);
``asgard.eval.evaluate`` then evaluates "ASGARD" and "ARMOR" as deployed, and :class:`OnboardController` is a batch
of one of it, so the evaluator, ``asgard fly`` and the single-drone step run one code path. The networks run
through :func:`~asgard.nets.invariant.invariant_rows` (fixed-size row chunks): one drone alone and the same drone
inside any batch compute bitwise the same actions. The env's attack
point sits between ``act`` and the defence; the controller records the received action as the next history
entry's action (:meth:`OnboardBatchController.observe_received`, called by its defence wrapper).

One artifact, no pickle: ``onboard.safetensors`` (student encoder with its input statistics, actor, F,
student monitor) + ``onboard.json`` (the :class:`OnboardSpec`, its source, a SHA-256 of the tensors);
:meth:`OnboardController.save` / :meth:`OnboardController.load`; :meth:`OnboardController.from_run` builds it
from a student run's latest checkpoint (which carries the frozen policy and F, so the teacher is not needed).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import numpy as np
import torch
from torch import nn

from asgard.algos.state import load_module_tensors, module_tensors
from asgard.defences.blind import BlindMonitorDefence
from asgard.defences.monitor import MonitorDefence
from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput, apply_defence, take_defence_rows
from asgard.deploy.pipeline import ONBOARD_KIND, ONBOARD_STEM, OnboardPipeline, OnboardSpec
from asgard.errors import ConfigError, check_array
from asgard.layout import OBS
from asgard.nets import StudentMemory
from asgard.nets.invariant import INVARIANT_CHUNK, RowFunction, invariant_rows
from asgard.nets.monitor import STATE_DIM
from asgard.runner.checkpoint import read_checkpoint, write_checkpoint
from asgard.threat import ThreatModel
from asgard.utils.config import from_plain, to_plain

__all__ = [
    "ONBOARD_KIND",
    "OnboardBatchController",
    "OnboardController",
    "OnboardPipeline",
    "OnboardSpec",
    "StepRecord",
    "load_onboard",
]


class StepRecord(NamedTuple):
    """What the onboard controller did at its last step (one drone)."""

    clean_action: np.ndarray
    """``(4,)`` the policy's clean action a_t."""
    received_action: np.ndarray
    """``(4,)`` after the attack point a'_t."""
    executed_action: np.ndarray
    """``(4,)`` what went to the actuators."""
    latent: np.ndarray
    """``(15,)`` the student latent l_t."""
    attack_probs: np.ndarray
    """``(6,)`` the encoder's attack-class probabilities (none, pitch, roll, thrust, gain, multi)."""


def one_drone_obs(where: str, state: np.ndarray, target_rel: np.ndarray, prev_action: np.ndarray,
                  final: bool) -> np.ndarray:
    """The env's observation ``(1, 20)`` float32 (:data:`asgard.layout.OBS`) of one drone's step inputs, checked."""
    s = check_array(f"{where}: state", state, (STATE_DIM,))
    g = check_array(f"{where}: target_rel", target_rel, (3,))
    return OBS.pack(state=s[None], target_rel=g[None], prev_action=prev_action[None],
                    final=np.array([float(bool(final))]))


def attack_point(where: str, bias: np.ndarray | None = None, attack: Callable[[np.ndarray], np.ndarray] | None = None
                 ) -> Callable[[np.ndarray], np.ndarray]:
    """One drone's attack point, checked before the step runs: clean action ``(4,)`` -> received action ``(4,)``,
    ``attack(clean)``, ``clean + bias``, or ``clean`` (no attack)."""
    if bias is not None and attack is not None:
        raise ConfigError(f"{where}: give bias= or attack=, not both")
    if attack is not None:
        return lambda clean: check_array("attack(action) output", attack(clean.copy()), (4,))
    if bias is not None:
        b = check_array(f"{where}: bias", bias, (4,))
        return lambda clean: clean + b
    return lambda clean: clean.copy()


class OnboardArtifact:
    """What every one-drone onboard controller shares: its size, its artifact (``save`` / ``load``) and
    ``step_towards``. A subclass has ``pipeline``, ``spec``, ``source`` and ``step``, and names its artifact's
    ``KIND`` and the ``PIPELINE`` class (built from its ``SPEC`` class); it is constructed as
    ``cls(pipeline, source=...)``."""

    KIND: ClassVar[str]
    """Value of the artifact's ``kind`` field."""
    PIPELINE: ClassVar[type[nn.Module]]
    """The pipeline class (constructed from a ``SPEC``)."""
    SPEC: ClassVar[type]
    """The spec dataclass saved in the artifact's JSON."""
    pipeline: nn.Module
    spec: Any
    source: str

    def step(self, state: np.ndarray, target_rel: np.ndarray, **kwargs: Any) -> np.ndarray:
        """The executed action ``(4,)`` of one control step (the subclass's)."""
        raise NotImplementedError

    def step_towards(self, state: np.ndarray, target: np.ndarray, **kwargs: Any) -> np.ndarray:
        """:meth:`step` with the target *position* ``(3,)`` (m, world frame) instead of the relative target."""
        where = f"{type(self).__name__}.step_towards"
        s = check_array(f"{where}: state", state, (STATE_DIM,))
        return self.step(s, check_array(f"{where}: target", target, (3,)) - s[:3], **kwargs)

    # ---- size ----
    @property
    def num_parameters(self) -> int:
        """Learned parameters of the onboard networks."""
        return sum(p.numel() for p in self.pipeline.parameters())

    @property
    def weight_bytes(self) -> int:
        """Bytes of every saved tensor (parameters and input statistics)."""
        return sum(t.numel() * t.element_size() for t in self.pipeline.state_dict().values())

    # ---- artifact ----
    def save(self, path: Path | str) -> Path:
        """Write the artifact into the folder ``path`` (``onboard.safetensors`` + ``onboard.json``); returns the
        JSON's path."""
        meta = {
            "kind": self.KIND,
            "spec": to_plain(self.spec),
            "source": self.source,
            "num_parameters": self.num_parameters,
            "weight_bytes": self.weight_bytes,
            "inputs": {"state": "(12,) o_t: x, y, z (m), roll, pitch, yaw (rad), vx, vy, vz (m/s), wx, wy, wz "
                                "(rad/s)", "target_rel": "(3,) target waypoint - position, m"},
            "output": "(4,) executed action [pitch, roll, thrust, gain]",
        }
        return write_checkpoint(artifact_json(Path(path)).with_suffix(""), module_tensors(self.pipeline, ""), meta)

    @classmethod
    def load(cls, path: Path | str) -> Any:
        """Load an artifact written by :meth:`save` (its folder, or either file's path)."""
        json_path = artifact_json(Path(path))
        tensors, meta = read_checkpoint(json_path)
        if meta.get("kind") != cls.KIND:
            raise ConfigError(f"{json_path} is not an artifact of kind {cls.KIND!r} (kind {meta.get('kind')!r})")
        pipeline = cls.PIPELINE(from_plain(cls.SPEC, meta["spec"]))
        load_module_tensors(pipeline, tensors, "", str(json_path))
        return cls(pipeline, source=str(meta.get("source", "")))


def _frozen(pipeline: OnboardPipeline) -> OnboardPipeline:
    pipeline.eval()
    pipeline.requires_grad_(False)
    return pipeline


def artifact_json(path: Path) -> Path:
    """The JSON file of the artifact at ``path`` (its folder, or either of its files)."""
    path = Path(path)
    if path.suffix in (".json", ".safetensors"):
        return path.with_suffix(".json")
    return path / f"{ONBOARD_STEM}.json"


class OnboardController(OnboardArtifact):
    """The deployed pipeline for one drone, with its recurrent state and previous actions inside (see module
    docstring).

    A batch of one of :class:`OnboardBatchController`: the single-drone step and the evaluator fly one function.

    Args:
        pipeline: the networks (frozen here).
        source: where they came from (recorded in saved artifacts).
        defence: the defence after the attack point (default: the pipeline's own, the student monitor for
            ASGARD and none for ARMOR).
        threat: the threat model it flies under (:mod:`asgard.threat`; default: the spec's, the one it was
            distilled under): what its history and its previous command record, and what the defence may read.
    """

    KIND = ONBOARD_KIND
    PIPELINE = OnboardPipeline
    SPEC = OnboardSpec

    def __init__(self, pipeline: OnboardPipeline, source: str = "", defence: Defence | None = None,
                 threat: ThreatModel | None = None) -> None:
        self.pipeline = _frozen(pipeline)
        self.spec = pipeline.spec
        self.source = source
        self._defence = defence
        self._batch = OnboardBatchController(self.pipeline, defence=defence, threat=threat)
        self.last: StepRecord | None = None
        """The last step's actions, latent and attack-class probabilities (None after :meth:`reset`)."""
        self.reset()

    # ---- control ----
    @property
    def defence(self) -> Defence | None:
        """The defence after the attack point (None: the received action executes)."""
        return self._batch.inner_defence

    @property
    def memory(self) -> StudentMemory:
        """The student's recurrent state: ``h``, ``c`` ``(1, layers, hidden)`` and ``prev_received`` ``(1, 4)`` (the
        action received on the previous step, the next entry's action)."""
        assert self._batch.memory is not None
        return self._batch.memory

    def reset(self) -> None:
        """Forget the episode: zero recurrent state, zero previous actions."""
        self._batch.reset(np.ones(1, dtype=bool))
        self.prev_action = np.zeros(4)
        self.last = None

    @torch.no_grad()
    def step(
        self,
        state: np.ndarray,
        target_rel: np.ndarray,
        *,
        final: bool = False,
        bias: np.ndarray | None = None,
        attack: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> np.ndarray:
        """The executed action ``(4,)`` [pitch, roll, thrust, gain] for this control step.

        Args:
            state: ``(12,)`` physical state o_t (m, rad, m/s, rad/s).
            target_rel: ``(3,)`` target waypoint minus position, m.
            final: the target is the mission's last waypoint (reach it within the success radius and stop).
            bias: optional ``(4,)`` attack bias added to the clean action at the attack point.
            attack: optional function clean action ``(4,)`` -> received action ``(4,)`` (instead of ``bias``).
        """
        obs = one_drone_obs("OnboardController.step", state, target_rel, self.prev_action, final)
        receive = attack_point("OnboardController.step", bias, attack)
        out = self._batch.act(obs)
        clean = out.clean[0]
        received = receive(clean)
        threat = self._batch.threat
        executed = self._batch.execute(received[None], threat.defence_context(out.context))[0]
        self.prev_action = threat.observed_prev_action(clean, np.asarray(received, dtype=np.float64))
        logits = self.pipeline.encoder.classifier(out.context.latent)
        self.last = StepRecord(
            clean_action=clean.copy(),
            received_action=np.asarray(received, dtype=np.float64),
            executed_action=executed.copy(),
            latent=out.context.latent[0].numpy().copy(),
            attack_probs=torch.softmax(logits[0], -1).numpy(),
        )
        return executed.copy()

    def batched(self) -> OnboardBatchController:
        """The same networks (and a copy of a defence given to this controller, and its threat model) behind the
        evaluator's batched Controller protocol."""
        defence = None if self._defence is None else copy.deepcopy(self._defence)
        return OnboardBatchController(self.pipeline, defence=defence, threat=self._batch.threat)

    @classmethod
    def from_run(cls, run_dir: Path | str) -> OnboardController:
        """The deployed pipeline of a student run's latest checkpoint."""
        from asgard.methods.policy import checkpoint_of
        from asgard.methods.student import load_student_config
        from asgard.methods.training import TrainConfig

        run_dir = Path(run_dir)
        scfg = load_student_config(run_dir)
        teacher = from_plain(TrainConfig, json.loads((run_dir / "config.json").read_text())["teacher"]["train"])
        asgard = scfg.method == "asgard-student" and not scfg.threat.blind
        spec = OnboardSpec(
            method=scfg.method,
            encoder=scfg.encoder,
            actor_hidden=teacher.model.actor_hidden,
            actor_activation=teacher.model.activation,
            expected_state=teacher.teacher.expected_state if asgard else None,
            monitor=teacher.teacher.monitor if asgard else None,
            threat=scfg.threat,
            blind_monitor=scfg.blind_monitor if scfg.method == "asgard-student" and scfg.threat.blind else None,
        )
        ckpt = checkpoint_of(run_dir)
        tensors, _ = read_checkpoint(ckpt)
        pipeline = OnboardPipeline(spec)
        parts: list[tuple[nn.Module | None, str]] = [
            (pipeline.encoder, "student/"), (pipeline.actor, "frozen/actor/"), (pipeline.head, "frozen/head/"),
            (pipeline.monitor, "monitor/"), (pipeline.blind_monitor, "blind_monitor/"),
        ]
        for module, prefix in parts:
            if module is not None:
                load_module_tensors(module, tensors, prefix, str(ckpt))
        return cls(pipeline, source=str(ckpt))

    def copy(self) -> OnboardController:
        """An independent controller with the same weights and a fresh state."""
        return OnboardController(copy.deepcopy(self.pipeline), self.source)


class _RecordingDefence:
    """Wraps a batch controller's defence: records the received action (the next history entry's), then defends."""

    def __init__(self, controller: OnboardBatchController) -> None:
        self._controller = controller

    def reset(self, mask: np.ndarray) -> None:
        """New episodes: reset the wrapped defence (the controller zeroes its own recurrent state)."""
        if self._controller.inner_defence is not None:
            self._controller.inner_defence.reset(mask)

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The executed action ``(N, 4)``; the received one becomes the next history entry's action."""
        return self._controller.execute(received, context)


class OnboardBatchController:
    """The onboard pipeline for N drones as an evaluator :class:`~asgard.eval.evaluate.Controller`.

    ``act(obs)`` reads the env observation ``(N, 20)`` (:data:`asgard.layout.OBS`: o_t, then
    ``[g_t - p_t, a_{t-1}, final]``) and returns the clean action with the student latent as the context;
    ``defence`` (always set) records the received action (the next history entry's action) and turns it
    into the executed one with the inner defence (the student monitor for ASGARD; none for ARMOR). Call ``act``,
    then let the env call the defence once, every step.

    Args:
        pipeline: the networks (frozen here).
        defence: the inner defence (default: the pipeline's student monitor; None for ARMOR).
        threat: the threat model (default: the spec's, the one it was distilled under): the next history entry records
            :meth:`~asgard.threat.ThreatModel.history_action` (the received action, or under ``blind-monitor``
            without echo the clean one). Set it to the evaluation env's (``EnvConfig.threat``).
    """

    def __init__(self, pipeline: OnboardPipeline, defence: Defence | None = None,
                 threat: ThreatModel | None = None) -> None:
        self.pipeline = _frozen(pipeline)
        self._policy = RowFunction(self.pipeline.policy, self.pipeline)
        self.threat = threat or pipeline.spec.threat
        """The threat model it flies under (which action the history records)."""
        self._clean: np.ndarray | None = None  # (N, 4) the clean action of the step in flight
        p = self.pipeline
        own: Defence | None = None
        if p.head is not None and p.monitor is not None:
            own = MonitorDefence(p.head, p.monitor, chunk=INVARIANT_CHUNK)
        elif p.blind_monitor is not None:
            own = BlindMonitorDefence(p.blind_monitor, chunk=INVARIANT_CHUNK)
        self.inner_defence: Defence | None = defence if defence is not None else own
        """The defence proper (student monitor, blind monitor, a user's, or None: the received action executes)."""
        self.defence: Defence = _RecordingDefence(self)
        """What the env calls after its attack point: records the received action, then the inner defence."""
        self.memory: StudentMemory | None = None
        """The student's recurrent state of each drone (allocated by the first :meth:`reset` or :meth:`act`)."""

    def reset(self, mask: np.ndarray) -> None:
        """Zero the recurrent state of the envs in ``mask`` (N,) (allocates it for N envs on first use)."""
        mask = np.asarray(mask, dtype=bool)
        if self.memory is None or self.memory.num_envs != mask.shape[0]:
            self.memory = StudentMemory(mask.shape[0], self.pipeline.spec.encoder)
        self.memory.reset(mask)
        if self.inner_defence is not None:
            self.inner_defence.reset(mask)

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the drones ``rows`` (indices; a repeated one is copied), their recurrent state and the inner
        defence's memory, in that order (call it between steps, as the evaluator does)."""
        if self.memory is None:
            raise RuntimeError("OnboardBatchController.take_rows before reset() or act()")
        self.memory.take_rows(rows)
        self._clean = None
        take_defence_rows(self.inner_defence, rows)

    @torch.no_grad()
    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """Clean actions ``(N, 4)`` and the student latent; ``privileged`` is ignored (the student never reads x_t)."""
        obs_t = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        if self.memory is None:
            self.reset(np.ones(obs_t.shape[0], dtype=bool))
        m = self.memory
        assert m is not None
        if obs_t.shape != (m.num_envs, OBS.dim):
            raise ConfigError(f"OnboardBatchController.act: obs has shape {tuple(obs_t.shape)}; expected "
                              f"({m.num_envs}, {OBS.dim}) (asgard.layout.OBS)")
        action, out, h, c = invariant_rows(self._policy, OBS.get(obs_t, "state"), obs_t[:, OBS["state"].stop:],
                                           m.h, m.c, m.prev_received)
        m.hidden = (h, c)
        self._clean = action.numpy().astype(np.float64)
        return PolicyOutput(self._clean.copy(), DefenceContext(obs=np.asarray(obs), latent=out.mu))

    @torch.no_grad()
    def execute(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """Record the next history entry's action (``received (N, 4)``, or the clean one under ``blind-monitor``,
        :attr:`threat`) and return the executed action."""
        if self.memory is None or self._clean is None:
            raise RuntimeError("OnboardBatchController: the defence ran before act()")
        self.memory.record_received(self.threat.history_action(self._clean, np.asarray(received, dtype=np.float64)))
        return apply_defence(self.inner_defence, received, context)


def load_onboard(source: Path | str) -> Any:
    """An :class:`OnboardController` from an artifact (folder or file) or a student run directory, or Recurrent
    PPO's :class:`~asgard.deploy.recurrent.RecurrentOnboardController` from its artifact or run; ``source`` may be a
    pretrained model's name (:func:`asgard.deploy.pretrained.resolve`)."""
    from asgard.deploy.pretrained import resolve
    from asgard.deploy.recurrent import load_recurrent

    p = resolve(source)
    recurrent = load_recurrent(p)
    if recurrent is not None:
        return recurrent
    if artifact_json(p).is_file():
        return OnboardController.load(p)
    from asgard.methods.student import is_student_run

    if is_student_run(p):
        return OnboardController.from_run(p)
    raise ConfigError(f"{source} is neither an onboard artifact ({ONBOARD_STEM}.json) nor a student or recurrent-ppo "
                      "run directory")
