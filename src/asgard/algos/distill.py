"""On-policy distillation of the student encoder (and the ASGARD student monitor) from a frozen teacher.

DAgger / RMA style (paper, Student Phase; Lee et al. 2020): the *student's own* pipeline drives the simulator,
student encoder -> frozen policy -> [the env's attack point] -> student monitor (ASGARD) or nothing (ARMOR),
while the frozen teacher labels every visited state from the privileged observation it alone may read.
Per env step (:meth:`Distillation.act`, :meth:`Distillation.process_env_step`) the rollout stores

* the student's input: its 80-step window, the window's valid length, the current input;
* the teacher's labels: its latent ``l_bar = E_t(o_t, x_t)`` and its policy's mean action ``pi(l_bar)``;
* the student's clean action ``a_s = clip(pi(l))`` and the attack class y_t of the step;
* (ASGARD) the action the student's monitor received, ``a'_s = a_s + b_t``, and the teacher monitor's output for
  that same received action, ``M_t(l_bar, a'_s, F(l_bar))``: the teacher monitor, which knows the attack through
  x_t, passes a clean ``a'_s`` through and restores an attacked one to ``a_s``. (The paper's literal target,
  the teacher monitor on the *teacher's* action plus the same bias, ``M_t(l_bar, clip(pi(l_bar)) + b_t, ...)``,
  also pulled the student monitor's clean actions toward the teacher's; see :meth:`Distillation.process_env_step`.)

:meth:`Distillation.update` then runs a few epochs of minibatch updates over the collected windows (truncated
BPTT: every sample is one 80-step window, run from a zero LSTM state) on

    L = w_feat ||z - l_bar||^2 + w_act ||pi(l) - pi(l_bar)||^2 + w_attack CE(y_hat, y) + w_kl KL(q(l) || N(0, I))
        [+ w_monitor ||M_s(l, a'_s, F(l)) - M_t(l_bar, a'_t, F(l_bar))||^2
         + w_synthetic ||M_s(l, a_s + b~, F(l)) - M_t(E_t(o_t, x~), a_s + b~, F(E_t(o_t, x~)))||^2]

(squared errors are means over rows and dims; l is the student's mean latent, the deployed one, and z its
reparameterised sample, see ``DistillConfig.sample_latent``). What each term trains: L_feat, L_act, L_attack and KL the
student encoder (L_act through the frozen policy); L_monitor and its synthetic twin (a random constant bias b~
of the scenario's presets with its privileged info x~, on every row; see ``DistillConfig.monitor_synthetic_weight``)
the student monitor only (its latent and F's
output enter detached). Frozen and never in the optimiser: the teacher encoder, the policy (actor), the
teacher's observation normaliser, the expected-state head F (reused on the student latent) and the teacher
monitor; they run in eval mode with ``requires_grad`` off, so their weights stay bit-identical.

A :class:`Distillation` refuses to exist without a teacher (``ConfigError``). It implements the
:class:`~asgard.algos.protocol.OnPolicyAlgorithm` protocol, so the shared
:class:`~asgard.runner.OnPolicyRunner` gives it the run directory, metrics, checkpoints and exact resume.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (the usual alias)
from torch import nn

from asgard.algos.state import (
    load_module_tensors,
    load_optimizer_tensors,
    module_tensors,
    optimizer_tensors,
)
from asgard.defences.monitor import MonitorDefence
from asgard.defences.protocol import DefenceContext, PolicyOutput
from asgard.errors import ConfigError, check_choice
from asgard.layout import OBS
from asgard.nets.encoder import check_positive_int, check_weight, gaussian_kl
from asgard.nets.monitor import MONITOR_LOSSES, monitor_loss
from asgard.nets.student import CURRENT_DIM, STEP_DIM, HistoryBuffer, StudentEncoder

if TYPE_CHECKING:
    from asgard.nets import ActorCritic, ExpectedStateHead, Monitor

__all__ = ["DistillConfig", "DistillData", "Distillation", "FrozenTeacher", "teacher_fingerprint"]

DistillData = dict[str, torch.Tensor]
"""A flat distillation dataset: name -> ``(M, ...)`` tensor, one row per (step, env) sample."""


@dataclass(frozen=True)
class DistillConfig:
    """Hyper-parameters of :class:`Distillation`."""

    n_steps: int = 64
    """Rollout length per env between updates, control steps."""
    n_epochs: int = 4
    """Passes over each rollout's windows."""
    num_minibatches: int = 4
    """Minibatches per epoch (the rollout's ``n_steps * num_envs`` windows split evenly)."""
    lr: float = 1e-3
    """Adam learning rate of the student encoder and the student monitor."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    max_grad_norm: float | None = 1.0
    """Gradient-norm clip per module (encoder; monitor), or None."""
    feat_weight: float = 1.0
    """Weight of L_feat = MSE(l, l_bar) (latent units squared)."""
    act_weight: float = 10.0
    """Weight of L_act = MSE(pi(l), pi(l_bar)), the policy's mean actions (action units squared). Measured at 1
    (3e5 steps): L_feat 0.11 but an ASGARD student flying only 34 % of clean missions, since the latent error that
    matters is the part the policy reads, and the velocity action's unit direction magnifies small action errors
    near waypoints; 10 weights that part up."""
    attack_weight: float = 0.1
    """Weight of L_attack, cross-entropy of the attack class (nats; log 6 = 1.79 at chance). Its gradient
    reaches the latent through the linear attack head, and at weight 1 it outweighs L_feat, whose scale is the
    teacher latent's (measured: with a barely trained teacher, latent variance 0.02, L_feat on a fixed dataset
    *rose* 10x at weight 1 and fell 44 % at 0.1); the teacher latent already carries the attack class linearly,
    so matching it is the main route to the class."""
    kl_weight: float = 1e-3
    """Weight of the temporal VAE's KL(N(mu, exp(logvar)) || N(0, I)) (nats; small, as the teacher's)."""
    monitor_weight: float = 1.0
    """Weight of the student-monitor loss (ASGARD only; action units squared)."""
    monitor_synthetic_weight: float = 1.0
    """Weight of the synthetic-attack student-monitor loss (ASGARD only, when the distillation scenario has
    attacks; 0 turns it off; action units squared): on every row, a constant bias of a random preset is added
    to the student's action, and the student monitor (on the student latent of the real, unattacked history)
    regresses the teacher monitor's output for that action, the teacher latent re-encoded with the matching
    x_t. Measured without it: real attacks cover about 7 % of the distillation steps (p_attack 0.5, most
    windows start after the mission ends), about 1.4 % per channel, and the student monitor left 45-115 % of
    the bias (teacher: 5-32 %). The teacher monitor's own synthetic loss is the same idea."""
    monitor_loss: str = "mse"
    """Kind of both student-monitor losses: "mse" or "l1" (``asgard.nets.monitor_loss``). Unlike the teacher's,
    these losses train the student monitor only (its latent input is detached), so an L1 loss cannot bend the
    latent the policy reads. Measured on the paper-scale seed-0 student (3e5 steps, 100 missions each), MSE ->
    L1: clean success at 0.5 m 13 -> 35 %, clean pass-through 0.042 either way, crashes under thrust 9 -> 11 %
    and under gain 14 -> 10 %; MSE is kept, since the pass-through error it was meant to cut did not move."""
    sample_latent: bool = True
    """Compute L_feat on the reparameterised sample ``z = mu + eps exp(logvar / 2)`` (as the teacher VAE's
    reconstruction does), so the log-variance is trained by L_feat against the KL and carries the student's
    uncertainty; False regresses ``mu`` only (the log-variance then just follows the KL to 0). L_act, the
    attack head and the monitor always read ``mu``, the deployed latent."""

    def __post_init__(self) -> None:
        for name in ("n_steps", "n_epochs", "num_minibatches"):
            object.__setattr__(self, name, check_positive_int(f"DistillConfig.{name}", getattr(self, name)))
        for name in ("lr", "adam_eps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"DistillConfig.{name}={v!r} must be a finite number > 0")
        g = self.max_grad_norm
        if g is not None and (isinstance(g, bool) or not isinstance(g, int | float) or not g > 0):
            raise ConfigError(f"DistillConfig.max_grad_norm={g!r} must be a number > 0 or None")
        for name in ("feat_weight", "act_weight", "attack_weight", "kl_weight", "monitor_weight",
                     "monitor_synthetic_weight"):
            object.__setattr__(self, name, check_weight(f"DistillConfig.{name}", getattr(self, name)))
        check_choice("DistillConfig.monitor_loss", self.monitor_loss, MONITOR_LOSSES)
        if not isinstance(self.sample_latent, bool):
            raise ConfigError(f"DistillConfig.sample_latent={self.sample_latent!r} must be True or False")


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


def _as_tensor(x: Any, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(dtype)
    return torch.from_numpy(np.ascontiguousarray(x)).to(dtype)


class SyntheticSource(Protocol):
    """Draws synthetic constant attacks: raw privileged info x_t and the matching action biases
    (:class:`asgard.methods.teacher.SyntheticAttacks`)."""

    generator: torch.Generator

    def sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x_t (n, priv_dim) raw, bias (n, 4))``."""
        ...


class DistillStorage:
    """Preallocated ``(T, N, ...)`` rollout tensors of the student's inputs and the teacher's labels."""

    def __init__(self, n_steps: int, num_envs: int, history_len: int, latent_dim: int, monitor: bool,
                 teacher_obs_dim: int = 0) -> None:
        t, n = n_steps, num_envs
        self.n_steps, self.num_envs = t, n
        self.data: DistillData = {
            "history": torch.zeros(t, n, history_len, STEP_DIM),  # raw window entries
            "length": torch.zeros(t, n, dtype=torch.int64),  # valid entries per window
            "current": torch.zeros(t, n, CURRENT_DIM),  # raw [target - position, previous action]
            "teacher_latent": torch.zeros(t, n, latent_dim),  # l_bar
            "teacher_mean": torch.zeros(t, n, 4),  # pi(l_bar), unclipped mean
            "clean_action": torch.zeros(t, n, 4),  # clip(pi(l)), the student's clean action (before the attack)
            "label": torch.zeros(t, n, dtype=torch.int64),  # y_t
        }
        if monitor:
            self.data["received"] = torch.zeros(t, n, 4)  # a'_s: the student's action after the attack
            self.data["monitor_target"] = torch.zeros(t, n, 4)  # M_t(l_bar, a'_t, F(l_bar))
        if teacher_obs_dim:
            self.data["teacher_obs"] = torch.zeros(t, n, teacher_obs_dim)  # o_t normalised as the teacher does
        self.step = 0

    def write(self, **values: torch.Tensor) -> None:
        """Write the given fields of the current step."""
        if self.step >= self.n_steps:
            raise RuntimeError(f"DistillStorage is full ({self.n_steps} steps); call update() first")
        for k, v in values.items():
            self.data[k][self.step] = v

    def advance(self) -> None:
        """Close the current step."""
        self.step += 1

    def flat(self) -> DistillData:
        """The filled steps as one flat dataset ``(steps * N, ...)`` (copies)."""
        return {k: v[: self.step].reshape(-1, *v.shape[2:]).clone() for k, v in self.data.items()}

    def clear(self) -> None:
        """Forget the rollout."""
        self.step = 0


class Distillation:
    """On-policy student distillation (see the module docstring); an :class:`OnPolicyAlgorithm`.

    Args:
        teacher: the frozen teacher (required: distillation without a teacher is refused).
        student: the student encoder to train (its input statistics already set).
        cfg: hyper-parameters.
        num_envs: parallel envs N of the rollout.
        student_monitor: the ASGARD student monitor to train (None for ARMOR); needs a teacher with F and M_t.
        synthetic: synthetic attacks for the student monitor's synthetic loss (see
            ``DistillConfig.monitor_synthetic_weight``); None turns that loss off. Needs ``student_monitor``.
    """

    def __init__(
        self,
        teacher: FrozenTeacher | None,
        student: StudentEncoder,
        cfg: DistillConfig | None = None,
        *,
        num_envs: int,
        student_monitor: Monitor | None = None,
        synthetic: SyntheticSource | None = None,
    ) -> None:
        if teacher is None or getattr(teacher, "model", None) is None:
            raise ConfigError("Distillation needs a trained teacher to label the student's states; none was given "
                              "(load one with asgard.methods.student.load_teacher)")
        if student_monitor is not None and (teacher.head is None or teacher.monitor is None):
            raise ConfigError("Distillation: a student monitor is distilled from the teacher monitor, but this "
                              "teacher has no expected-state head / monitor (an ARMOR teacher?)")
        if synthetic is not None and student_monitor is None:
            raise ConfigError("Distillation: synthetic attacks train the student monitor, but there is none "
                              "(an ARMOR student has no monitor; pass synthetic=None)")
        latent = teacher.model.actor_features.out_dim
        if student.out_dim != latent:
            raise ConfigError(f"Distillation: the student latent has {student.out_dim} dims but the teacher's has "
                              f"{latent}; set StudentEncoderConfig.latent_dim={latent}")
        self.cfg = cfg or DistillConfig()
        self.teacher, self.student, self.student_monitor = teacher, student, student_monitor
        self.synthetic = synthetic if self.cfg.monitor_synthetic_weight > 0 else None
        self.num_envs = check_positive_int("Distillation.num_envs", num_envs)
        for module in teacher.modules().values():
            module.requires_grad_(False)
            module.eval()
        self.fingerprint = teacher_fingerprint(teacher)
        self.buffer = HistoryBuffer(self.num_envs, student.history_len)
        self.storage = DistillStorage(self.cfg.n_steps, self.num_envs, student.history_len, latent,
                                      monitor=student_monitor is not None,
                                      teacher_obs_dim=teacher.model.obs_dim if self.synthetic is not None else 0)
        self._groups: list[list[nn.Parameter]] = [list(student.parameters())]
        if student_monitor is not None:
            self._groups.append(list(student_monitor.parameters()))
        self.optimizer = torch.optim.Adam([p for g in self._groups for p in g], lr=self.cfg.lr, eps=self.cfg.adam_eps)
        self.defence = MonitorDefence(teacher.head, student_monitor) if student_monitor is not None else None
        """The student monitor (reading the student latent) after the env's attack point; None for ARMOR (the
        received action executes)."""
        self.progress = 0.0
        self.n_updates = 0
        self._training = True
        self._acted = False

    # ---- protocol basics ----
    @property
    def num_steps(self) -> int:
        """Rollout length per env, steps."""
        return self.cfg.n_steps

    def set_progress(self, progress: float) -> None:
        """Fraction of training done (the learning rate is constant; kept for the protocol and the log)."""
        if not 0.0 <= progress <= 1.0:
            raise ConfigError(f"Distillation.set_progress: progress={progress} must lie in [0, 1]")
        self.progress = float(progress)

    def train_mode(self) -> None:
        """Student modules in train mode (the teacher stays in eval mode)."""
        self._training = True
        self.student.train()
        if self.student_monitor is not None:
            self.student_monitor.train()

    def eval_mode(self) -> None:
        """Student modules in eval mode."""
        self._training = False
        self.student.eval()
        if self.student_monitor is not None:
            self.student_monitor.eval()

    # ---- collection ----
    @torch.no_grad()
    def act(self, obs: torch.Tensor, privileged: torch.Tensor) -> PolicyOutput:
        """The student's clean action ``(N, 4)`` for raw ``obs (N, 20)`` and its latent as the defence's context;
        the teacher labels the state from ``x_t``."""
        obs = _as_tensor(obs)
        priv = _as_tensor(privileged)
        self.buffer.push(OBS.get(obs, "state"))
        current = obs[:, OBS["state"].stop:]  # the observation after o_t (asgard.layout.CURRENT)
        out = self.student.forward_window(self.buffer.history, current, self.buffer.length)
        model = self.teacher.model
        action = model.bound(model.actor(out.mu))  # (N, 4) deterministic student action
        obs_n, priv_n = model.normalize(obs, priv)  # statistics frozen (no update)
        l_bar = model.actor_features(obs_n, priv_n)  # (N, D)
        t_mean = model.actor(l_bar)  # (N, 4)
        self.storage.write(history=self.buffer.history, length=self.buffer.length, current=current,
                           teacher_latent=l_bar, teacher_mean=t_mean, clean_action=action)
        if self.synthetic is not None:
            self.storage.write(teacher_obs=obs_n)
        self._acted = True
        return PolicyOutput(action.numpy(), DefenceContext(obs=obs.numpy(), latent=out.mu))

    @torch.no_grad()
    def process_env_step(self, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]) -> None:
        """Store the step's attack label (and monitor targets); advance the windows; reset finished envs."""
        if not self._acted:
            raise RuntimeError("Distillation.process_env_step called before act()")
        values = {"label": _as_tensor(info["attack_label"], torch.int64)}
        if self.student_monitor is not None:
            assert self.teacher.head is not None and self.teacher.monitor is not None
            l_bar = self.storage.data["teacher_latent"][self.storage.step]  # written by act() this step
            # the teacher monitor, which knows the attack through x_t, corrects the action the student's monitor
            # received (the student's action plus the attack's bias): on clean steps it passes the student's
            # action through, under attack it restores it. Measured with the paper-literal target (the teacher
            # monitor on the *teacher's* action plus the same bias), the student monitor also learned to pull
            # clean actions toward the teacher's (0.05 per channel) and cut clean success from 34 % to 3 %.
            received = _as_tensor(info["received_action"])
            values["received"] = received
            values["monitor_target"] = self.teacher.monitor(l_bar, received, self.teacher.head(l_bar))
        self.storage.write(**values)
        self.storage.advance()
        self.buffer.record_received(np.asarray(info["received_action"]))  # what the monitor received (nets.student)
        done = np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        if done.any():
            self.buffer.reset(done)
            if self.defence is not None:
                self.defence.reset(done)
        self._acted = False

    def compute_returns(self, last_obs: torch.Tensor, last_privileged: torch.Tensor) -> None:
        """Nothing to bootstrap: distillation is supervised."""

    # ---- optimisation ----
    def loss_terms(self, batch: DistillData) -> dict[str, torch.Tensor]:
        """Unweighted loss terms (``feat``, ``act``, ``attack_ce``, ``kl`` [, ``monitor``]) and ``diag/`` terms
        (``diag/feat_mu``: L_feat of the mean latent, the one deployed)."""
        out = self.student.forward_window(batch["history"], batch["current"], batch["length"])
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
        if self.student_monitor is not None:
            assert self.teacher.head is not None
            latent = out.mu.detach()  # the monitor loss trains the monitor only
            pred = self.student_monitor(latent, batch["received"], self.teacher.head(latent))
            terms["monitor"] = monitor_loss(pred, batch["monitor_target"], self.cfg.monitor_loss)
            if self.synthetic is not None:
                terms["monitor_synthetic"] = self._synthetic_monitor_loss(batch, latent)
        with torch.no_grad():
            terms["diag/feat_mu"] = F.mse_loss(out.mu, batch["teacher_latent"])
            terms["diag/attack_acc"] = (out.class_logits.argmax(-1) == batch["label"]).float().mean()
            terms["diag/latent_std"] = torch.exp(0.5 * out.logvar).mean()
        return terms

    def _synthetic_monitor_loss(self, batch: DistillData, latent: torch.Tensor) -> torch.Tensor:
        """Loss (``DistillConfig.monitor_loss``) between the student monitor and the teacher monitor on the
        student's action plus a synthetic bias; the teacher latent is re-encoded from the stored o_t with the
        synthetic x_t."""
        assert self.synthetic is not None and self.student_monitor is not None
        model, head, teacher_monitor = self.teacher.model, self.teacher.head, self.teacher.monitor
        assert head is not None and teacher_monitor is not None
        priv_raw, bias = self.synthetic.sample(latent.shape[0])
        received = batch["clean_action"] + bias
        with torch.no_grad():
            l_bar = model.actor_features(batch["teacher_obs"], model.priv_normalizer(priv_raw))
            target = teacher_monitor(l_bar, received, head(l_bar))
        return monitor_loss(self.student_monitor(latent, received, head(latent)), target, self.cfg.monitor_loss)

    def _weighted(self, terms: Mapping[str, torch.Tensor]) -> torch.Tensor:
        c = self.cfg
        w = {"feat": c.feat_weight, "act": c.act_weight, "attack_ce": c.attack_weight, "kl": c.kl_weight,
             "monitor": c.monitor_weight, "monitor_synthetic": c.monitor_synthetic_weight}
        return sum((w[k] * v for k, v in terms.items() if k in w), torch.zeros(()))

    @torch.no_grad()
    def evaluate(self, data: DistillData) -> dict[str, float]:
        """The loss terms on ``data`` without updating anything (unweighted, plus ``total``)."""
        terms = self.loss_terms(data)
        out = {k: float(v) for k, v in terms.items()}
        out["total"] = float(self._weighted(terms))
        return out

    def fit(self, data: DistillData) -> dict[str, float]:
        """``n_epochs`` passes of minibatch updates over ``data``; returns the averaged metrics.

        Metric names: ``loss/<term>`` unweighted means, ``loss/total`` the weighted sum that was optimised,
        ``diag/...`` diagnostics, ``train/...`` bookkeeping.
        """
        cfg = self.cfg
        m = int(data["length"].shape[0])
        sums: dict[str, float] = {}
        steps = 0
        if m > 0:
            size = math.ceil(m / cfg.num_minibatches)
            for _ in range(cfg.n_epochs):
                for idx in torch.randperm(m).split(size):
                    terms = self.loss_terms({k: v[idx] for k, v in data.items()})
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
                gap = (data["clean_action"] - self.teacher.model.bound(data["teacher_mean"])).abs().mean()
                metrics["diag/rollout_action_gap"] = float(gap)
                metrics["diag/attacked_fraction"] = float((data["label"] > 0).float().mean())
        metrics.update({"train/lr": cfg.lr, "train/grad_steps": float(steps), "train/samples": float(m)})
        return metrics

    def update(self) -> dict[str, float]:
        """Fit on the collected rollout, then clear it."""
        metrics = self.fit(self.storage.flat())
        self.storage.clear()
        self.n_updates += 1
        return metrics

    # ---- state ----
    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Student weights (``student/``, ``monitor/``), optimiser, rollout windows (``buffer/``) and, so a
        run can be deployed without its teacher, the frozen policy and F (``frozen/``)."""
        tensors = module_tensors(self.student, "student/")
        if self.student_monitor is not None:
            tensors.update(module_tensors(self.student_monitor, "monitor/"))
        tensors.update(module_tensors(self.teacher.model.actor, "frozen/actor/"))
        if self.teacher.head is not None:
            tensors.update(module_tensors(self.teacher.head, "frozen/head/"))
        tensors.update(self.buffer.tensors("buffer/"))
        if self.synthetic is not None:
            tensors["synthetic/rng"] = self.synthetic.generator.get_state()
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
        if self.student_monitor is not None:
            load_module_tensors(self.student_monitor, tensors, "monitor/", source)
        self.buffer.load(tensors, "buffer/", source)
        if self.synthetic is not None:
            if "synthetic/rng" not in tensors:
                raise ConfigError(f"{source}: missing key 'synthetic/rng' (saved without synthetic attacks?)")
            self.synthetic.generator.set_state(tensors["synthetic/rng"])
        if "optimizer" not in meta:
            raise ConfigError(f"{source}: metadata has no 'optimizer' entry")
        load_optimizer_tensors(self.optimizer, tensors, meta["optimizer"], "optim/", source)
        self.n_updates = int(meta.get("n_updates", 0))
        self.progress = float(meta.get("progress", 0.0))
