"""The ``clip`` reference defence: the received command cut back to the policy's own action box.

``executed = clip(received, -1, 1)`` (:data:`asgard.nets.ACTION_BOUND`). The policy's actions leave it clipped to
that box and the attack point does not clip (shared/DESIGN.md: a pitch bias of 4 must dominate the direction), so
any received value outside the box is partly bias. This rule needs nothing but the received command: no latent, no
stored command, no model, so it is allowed under every threat model, ``blind-monitor`` included. It is the first
thing a defender would try, and the floor a learned defence has to clear to add anything: per channel,
``|clip(r) - c| <= |r - c|`` for every clean ``c`` in the box, so it never moves a command further from the clean
one. Its reach is what a bias leaves inside the box: a Table 1 gain bias (up to +-15 on a command in [-1, 1]) is
mostly outside and is undone in speed (v* reads ``|a3|``), a roll bias (+-1) mostly inside and barely touched.
"""

from __future__ import annotations

import numpy as np

from asgard.defences.protocol import DefenceContext, PassThrough
from asgard.nets.actor_critic import ACTION_BOUND

__all__ = ["ClipDefence"]


class ClipDefence(PassThrough):
    """The pass-through cut to the box: executes ``clip(received, -ACTION_BOUND, ACTION_BOUND)`` (no memory, as
    :class:`~asgard.defences.PassThrough`; module docstring)."""

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The received actions ``(N, 4)`` clipped to the policy's box, float64 (``context`` is not read)."""
        return np.clip(np.asarray(received, dtype=np.float64), -ACTION_BOUND, ACTION_BOUND)
