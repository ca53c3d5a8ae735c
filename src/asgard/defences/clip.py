"""The ``clip`` reference defence: the received command cut back to the policy's own action box.

``executed = clip(received, -1, 1)`` (:data:`asgard.nets.ACTION_BOUND`). The policy's actions leave it clipped to
that box and the attack point does not clip (shared/DESIGN.md: a pitch bias of 4 must dominate the direction), so
any received value outside the box is partly bias. This rule needs nothing but the received command: no latent, no
stored command, no model, so it is allowed under every threat model, ``blind-monitor`` included. It is the first
thing a defender would try, and the floor a learned defence has to clear to add anything: per channel,
``|clip(r) - c| <= |r - c|`` for every clean ``c`` in the box, so it never moves a command further from the clean
one. Its reach is what a bias leaves inside the box: a Table 1 gain bias (up to +-15 on a command in [-1, 1]) is
mostly outside and is undone in speed (v* reads ``|a3|``), a roll bias (+-1) mostly inside and barely touched.

:class:`ClippedDefence` puts the same box after another defence (``own+clip``).
"""

from __future__ import annotations

import numpy as np

from asgard.defences.protocol import Defence, DefenceContext, PassThrough, apply_defence, take_defence_rows
from asgard.nets.actor_critic import ACTION_BOUND

__all__ = ["ClipDefence", "ClippedDefence"]


class ClipDefence(PassThrough):
    """The pass-through cut to the box: executes ``clip(received, -ACTION_BOUND, ACTION_BOUND)`` (no memory, as
    :class:`~asgard.defences.PassThrough`; module docstring)."""

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The received actions ``(N, 4)`` clipped to the policy's box, float64 (``context`` is not read)."""
        return np.clip(np.asarray(received, dtype=np.float64), -ACTION_BOUND, ACTION_BOUND)


class ClippedDefence:
    """Another defence with its output cut to the box: executes ``clip(inner.correct(received, context), -1, 1)``.

    The defence called ``own+clip`` (:mod:`asgard.defences.registry`): a learned monitor trained to output the clean
    action (which lies in the box) gains the box as a prior it may not have learned, e.g. the blind monitor under
    large gain biases. Per channel the clip never moves the inner defence's output further from any clean command in
    the box, so it can only cut an error, and it reads nothing more than the inner defence does. The inner
    defence's memory is its own (it records what it read, not what executed), so reset and take_rows pass through.
    """

    def __init__(self, inner: Defence) -> None:
        self.inner = inner

    def reset(self, mask: np.ndarray) -> None:
        """The inner defence's reset."""
        self.inner.reset(mask)

    def take_rows(self, rows: np.ndarray) -> None:
        """The inner defence's take_rows (a ConfigError if it has none)."""
        take_defence_rows(self.inner, rows)

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The inner defence's executed actions ``(N, 4)`` clipped to the policy's box, float64."""
        return np.clip(apply_defence(self.inner, received, context), -ACTION_BOUND, ACTION_BOUND)
