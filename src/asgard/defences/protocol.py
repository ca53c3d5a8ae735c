"""The action path, and the one protocol every defence implements.

One control step of every pipeline in asgard (the env's training rollouts, distillation, the evaluator,
``asgard fly`` and the onboard controller)::

    observation o_t --> policy --> clean a_t --> [attack point] --> received a'_t --> defence --> executed --> actuators
                          |                                                          ^
                          +------------------ DefenceContext (o_t, latent l_t) ------+

Three names, used for these three arrays everywhere (code, storage, records, docs):

* ``clean``: the policy's action (its deterministic or sampled action clipped to [-1, 1]);
* ``received``: what the attack point hands on (``clean + bias`` under an additive attack, else ``clean``);
* ``executed``: what the defence outputs and the actuators run (``received`` where there is no defence).

A :class:`Defence` sees the received action and a :class:`DefenceContext`: the observation the policy acted on and
the latent it read (where the pipeline has one). It never sees the clean action, the attack label or the
privileged attack information: what it knows of the attack it must infer. ``reset(mask)`` starts new episodes for
the envs in ``mask``; the owner of the defence (the controller or the algorithm that built it) calls it together
with its own memory's reset. A controller or algorithm hands out its defence as ``defence`` (None: the received
action executes) and its step as a :class:`PolicyOutput` (the clean action and the context), and the env runs the
attack point and the defence: ``env.step(out.clean, defence, out.context)``.

A defence may also implement ``take_rows(rows)``: keep only the envs ``rows`` (indices; a repeated one is
copied) and their memory, in that order, as the env's :meth:`~asgard.envs.WaypointEnv.take_rows` does. The
evaluator then stops flying finished episodes (:data:`asgard.eval.evaluate.COMPACT_FRACTION`) and a search forks
its candidates from one clean flight (:func:`asgard.eval.evaluate.evaluate_forks`); without it, every env flies to
the batch's end, as before. A stateless defence's ``take_rows`` does nothing.

To add a defence, implement :class:`Defence` (two methods) and give it to a controller; see
``tests/test_defences.py`` for a toy defence flown through the evaluator and the onboard controller, and
docs/architecture.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from asgard.errors import ConfigError

__all__ = ["Defence", "DefenceContext", "PassThrough", "PolicyOutput", "apply_defence", "can_take_rows",
           "take_defence_rows"]


@dataclass(frozen=True)
class DefenceContext:
    """What a defence may legitimately read at one control step, for N drones."""

    obs: np.ndarray
    """``(N, OBS_DIM)`` the raw observation the policy acted on (layout: :data:`asgard.layout.OBS`)."""
    latent: Any = None
    """``(N, D)`` torch tensor: the features the policy's actor read (a teacher's or student's latent l_t; a
    plain policy's normalised observation); None where the pipeline computes none (the scripted controller)."""


@dataclass(frozen=True)
class PolicyOutput:
    """A controller's or algorithm's decision at one control step, before the attack point."""

    clean: np.ndarray
    """``(N, 4)`` the clean action [pitch, roll, thrust, gain], action units."""
    context: DefenceContext
    """What the defence may read this step."""


@runtime_checkable
class Defence(Protocol):
    """Received action -> executed action, once per control step (see the module docstring)."""

    def reset(self, mask: np.ndarray) -> None:
        """Start new episodes for the envs in ``mask`` ``(N,)`` bool (clear any memory of theirs)."""
        ...

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The executed action ``(N, 4)`` for the received one ``(N, 4)`` (action units)."""
        ...


class PassThrough:
    """The identity defence: the received action executes (no defence)."""

    def reset(self, mask: np.ndarray) -> None:
        """No memory."""

    def take_rows(self, rows: np.ndarray) -> None:
        """No memory."""

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """``received`` unchanged (a copy)."""
        return np.array(received, dtype=np.float64)


def apply_defence(defence: Defence | None, received: np.ndarray, context: DefenceContext | None) -> np.ndarray:
    """The executed action ``(N, 4)`` float64: ``defence.correct(received, context)``, or ``received`` without one.

    Raises:
        ConfigError: a defence without a context, or a defence whose output has another shape or is not finite
            where its input was.
    """
    if defence is None:
        return np.array(received, dtype=np.float64)
    if context is None:
        raise ConfigError(f"{type(defence).__name__}: a defence needs the step's DefenceContext (pass the "
                          "controller's PolicyOutput.context to env.step)")
    executed = np.asarray(defence.correct(received, context), dtype=np.float64)
    if executed.shape != np.shape(received):
        raise ConfigError(f"{type(defence).__name__}.correct returned shape {executed.shape}; expected "
                          f"{np.shape(received)} (one executed action per received action)")
    return executed


def take_defence_rows(defence: Defence | None, rows: np.ndarray) -> None:
    """``defence.take_rows(rows)`` (nothing without a defence); a defence without ``take_rows`` raises ConfigError
    (the evaluator checks :func:`can_take_rows` first)."""
    if defence is None:
        return
    if not hasattr(defence, "take_rows"):
        raise ConfigError(f"{type(defence).__name__} has no take_rows(rows); it cannot drop envs")
    defence.take_rows(rows)


def can_take_rows(controller: Any) -> bool:
    """Whether ``controller`` and the defence it flies can drop envs (both implement ``take_rows``): the
    evaluator stops flying finished episodes only then. A controller that wraps its defence names the defence
    proper ``inner_defence`` (:class:`~asgard.deploy.onboard.OnboardBatchController`)."""
    if not hasattr(controller, "take_rows"):
        return False
    defence = getattr(controller, "inner_defence", getattr(controller, "defence", None))
    return defence is None or hasattr(defence, "take_rows")
