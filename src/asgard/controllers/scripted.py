"""A scripted reference controller: a proportional velocity command toward the current target.

Direction channels (pitch, roll, thrust) point at the target; the gain channel is min(1, k * distance), so the
drone flies at the speed limit and slows down inside ``1/k`` metres. It reads the policy observation (the
target relative to the drone sits at ``obs[:, 12:15]``), so it drives any env that a policy drives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asgard.defences.protocol import Defence, DefenceContext, PolicyOutput, take_defence_rows
from asgard.errors import check_positive
from asgard.layout import OBS


@dataclass(frozen=True)
class ScriptedControllerConfig:
    """Scripted controller settings."""

    gain_per_m: float = 2.0
    """Gain channel = min(1, gain_per_m * distance to the target): full speed beyond 1/gain_per_m m, 1/m."""

    def __post_init__(self) -> None:
        check_positive("ScriptedControllerConfig.gain_per_m", self.gain_per_m)


class ScriptedController:
    """Proportional velocity command toward the target; stateless, batched."""

    def __init__(self, config: ScriptedControllerConfig | None = None) -> None:
        self.config = config or ScriptedControllerConfig()

    def reset(self, mask: np.ndarray | None = None) -> None:
        """No memory of its own; a defence given to it (``defence``) starts new episodes in ``mask``."""
        if mask is not None and self.defence is not None:
            self.defence.reset(mask)

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the envs ``rows`` (indices; a repeated one is copied): no memory of its own; the defence's,
        if any."""
        take_defence_rows(self.defence, rows)

    defence: Defence | None = None
    """The defence after the attack point (None by default: no defence)."""

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """Clean actions (N, 4) in [-1, 1] for observations (N, 20) (``privileged`` is ignored)."""
        rel = np.asarray(OBS.get(obs, "target_rel"), dtype=np.float64)
        dist = np.linalg.norm(rel, axis=1)
        action = np.zeros((obs.shape[0], 4))
        action[:, :3] = rel / np.maximum(dist, 1e-9)[:, None]
        action[:, 3] = np.minimum(1.0, self.config.gain_per_m * dist)
        return PolicyOutput(action, DefenceContext(obs=obs))
