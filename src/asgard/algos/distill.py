"""On-policy distillation of the student encoder (and the ASGARD student monitor) from a frozen teacher.

DAgger / RMA style (paper, Student Phase; Lee et al. 2020): the *student's own* pipeline drives the simulator,
student encoder (one recurrent step per control step, its state carried across rollouts and zeroed where an
episode ends) -> frozen policy -> [the env's attack point] -> student monitor (ASGARD) or nothing (ARMOR),
while the frozen teacher labels every visited state from the privileged observation it alone may read.
Per env step (:meth:`Distillation.act`, :meth:`Distillation.process_env_step`) the rollout stores

* the student's input: the history entry ``[o_t, a'_{t-1}]``, the current input, whether the episode ended at
  the step, and once per rollout each env's student state ``(h, c)`` at its first step;
* the teacher's labels: its latent ``l_bar = E_t(o_t, x_t)`` and its policy's mean action ``pi(l_bar)``;
* the student's clean action ``a_s = clip(pi(l))`` and the attack class y_t of the step;
* whatever a method's :class:`DistillHook` adds: the ASGARD student monitor
  (:class:`asgard.methods.student_monitor.StudentMonitorHook`) stores the action its monitor received,
  ``a'_s = a_s + b_t``, and the teacher monitor's output for that same received action,
  ``M_t(l_bar, a'_s, F(l_bar))``; it is the rollouts' defence after the env's attack point.

:meth:`Distillation.update` then runs a few epochs of minibatch updates over the stored sequences (truncated BPTT,
:meth:`~asgard.nets.student.StudentEncoder.forward_sequences`: a minibatch is a group of envs with all the steps
of each, every env's rollout split at its episode ends and run from its stored initial state; gradients reach
back at most ``DistillConfig.n_steps`` steps) on

    L = w_feat ||z - l_bar||^2 + w_act ||pi(l) - pi(l_bar)||^2 + w_attack CE(y_hat, y) + w_kl KL(q(l) || N(0, I))
        + the hooks' weighted terms

(squared errors are means over rows and dims; l is the student's mean latent, the deployed one, and z its
reparameterised sample, see ``DistillConfig.sample_latent``). L_feat, L_act, L_attack and KL train the student
encoder (L_act through the frozen policy); a hook's terms train its own modules (the ASGARD student monitor's
two losses train the student monitor only). Frozen and never in the optimiser: the teacher encoder, the policy
(actor), the teacher's observation normaliser and whatever else the teacher has (F, the teacher monitor); they
run in eval mode with ``requires_grad`` off, so their weights stay bit-identical.

A :class:`Distillation` refuses to exist without a teacher (``ConfigError``). It implements the
:class:`~asgard.algos.protocol.OnPolicyAlgorithm` protocol, so the shared
:class:`~asgard.runner.OnPolicyRunner` gives it the run directory, metrics, checkpoints and exact resume.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (the usual alias)
from torch import nn

from asgard.algos.distill_config import DistillConfig
from asgard.algos.distill_storage import DistillData, DistillRollout, DistillStorage
from asgard.algos.state import (
    load_module_tensors,
    load_optimizer_tensors,
    module_tensors,
    optimizer_tensors,
)
from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput
from asgard.errors import ConfigError
from asgard.layout import OBS
from asgard.nets.encoder import check_positive_int, gaussian_kl
from asgard.nets.student import StudentEncoder, StudentMemory, StudentOutput
from asgard.threat import ThreatModel

if TYPE_CHECKING:
    from asgard.nets import ActorCritic, ExpectedStateHead, Monitor

__all__ = ["DistillConfig", "DistillData", "DistillHook", "DistillRollout", "Distillation", "FrozenTeacher",
           "teacher_fingerprint"]


@dataclass
class FrozenTeacher:
    """The parts of a trained teacher that distillation reads; frozen by :class:`Distillation`."""

    model: ActorCritic
    """The teacher's actor-critic: its ``actor_features`` is the teacher encoder, ``actor`` the policy pi,
    ``obs_normalizer``/``priv_normalizer`` the input statistics."""
    head: ExpectedStateHead | None = None
    """The expected-state head F (ASGARD teachers)."""
    monitor: Monitor | None = None
    """The teacher monitor M_t (ASGARD teachers)."""

    def modules(self) -> dict[str, nn.Module]:
        """The present modules by name."""
        out: dict[str, nn.Module] = {"model": self.model}
        if self.head is not None:
            out["head"] = self.head
        if self.monitor is not None:
            out["monitor"] = self.monitor
        return out


def teacher_fingerprint(teacher: FrozenTeacher) -> str:
    """SHA-256 over every tensor of the teacher (names, dtypes, shapes, bytes): changes iff a weight changes."""
    h = hashlib.sha256()
    for name, module in teacher.modules().items():
        for key, t in sorted(module.state_dict().items()):
            arr = t.detach().cpu().contiguous().numpy()
            h.update(f"{name}.{key}:{arr.dtype}:{arr.shape}".encode())
            h.update(arr.tobytes())
    return h.hexdigest()


def as_tensor(x: Any, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``x`` (NumPy or torch) as a tensor of ``dtype``."""
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.from_numpy(np.ascontiguousarray(x)).to(dtype)


