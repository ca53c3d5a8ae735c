"""Proximal Policy Optimisation (clipped surrogate, GAE, truncation bootstrap) with hooks for later methods.

One rollout of ``n_steps`` per env is collected with :meth:`PPO.act` / :meth:`PPO.process_env_step`, then
:meth:`PPO.compute_returns` and :meth:`PPO.update` run ``n_epochs`` passes of ``num_minibatches`` minibatches.
The minibatch loss is::

    loss = L_clip + value_coef * L_value - entropy_coef * H + sum(aux terms)

Hooks (see :mod:`asgard.algos.hooks`): auxiliary losses, a defence after the env's attack point
(:mod:`asgard.defences`), extra per-step storage fields, and extra modules trained by the same optimiser and
saved in the same checkpoint. A recurrent policy (:mod:`asgard.algos.recurrent_ppo`) overrides the few methods
that carry its state (``_new_storage``, ``_policy_step``, ``_value_of``, ``_end_episodes``,
``_minibatch_forward``); the losses, epochs, minibatch loop and clipping stay these.
Gradient-norm clipping is applied per parameter group (the actor-critic; each extra module on its own), so an
auxiliary module's gradients never rescale the policy's, and vice versa.

``target_kl`` stops the epochs early (SB3's rule): when a minibatch's approximate KL exceeds
``1.5 * target_kl`` that minibatch is not applied and the update ends.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from asgard.algos.hooks import AuxLoss
from asgard.algos.losses import clipped_surrogate, value_loss
from asgard.algos.normalizer import RewardScaler
from asgard.algos.state import (
    load_module_tensors,
    load_optimizer_tensors,
    module_tensors,
    optimizer_tensors,
)
from asgard.algos.storage import Batch, RolloutStorage
from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput
from asgard.errors import ConfigError, check_enum, check_positive

if TYPE_CHECKING:
    from asgard.nets.actor_critic import ActorCritic


class LrSchedule(str, Enum):
    """How the learning rate moves over training."""

    CONSTANT = "constant"
    """``lr`` throughout."""
    LINEAR = "linear"
    """``lr * (1 - progress)``, progress = fraction of iterations done before this update."""

    @classmethod
    def checked(cls, field: str, value: Any) -> LrSchedule:
        """``value`` (a schedule or its name) as a schedule, or a ConfigError naming ``field`` and the choices."""
        return check_enum(field, value, cls)

    def rate(self, lr: float, progress: float) -> float:
        """The learning rate at ``progress`` (fraction of training done) for the initial rate ``lr``."""
        return lr * (1.0 - progress) if self is LrSchedule.LINEAR else lr


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters of :class:`PPO` (defaults: SB3's PPO, except the rollout length and epochs)."""

    lr: float = 3e-4
    """Adam learning rate at the start of training."""
    lr_schedule: LrSchedule = LrSchedule.CONSTANT
    """Learning-rate schedule."""
    n_steps: int = 128
    """Rollout length per env per iteration, env steps (a batch is n_steps * num_envs samples)."""
    n_epochs: int = 5
    """Passes over each rollout."""
    num_minibatches: int = 4
    """Minibatches per epoch; n_steps * num_envs must be divisible by it."""
    gamma: float = 0.99
    """Discount factor per env step."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip: float = 0.2
    """Clip range of the probability ratio (epsilon)."""
    value_coef: float = 0.5
    """Weight of the value loss (mean squared error)."""
    value_clip: float | None = None
    """Clip range of the value change, in return units (None: no value clipping)."""
    entropy_coef: float = 0.0
    """Weight of the entropy bonus."""
    max_grad_norm: float | None = 0.5
    """Bound on the gradient's L2 norm, per parameter group (None: no clipping)."""
    normalize_advantage: bool = True
    """Normalise advantages to zero mean, unit std over the whole rollout."""
    target_kl: float | None = None
    """Stop the epochs when a minibatch's approximate KL exceeds 1.5 * target_kl, nats (None: never)."""
    adam_eps: float = 1e-5
    """Adam epsilon."""
    normalize_reward: bool = False
    """Scale rewards by the running std of the discounted return before storing them (value targets ~ 1)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "lr_schedule", LrSchedule.checked("PPOConfig.lr_schedule", self.lr_schedule))
        for name in ("lr", "clip", "adam_eps"):
            check_positive(f"PPOConfig.{name}", getattr(self, name))
        for name in ("value_coef", "entropy_coef"):
            check_positive(f"PPOConfig.{name}", getattr(self, name), allow_zero=True)
        for name in ("value_clip", "max_grad_norm", "target_kl"):
            if getattr(self, name) is not None:
                check_positive(f"PPOConfig.{name}", getattr(self, name))
        for name in ("n_steps", "n_epochs", "num_minibatches"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"PPOConfig.{name}={value!r} must be a positive integer")
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"PPOConfig.{name}={value!r} must lie in [0, 1]")


def _as_tensor(x: Any) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x
    return torch.from_numpy(np.ascontiguousarray(x))


class PPO:
    """PPO on an :class:`~asgard.nets.actor_critic.ActorCritic`, for a batched env of ``num_envs`` copies.

    Args:
        actor_critic: the policy and value function (normalisers and features modules included).
        cfg: hyper-parameters.
        num_envs: number of parallel envs N.
        aux_losses: extra loss terms on each minibatch (see :mod:`asgard.algos.hooks`).
        extra_modules: name -> module trained by the same optimiser and saved with the model (e.g. an
            expected-state head, a monitor); must not share parameters with ``actor_critic``.
        defence: the defence after the env's attack point during rollouts (the ASGARD teacher's monitor), or
            None; the runner passes it to ``env.step``, and :meth:`process_env_step` resets it where episodes end.
        extras: name -> size of further per-step fields to store, read from the env's ``info[name]`` at
            :meth:`process_env_step`.
    """

    def __init__(
        self,
        actor_critic: ActorCritic,
        cfg: PPOConfig | None = None,
        *,
        num_envs: int,
        aux_losses: Sequence[AuxLoss] = (),
        extra_modules: Mapping[str, nn.Module] | None = None,
        defence: Defence | None = None,
        extras: Mapping[str, int] | None = None,
    ) -> None:
        self.cfg = cfg or PPOConfig()
        self.ac = actor_critic
        self.num_envs = int(num_envs)
        total = self.cfg.n_steps * self.num_envs
        if total % self.cfg.num_minibatches:
            raise ConfigError(
                f"PPOConfig: n_steps * num_envs = {self.cfg.n_steps} * {self.num_envs} = {total} is not divisible "
                f"by num_minibatches={self.cfg.num_minibatches}"
            )
        self.aux_losses = list(aux_losses)
        self.extra_modules = nn.ModuleDict(dict(extra_modules or {}))
        self.reward_scaler = RewardScaler(self.num_envs, self.cfg.gamma) if self.cfg.normalize_reward else None
        if self.reward_scaler is not None:  # saved and restored with the extra modules (it has no parameters)
            self.extra_modules["reward_scaler"] = self.reward_scaler
        self.defence = defence
        """The defence after the env's attack point (None: the received action executes)."""
        self.storage = self._new_storage(extras)
        ac_params = list(self.ac.parameters())
        seen = {id(p) for p in ac_params}
        self._clip_groups: list[list[nn.Parameter]] = [ac_params]
        for name, module in self.extra_modules.items():
            ps = list(module.parameters())
            shared = [id(p) for p in ps if id(p) in seen]
            if shared:
                raise ConfigError(
                    f"PPO: extra module {name!r} shares {len(shared)} parameter(s) with the actor-critic or another "
                    "extra module; a module that is part of the actor-critic is trained and saved already"
                )
            seen.update(id(p) for p in ps)
            self._clip_groups.append(ps)
        all_params = [p for group in self._clip_groups for p in group]
        # foreach: one multi-tensor kernel per Adam op instead of one per parameter (the default on CPU is the
        # per-parameter loop; same update)
        self.optimizer = torch.optim.Adam(all_params, lr=self.cfg.lr, eps=self.cfg.adam_eps, foreach=True)
        self.progress = 0.0
        self.n_updates = 0
        self._training = True

    # ---- properties ----
    @property
    def num_steps(self) -> int:
        """Rollout length per env, steps."""
        return self.cfg.n_steps

    @property
    def learning_rate(self) -> float:
        """Learning rate the next update will use."""
        return self.cfg.lr_schedule.rate(self.cfg.lr, self.progress)

    def set_progress(self, progress: float) -> None:
        """Fraction of training done before the next update, in [0, 1]."""
        if not 0.0 <= progress <= 1.0:
            raise ConfigError(f"PPO.set_progress: progress={progress} must lie in [0, 1]")
        self.progress = float(progress)

    def train_mode(self) -> None:
        """Modules in train mode; the normaliser statistics are updated by :meth:`act`."""
        self._training = True
        self.ac.train()
        self.extra_modules.train()

    def eval_mode(self) -> None:
        """Modules in eval mode; :meth:`act` leaves the normaliser statistics alone."""
        self._training = False
        self.ac.eval()
        self.extra_modules.eval()

    def _priv(self, privileged: Any, n: int) -> torch.Tensor:
        if privileged is None:
            return torch.zeros(n, self.ac.priv_dim)
        return _as_tensor(privileged)

    # ---- collection ----
    @torch.no_grad()
    def act(self, obs: torch.Tensor, privileged: torch.Tensor | None = None) -> PolicyOutput:
        """Sample actions for raw ``obs`` ``(N, obs_dim)``, record the step, return the clean action and context.

        The stored action is the raw Gaussian sample (whose log-prob PPO uses); the clean action is that sample
        clipped to [-1, 1]. The context carries the raw observation and the actor's features (a teacher's
        latent), which the defence reads.
        """
        obs = _as_tensor(obs)
        priv = self._priv(privileged, obs.shape[0])
        obs_n, priv_n = self.ac.normalize(obs, priv, update=self._training)
        features, mean, value = self._policy_step(obs_n, priv_n)
        raw = self.ac.sample(mean)
        log_prob = self.ac.log_prob(raw, mean)
        clean = self.ac.bound(raw)
        self.storage.add_policy_step(obs_n, priv_n, raw, clean, log_prob, value)
        return PolicyOutput(clean.numpy(), DefenceContext(obs=obs.numpy(), latent=features))

    @torch.no_grad()
    def process_env_step(self, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]) -> None:
        """Record the env's answer to the last :meth:`act` (numpy arrays or tensors, ``(N,)``).

        Where ``truncated & ~terminated``, ``gamma * V(info["final_obs"])`` is added to the stored reward.
        """
        term = _as_tensor(terminated).to(torch.bool)
        trunc = _as_tensor(truncated).to(torch.bool)
        reward = _as_tensor(reward)
        if self.reward_scaler is not None and self._training:
            reward = self.reward_scaler(reward.float(), term | trunc)
        bootstrap = None
        time_out = trunc & ~term
        if bool(time_out.any()):
            idx = torch.nonzero(time_out).squeeze(-1)
            final_obs = _as_tensor(info["final_obs"]).index_select(0, idx)
            if self.ac.priv_dim:
                final_priv = _as_tensor(info["final_privileged"]).index_select(0, idx)
            else:
                final_priv = torch.zeros(idx.numel(), 0)
            fo_n, fp_n = self.ac.normalize(final_obs, final_priv)
            bootstrap = torch.zeros(self.num_envs)
            bootstrap[idx] = self.cfg.gamma * self._value_of(fo_n, fp_n, idx)
        for name in self.storage.extras:
            if name not in info:
                raise ConfigError(f"PPO: extra {name!r} is not in the env's info (keys {sorted(info)})")
            self.storage.add_extra(name, _as_tensor(info[name]).float())
        self.storage.add_env_step(reward, term, trunc, bootstrap)
        if self.defence is not None and bool((term | trunc).any()):
            self.defence.reset((term | trunc).numpy())
        self._end_episodes(term | trunc)

    @torch.no_grad()
    def compute_returns(self, last_obs: torch.Tensor, last_privileged: torch.Tensor | None = None) -> None:
        """GAE over the full rollout, bootstrapping from the raw observation after its last step."""
        last_obs = _as_tensor(last_obs)
        obs_n, priv_n = self.ac.normalize(last_obs, self._priv(last_privileged, last_obs.shape[0]))
        last_values = self._value_of(obs_n, priv_n, None)
        self.storage.compute_returns(
            last_values, self.cfg.gamma, self.cfg.gae_lambda, self.cfg.normalize_advantage
        )

    # ---- what a recurrent policy overrides (asgard.algos.recurrent_ppo); here the stateless forms ----
    def _new_storage(self, extras: Mapping[str, int] | None) -> RolloutStorage:
        """The rollout storage (sized from the config and the actor-critic)."""
        return RolloutStorage(self.cfg.n_steps, self.num_envs, self.ac.obs_dim, self.ac.priv_dim, self.ac.act_dim,
                              extras)

    def _policy_step(self, obs_n: torch.Tensor, priv_n: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actor's features, the action mean and the value of the current step's normalised inputs."""
        return self.ac.features_mean_and_value(obs_n, priv_n)

    def _value_of(self, obs_n: torch.Tensor, priv_n: torch.Tensor, idx: torch.Tensor | None) -> torch.Tensor:
        """The value of normalised inputs one step after the current one, of the envs ``idx`` (None: all)."""
        return self.ac.value(obs_n, priv_n)

    def _end_episodes(self, done: torch.Tensor) -> None:
        """The episodes of the envs in ``done`` ``(N,)`` bool ended at this step (a stateless policy: nothing)."""

    def _minibatch_forward(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The action means and values of a minibatch's samples, for the PPO loss."""
        return self.ac.mean_and_value(batch.obs, batch.privileged)

    # ---- optimisation ----
    def update(self) -> dict[str, float]:
        """Run the PPO epochs on the stored rollout, clear it, and return averaged metrics."""
        cfg = self.cfg
        lr = self.learning_rate
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        st = self.storage
        with torch.no_grad():
            var_ret = st.returns.var()
            explained_var = 1.0 - (st.returns - st.values).var() / var_ret if var_ret > 0 else torch.tensor(0.0)
        sums: dict[str, float] = {"loss/policy": 0.0, "loss/value": 0.0, "loss/entropy": 0.0, "loss/total": 0.0}
        kl_sum, clip_sum, n_mb, n_steps_taken, epochs_done = 0.0, 0.0, 0, 0, 0
        stop = False
        for _ in range(cfg.n_epochs):
            for batch in st.minibatches(cfg.num_minibatches):
                mean, values = self._minibatch_forward(batch)
                log_prob = self.ac.log_prob(batch.actions, mean)
                pg_loss, clip_frac, approx_kl = clipped_surrogate(
                    log_prob, batch.old_log_probs, batch.advantages, cfg.clip
                )
                kl_sum += float(approx_kl)
                clip_sum += float(clip_frac)
                n_mb += 1
                if cfg.target_kl is not None and float(approx_kl) > 1.5 * cfg.target_kl:
                    stop = True
                    break
                v_loss = value_loss(values, batch.old_values, batch.returns, cfg.value_clip)
                entropy = self.ac.entropy()
                loss = pg_loss + cfg.value_coef * v_loss - cfg.entropy_coef * entropy
                for aux in self.aux_losses:
                    for name, term in aux(batch).items():
                        if name.startswith("diag/"):  # a diagnostic: logged, never optimised
                            sums[name] = sums.get(name, 0.0) + float(term.detach())
                            continue
                        loss = loss + term
                        key = f"loss/{name}"
                        sums[key] = sums.get(key, 0.0) + float(term.detach())
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if cfg.max_grad_norm is not None:
                    for params in self._clip_groups:
                        if params:
                            nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()
                n_steps_taken += 1
                sums["loss/policy"] += float(pg_loss.detach())
                sums["loss/value"] += float(v_loss.detach())
                sums["loss/entropy"] -= float(entropy.detach())
                sums["loss/total"] += float(loss.detach())
            if stop:
                break
            epochs_done += 1
        st.clear()
        self.n_updates += 1
        denom = max(n_steps_taken, 1)
        metrics = {k: v / denom for k, v in sums.items()}
        metrics.update(
            {
                "train/approx_kl": kl_sum / max(n_mb, 1),
                "train/clip_frac": clip_sum / max(n_mb, 1),
                "train/lr": lr,
                "train/explained_variance": float(explained_var),
                "train/action_std": float(torch.exp(self.ac.log_std.detach()).mean()),
                "train/epochs": float(epochs_done),
                "train/grad_steps": float(n_steps_taken),
            }
        )
        if n_steps_taken == 0:
            for k in sums:
                metrics[k] = math.nan
        return metrics

    # ---- state ----
    def save(self) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """Flat tensors (``model/``, ``extra/``, ``optim/``) and JSON metadata of the learnable state."""
        tensors = module_tensors(self.ac, "model/")
        tensors.update(module_tensors(self.extra_modules, "extra/"))
        opt_tensors, opt_meta = optimizer_tensors(self.optimizer, "optim/")
        tensors.update(opt_tensors)
        meta = {"optimizer": opt_meta, "n_updates": self.n_updates, "progress": self.progress}
        return tensors, meta

    def load(self, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any], source: str = "checkpoint") -> None:
        """Restore from :meth:`save`'s output; a missing key or a wrong shape raises ConfigError."""
        load_module_tensors(self.ac, tensors, "model/", source)
        load_module_tensors(self.extra_modules, tensors, "extra/", source)
        if "optimizer" not in meta:
            raise ConfigError(f"{source}: metadata has no 'optimizer' entry")
        load_optimizer_tensors(self.optimizer, tensors, meta["optimizer"], "optim/", source)
        self.n_updates = int(meta.get("n_updates", 0))
        self.progress = float(meta.get("progress", 0.0))
