"""A learned adversary at the attack point: the action-robust training methods' opponent acts here.

The attack point of every pipeline (:mod:`asgard.defences.protocol`) turns the clean action into the received
one. :class:`LearnedAttackInjector` is the env's :class:`~asgard.attacks.AttackInjector` (the scripted windows of
the training scenario, if any) followed by one step of a learned adversary, in one of three forms:

* ``additive`` (RARL, Pinto et al. 2017): ``received = r + a_adv``, the adversary's bias added to the action;
* ``noisy`` (NR-MDP, Tessler et al. 2019): ``received = (1 - alpha) * r + alpha * a_adv``;
* ``probabilistic`` (PR-MDP, Tessler et al. 2019): ``received = a_adv`` where the env's coin (probability
  alpha) fell on the adversary, else ``r``;

with ``r`` the action after the scripted windows (the clean action where there are none) and ``a_adv`` the
adversary's action in action units, already scaled to its bound. The adversary's action for a step is handed
over with :meth:`LearnedAttackInjector.set_next` before ``env.step``, and the step consumes it; a step with none
handed over is the scripted attack point alone (how the env behaves at evaluation, with no adversary). The coin
of the probabilistic form is drawn by whoever hands the step over (the training algorithm, from its seeded
generator), so the attack point itself is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

import numpy as np

from asgard.attacks.channels import NUM_CHANNELS
from asgard.attacks.injector import AttackInjector, InjectionResult
from asgard.errors import ConfigError

__all__ = ["AdversaryKind", "AdversaryStep", "LearnedAttackInjector", "adversary_received"]


class AdversaryKind(str, Enum):
    """How a learned adversary's action enters the received action."""

    ADDITIVE = "additive"
    """RARL: ``received = r + a_adv`` (an additive bias, like the scripted attacks)."""
    NOISY = "noisy"
    """NR-MDP: ``received = (1 - alpha) * r + alpha * a_adv``."""
    PROBABILISTIC = "probabilistic"
    """PR-MDP: ``received = a_adv`` where ``take``, else ``r`` (``take`` drawn with probability alpha)."""


@dataclass(frozen=True)
class AdversaryStep:
    """One control step of a learned adversary, for N envs."""

    kind: AdversaryKind
    """How ``action`` enters the received action."""
    action: np.ndarray
    """``(N, 4)`` the adversary's action a_adv, action units (its policy's output scaled to its bound)."""
    alpha: float = 0.0
    """The adversary's weight in the ``noisy`` mixture, in [0, 1] (not read by the other kinds)."""
    take: np.ndarray | None = None
    """``(N,)`` bool, ``probabilistic`` only: the envs whose received action is the adversary's this step."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", AdversaryKind(self.kind))
        action = np.asarray(self.action, dtype=np.float64)
        if action.ndim != 2 or action.shape[1] != NUM_CHANNELS or not np.all(np.isfinite(action)):
            raise ConfigError(f"AdversaryStep.action has shape {action.shape}; expected finite (N, {NUM_CHANNELS})")
        object.__setattr__(self, "action", action)
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"AdversaryStep.alpha={self.alpha!r} must lie in [0, 1]")
        if self.kind is AdversaryKind.PROBABILISTIC:
            take = None if self.take is None else np.asarray(self.take)
            if take is None or take.shape != (action.shape[0],) or take.dtype != np.bool_:
                shape = None if take is None else take.shape
                raise ConfigError(f"AdversaryStep.take is {shape}; the probabilistic kind needs a bool array "
                                  f"({action.shape[0]},)")
            object.__setattr__(self, "take", take)
        elif self.take is not None:
            raise ConfigError(f"AdversaryStep.take is for the probabilistic kind only, not {self.kind.value!r}")


def adversary_received(received: np.ndarray, step: AdversaryStep) -> np.ndarray:
    """The received action ``(N, 4)`` after the adversary's step (see the module docstring), float64."""
    r = np.asarray(received, dtype=np.float64)
    if r.shape != step.action.shape:
        raise ConfigError(f"adversary action has shape {step.action.shape}; the received action {r.shape}")
    if step.kind is AdversaryKind.ADDITIVE:
        return r + step.action
    if step.kind is AdversaryKind.NOISY:
        return (1.0 - step.alpha) * r + step.alpha * step.action
    assert step.take is not None  # checked on construction
    return np.where(step.take[:, None], step.action, r)


class LearnedAttackInjector(AttackInjector):
    """The scripted attack windows, then the learned adversary's step handed over for this control step.

    Args:
        num_envs: number of envs N.
        ctrl_hz: control rate, Hz.
    """

    def __init__(self, num_envs: int, ctrl_hz: int) -> None:
        super().__init__(num_envs, ctrl_hz)
        self._next: AdversaryStep | None = None

    def set_next(self, step: AdversaryStep) -> None:
        """Hand over the adversary's action for the next control step (consumed by it)."""
        if step.action.shape[0] != self.num_envs:
            raise ConfigError(f"adversary action has {step.action.shape[0]} rows; the env has {self.num_envs}")
        self._next = step

    def apply(self, clean_action: np.ndarray, step: np.ndarray, commit: bool = True) -> InjectionResult:
        """As :meth:`AttackInjector.apply`, the received action then passed through the adversary's step, if one
        was handed over (x_t, the label and ``bias_now`` describe the scripted windows only). A look-ahead call
        (``commit=False``: the env's privileged information) leaves the adversary's step for the real one."""
        out = super().apply(clean_action, step, commit=commit)
        if self._next is None or not commit:
            return out
        adversary, self._next = self._next, None
        return replace(out, received=adversary_received(out.received, adversary))