class DistillHook(Protocol):
    """A method's part of distillation beside the student encoder's losses, e.g. the ASGARD student monitor
    (:class:`asgard.methods.student_monitor.StudentMonitorHook`). :class:`Distillation` calls it at each step of
    the rollout and on each minibatch; it owns its modules, its rollout fields and its loss terms."""

    defence: Defence | None
    """The defence the rollouts run after the env's attack point (None: none)."""

    def fields(self) -> dict[str, tuple[tuple[int, ...], torch.dtype]]:
        """Rollout fields it stores, name -> (per-row shape, dtype)."""
        ...

    def modules(self) -> dict[str, nn.Module]:
        """Modules it trains, by checkpoint prefix (``<name>/``); each is its own gradient-clipping group."""
        ...

    def weights(self) -> dict[str, float]:
        """The weight of each loss term :meth:`losses` returns."""
        ...

    def on_act(self, teacher_obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """Fields to store at this step's act, given the observation normalised as the teacher reads it."""
        ...

    def on_env_step(self, row: DistillData, info: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        """Fields to store once the env answered (``row``: this step's stored fields so far)."""
        ...

    def losses(self, batch: DistillData, out: StudentOutput) -> dict[str, torch.Tensor]:
        """Its unweighted loss terms on a minibatch: ``batch`` the minibatch's rollout fields flat ``(M, ...)`` and
        ``out`` the student encoder's output on it, row for row (:meth:`DistillRollout.flat`)."""
        ...

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Tensors beside its modules' weights that a checkpoint must keep (e.g. a generator's state)."""
        ...

    def load_state_tensors(self, tensors: Mapping[str, torch.Tensor], source: str) -> None:
        """Restore :meth:`state_tensors` output."""
        ...


class Distillation:
    """On-policy student distillation (see the module docstring); an :class:`OnPolicyAlgorithm`.

    Args:
        teacher: the frozen teacher (required: distillation without a teacher is refused).
        student: the student encoder to train (its input statistics already set).
        cfg: hyper-parameters.
        num_envs: parallel envs N of the rollout.
        hooks: the method's parts beside the encoder (ASGARD: the student monitor; ARMOR: none).
        threat: the rollouts' threat model; it decides which action the student's history records
            (:meth:`asgard.threat.ThreatModel.history_action`; default ``paper``: the received one).
    """

    def __init__(
        self,
        teacher: FrozenTeacher | None,
        student: StudentEncoder,
        cfg: DistillConfig | None = None,
        *,
        num_envs: int,
        hooks: Sequence[DistillHook] = (),
        threat: ThreatModel | None = None,
    ) -> None:
        if teacher is None or getattr(teacher, "model", None) is None:
            raise ConfigError("Distillation needs a trained teacher to label the student's states; none was given "
                              "(load one with asgard.methods.student.load_teacher)")
        latent = teacher.model.actor_features.out_dim
        if student.out_dim != latent:
            raise ConfigError(f"Distillation: the student latent has {student.out_dim} dims but the teacher's has "
                              f"{latent}; set StudentEncoderConfig.latent_dim={latent}")
        self.cfg = cfg or DistillConfig()
        self.teacher, self.student = teacher, student
        self.threat = threat or ThreatModel()
        """The rollouts' threat model (which action the student's history records)."""
        self.hooks = list(hooks)
        """The method's parts beside the encoder (:class:`DistillHook`)."""
        defences = [h.defence for h in self.hooks if h.defence is not None]
        if len(defences) > 1:
            raise ConfigError(f"Distillation: {len(defences)} hooks bring a defence; a rollout has one action path")
        self.defence: Defence | None = defences[0] if defences else None
        """The defence after the env's attack point during the rollouts (a hook's; None: none)."""
        self.num_envs = check_positive_int("Distillation.num_envs", num_envs)
        for module in teacher.modules().values():
            module.requires_grad_(False)
            module.eval()
        self.fingerprint = teacher_fingerprint(teacher)
        if self.cfg.num_minibatches > self.num_envs:
            raise ConfigError(f"DistillConfig.num_minibatches={self.cfg.num_minibatches} exceeds num_envs="
                              f"{self.num_envs}: a minibatch is a group of envs; allowed: 1..{self.num_envs}")
        self.memory = StudentMemory(self.num_envs, student.cfg)
        """The student's recurrent state in the rollouts (carried across them; zeroed where episodes end)."""
        fields: dict[str, tuple[tuple[int, ...], torch.dtype]] = {}
        for hook in self.hooks:
            fields.update(hook.fields())
        self.storage = DistillStorage(self.cfg.n_steps, self.num_envs, student.cfg, latent, fields)
        self._groups: list[list[nn.Parameter]] = [list(student.parameters())]
        self._groups += [list(m.parameters()) for h in self.hooks for m in h.modules().values()]
        self.optimizer = torch.optim.Adam([p for g in self._groups for p in g], lr=self.cfg.lr, eps=self.cfg.adam_eps)
        self.progress = 0.0
        self.n_updates = 0
        self._training = True
        self._acted = False

    # ---- protocol basics ----
    @property
    def num_steps(self) -> int:
        """Rollout length per env, steps (the BPTT length)."""
        return self.cfg.n_steps

    @property
    def learning_rate(self) -> float:
        """Learning rate the next update will use (``DistillConfig.lr_schedule``)."""
        return self.cfg.lr_schedule.rate(self.cfg.lr, self.progress)

    def set_progress(self, progress: float) -> None:
        """Fraction of training done before the next update, in [0, 1] (it sets a ``linear`` learning rate)."""
        if not 0.0 <= progress <= 1.0:
            raise ConfigError(f"Distillation.set_progress: progress={progress} must lie in [0, 1]")
        self.progress = float(progress)

    def train_mode(self) -> None:
        """Student modules in train mode (the teacher stays in eval mode)."""
        self._training = True
        self.student.train()
        for m in self._hook_modules().values():
            m.train()

    def eval_mode(self) -> None:
        """Student modules in eval mode."""
        self._training = False
        self.student.eval()
        for m in self._hook_modules().values():
            m.eval()

    def _hook_modules(self) -> dict[str, nn.Module]:
        return {name: m for h in self.hooks for name, m in h.modules().items()}

    # ---- collection ----
    @torch.no_grad()
    def act(self, obs: torch.Tensor, privileged: torch.Tensor) -> PolicyOutput:
        """The student's clean action ``(N, 4)`` for raw ``obs (N, 20)`` and its latent as the defence's context;
        the teacher labels the state from ``x_t``."""
        obs = as_tensor(obs)
        priv = as_tensor(privileged)
        if self.storage.step == 0:
            self.storage.begin(self.memory.hidden)  # the state this rollout's sequences start from
        entry = self.memory.entry(OBS.get(obs, "state"))
        current = obs[:, OBS["state"].stop:]  # the observation after o_t (asgard.layout.CURRENT)
        out, self.memory.hidden = self.student.step(entry, current, self.memory.hidden)
        model = self.teacher.model
        action = model.bound(model.actor(out.mu))  # (N, 4) deterministic student action
        obs_n, priv_n = model.normalize(obs, priv)  # statistics frozen (no update)
        l_bar = model.actor_features(obs_n, priv_n)  # (N, D)
        t_mean = model.actor(l_bar)  # (N, 4)
        self.storage.write(entry=entry, current=current,
                           teacher_latent=l_bar, teacher_mean=t_mean, clean_action=action)
        for hook in self.hooks:
            self.storage.write(**hook.on_act(obs_n))
        self._acted = True
        return PolicyOutput(action.numpy(), DefenceContext(obs=obs.numpy(), latent=out.mu))

    @torch.no_grad()
    def process_env_step(self, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]) -> None:
        """Store the step's attack label, its episode ends (and the hooks' fields); record the received action;
        zero the student state (and the defence's) of the finished envs."""
        if not self._acted:
            raise RuntimeError("Distillation.process_env_step called before act()")
        done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        self.storage.write(label=as_tensor(info["attack_label"], torch.int64), done=torch.from_numpy(done))
        for hook in self.hooks:
            self.storage.write(**hook.on_env_step(self.storage.row(), info))
        self.storage.advance()
        # the history's action: what the monitor received (nets.student), or under blind-monitor the policy's own
        self.memory.record_received(self.threat.history_action(np.asarray(info["clean_action"]),
                                                               np.asarray(info["received_action"])))
        if done.any():
            self.memory.reset(done)
            if self.defence is not None:
                self.defence.reset(done)
        self._acted = False

    def compute_returns(self, last_obs: torch.Tensor, last_privileged: torch.Tensor) -> None:
        """Nothing to bootstrap: distillation is supervised."""

    # ---- optimisation ----
    def student_output(self, rollout: DistillRollout) -> StudentOutput:
        """The student's output at every stored step, flat ``(T * n, ...)`` as :meth:`DistillRollout.flat` (truncated
        BPTT from the stored initial states)."""
        s = rollout.steps
        return self.student.forward_sequences(s["entry"], s["current"], rollout.hidden, s["done"])

    def loss_terms(self, rollout: DistillRollout) -> dict[str, torch.Tensor]:
        """Unweighted loss terms (``feat``, ``act``, ``attack_ce``, ``kl``, then the hooks' terms) and ``diag/``
        terms (``diag/feat_mu``: L_feat of the mean latent, the one deployed) on a rollout (or a group of its envs)."""
        out = self.student_output(rollout)
        batch = rollout.flat()
        actor = self.teacher.model.actor
        z = out.mu
        if self.cfg.sample_latent:
            z = out.mu + torch.randn_like(out.mu) * torch.exp(0.5 * out.logvar)  # global generator (seeded)
        terms = {
            "feat": F.mse_loss(z, batch["teacher_latent"]),
            "act": F.mse_loss(actor(out.mu), batch["teacher_mean"]),
            "attack_ce": F.cross_entropy(out.class_logits, batch["label"]),
            "kl": gaussian_kl(out.mu, out.logvar).mean(),
        }
        for hook in self.hooks:
            terms.update(hook.losses(batch, out))
        with torch.no_grad():
            terms["diag/feat_mu"] = F.mse_loss(out.mu, batch["teacher_latent"])
            terms["diag/attack_acc"] = (out.class_logits.argmax(-1) == batch["label"]).float().mean()
            terms["diag/latent_std"] = torch.exp(0.5 * out.logvar).mean()
        return terms

    def _weighted(self, terms: Mapping[str, torch.Tensor]) -> torch.Tensor:
        c = self.cfg
        w = {"feat": c.feat_weight, "act": c.act_weight, "attack_ce": c.attack_weight, "kl": c.kl_weight}
        for hook in self.hooks:
            w.update(hook.weights())
        return sum((w[k] * v for k, v in terms.items() if k in w), torch.zeros(()))

    @torch.no_grad()
    def evaluate(self, data: DistillRollout) -> dict[str, float]:
        """The loss terms on ``data`` without updating anything (unweighted, plus ``total``)."""
        terms = self.loss_terms(data)
        out = {k: float(v) for k, v in terms.items()}
        out["total"] = float(self._weighted(terms))
        return out

    def fit(self, data: DistillRollout) -> dict[str, float]:
        """``n_epochs`` passes of minibatch updates over ``data``; returns the averaged metrics.

        A minibatch is a group of ``ceil(n / num_minibatches)`` envs (a fresh random partition every epoch) with all
        their steps.

        Metric names: ``loss/<term>`` unweighted means, ``loss/total`` the weighted sum that was optimised,
        ``diag/...`` diagnostics, ``train/...`` bookkeeping.
        """
        cfg = self.cfg
        n = data.num_envs
        m = data.num_steps * n
        sums: dict[str, float] = {}
        steps = 0
        lr = self.learning_rate
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        if m > 0:
            size = math.ceil(n / cfg.num_minibatches)
            for _ in range(cfg.n_epochs):
                for idx in torch.randperm(n).split(size):
                    terms = self.loss_terms(data.envs(idx))
                    loss = self._weighted(terms)
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    if cfg.max_grad_norm is not None:
                        for params in self._groups:
                            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                    self.optimizer.step()
                    steps += 1
                    for k, v in terms.items():
                        key = k if k.startswith("diag/") else f"loss/{k}"
                        sums[key] = sums.get(key, 0.0) + float(v.detach())
                    sums["loss/total"] = sums.get("loss/total", 0.0) + float(loss.detach())
        metrics = {k: v / max(steps, 1) for k, v in sums.items()}
        if m > 0:
            with torch.no_grad():
                s = data.steps
                gap = (s["clean_action"] - self.teacher.model.bound(s["teacher_mean"])).abs().mean()
                metrics["diag/rollout_action_gap"] = float(gap)
                metrics["diag/attacked_fraction"] = float((s["label"] > 0).float().mean())
        metrics.update({"train/lr": lr, "train/grad_steps": float(steps), "train/samples": float(m)})
        return metrics

    def update(self) -> dict[str, float]:
        """Fit on the collected rollout, then clear it."""
        metrics = self.fit(self.storage.rollout())
        self.storage.clear()
        self.n_updates += 1
        return metrics

    # ---- state ----
    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Student weights (``student/``, the hooks' modules under their names, e.g. ``monitor/``), optimiser,
        the student's recurrent state in the rollouts (``memory/``: h, c, prev_received, for an exact resume) and,
        so a run can be deployed without its teacher, the frozen policy and F (``frozen/``)."""
        tensors = module_tensors(self.student, "student/")
        for name, module in self._hook_modules().items():
            tensors.update(module_tensors(module, f"{name}/"))
        tensors.update(module_tensors(self.teacher.model.actor, "frozen/actor/"))
        if self.teacher.head is not None:
            tensors.update(module_tensors(self.teacher.head, "frozen/head/"))
        tensors.update(self.memory.tensors("memory/"))
        for hook in self.hooks:
            tensors.update(hook.state_tensors())
        opt_tensors, opt_meta = optimizer_tensors(self.optimizer, "optim/")
        tensors.update(opt_tensors)
        meta = {"optimizer": opt_meta, "n_updates": self.n_updates, "progress": self.progress,
                "teacher_sha256": self.fingerprint}
        return tensors, meta

    def load(self, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any], source: str = "checkpoint") -> None:
        """Restore :meth:`save` output; refuses a checkpoint distilled from other teacher weights."""
        if meta.get("teacher_sha256") != self.fingerprint:
            raise ConfigError(f"{source}: the student was distilled from a teacher whose weights differ from the "
                              "loaded teacher's (teacher run changed since?)")
        load_module_tensors(self.student, tensors, "student/", source)
        for name, module in self._hook_modules().items():
            load_module_tensors(module, tensors, f"{name}/", source)
        self.memory.load(tensors, "memory/", source)
        for hook in self.hooks:
            hook.load_state_tensors(tensors, source)
        if "optimizer" not in meta:
            raise ConfigError(f"{source}: metadata has no 'optimizer' entry")
        load_optimizer_tensors(self.optimizer, tensors, meta["optimizer"], "optim/", source)
        self.n_updates = int(meta.get("n_updates", 0))
        self.progress = float(meta.get("progress", 0.0))
