"""The blind monitor: a learned defence on the actuator side that reads only received commands and sensed states.

Under the ``blind-monitor`` threat model (:mod:`asgard.threat`) the defence is physically apart from the policy:
it reads the received command a'_t and the sensed physical state o_t, nothing of the policy (no latent, no clean
action, no previous command, no target). This monitor keeps its own window of the last ``history_steps`` pairs
``(o_k, a'_k)`` per drone and maps it through an MLP to a correction of a base command: ``executed = base(a'_t) +
net(window)``, the base being the received command itself (``BlindMonitorConfig.base = received``, the first form)
or the received command cut to the policy's box [-1, 1] (``clipped``: the trivial blind rule ``clip`` as the
starting point, so the net learns only where the box is not enough). Per pair it
reads the sensed state less the horizontal position (z, roll, pitch, yaw, the velocity and the body rates: the
horizontal position is the mission's frame, not the drone's response), the received command and a flag that the
pair exists (0 before the episode's first steps). The last layer starts at zero, so an untrained monitor passes
every command through.

It is trained supervised, the clean action being the target only (never an input), on the rollouts of the
pipeline it defends: :class:`asgard.methods.blind_monitor.BlindMonitorHook` during distillation. What it can learn
is bounded by what the window shows: a bias is not visible in the physical response to the received command
(the drone does what it is told), only in how the received commands differ from what this policy commands in
such states, which the monitor must learn (docs/threat-models.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import torch
from torch import nn

from asgard.algos.normalizer import RunningNormalizer
from asgard.defences.protocol import DefenceContext
from asgard.errors import ConfigError, check_enum, check_rows
from asgard.layout import OBS, STATE
from asgard.nets.actor_critic import Activation, mlp
from asgard.nets.encoder import check_activation, check_positive_int, check_widths
from asgard.nets.invariant import RowFunction, invariant_rows

__all__ = ["BLIND_STATE_COLUMNS", "PAIR_DIM", "BlindBase", "BlindMonitor", "BlindMonitorConfig", "BlindMonitorDefence"]

BLIND_STATE_COLUMNS: tuple[str, ...] = ("z", "roll", "pitch", "yaw", "vx", "vy", "vz", "wx", "wy", "wz")
"""The sensed-state columns a pair holds (:data:`asgard.layout.STATE` names; not the horizontal position)."""
_STATE_IDX = np.array([STATE.names.index(c) for c in BLIND_STATE_COLUMNS])
PAIR_DIM: int = len(BLIND_STATE_COLUMNS) + 4 + 1
"""Values per pair: the sensed-state columns, the received command (4) and the pair-exists flag (15)."""


class BlindBase(str, Enum):
    """What the blind monitor's correction is added to."""

    RECEIVED = "received"
    """The received command a'_t (the first form: an untrained monitor passes every command through)."""
    CLIPPED = "clipped"
    """clip(a'_t, -1, 1), the policy's action box (an untrained monitor is the ``clip`` rule; the window still holds
    the received command as it came)."""


@dataclass(frozen=True)
class BlindMonitorConfig:
    """Architecture of the blind monitor."""

    history_steps: int = 20
    """Pairs (o_k, a'_k) in the window, the current one included, control steps (20 at 30 Hz: 0.67 s)."""
    hidden: tuple[int, ...] = field(default=(256, 256))
    """Hidden widths of the MLP, units."""
    activation: Activation = Activation.ELU
    """Hidden nonlinearity."""
    base: BlindBase = BlindBase.RECEIVED
    """What the correction is added to (:class:`BlindBase`): ``received`` or ``clipped``."""

    def __post_init__(self) -> None:
        check_positive_int("BlindMonitorConfig.history_steps", self.history_steps)
        object.__setattr__(self, "base", check_enum("BlindMonitorConfig.base", self.base, BlindBase))
        object.__setattr__(self, "hidden", check_widths("BlindMonitorConfig.hidden", self.hidden))
        object.__setattr__(self, "activation", check_activation("BlindMonitorConfig.activation", self.activation))

    @property
    def input_dim(self) -> int:
        """Width of the flat window, values."""
        return self.history_steps * PAIR_DIM


class BlindMonitor(nn.Module):
    """``window (B, history_steps * PAIR_DIM) -> executed (B, 4)``: the base of the current received command
    (:attr:`BlindMonitorConfig.base`) plus a correction.

    A pair is ``[state columns, received, exists]``, the newest (current) pair first, so the current received
    command is ``window[:, 10:14]``. The window's running statistics are a buffer (saved with the weights).
    """

    def __init__(self, cfg: BlindMonitorConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or BlindMonitorConfig()
        self.normalizer = RunningNormalizer(cfg.input_dim)
        """Running statistics of the window (updated from the training rollouts)."""
        self.net = mlp(cfg.input_dim, cfg.hidden, 4, cfg.activation)
        last = self.net[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        """The executed action ``(B, 4)``: the base of the current received command plus the correction."""
        received = window[:, len(BLIND_STATE_COLUMNS):len(BLIND_STATE_COLUMNS) + 4]
        if self.cfg.base is BlindBase.CLIPPED:
            received = received.clamp(-1.0, 1.0)
        return received + self.net(self.normalizer(window).float())


class BlindMonitorDefence:
    """A :class:`BlindMonitor` as a :class:`~asgard.defences.Defence`, with its window of pairs per drone.

    It reads ``context.obs``'s state columns and the received command only (a blind context's other columns are
    NaN and it has no latent: :func:`asgard.threat.blind_context`). ``last_window`` is the window of the last
    call (the training hook stores it).

    Args:
        monitor: the network.
        chunk: evaluate in fixed chunks of this many rows (:func:`asgard.nets.invariant.invariant_rows`), so a
            drone's executed action does not depend on the batch it flies in; None: one call over the batch.
    """

    def __init__(self, monitor: BlindMonitor, chunk: int | None = None) -> None:
        self.monitor, self.chunk = monitor, chunk
        self._rows = RowFunction(monitor, monitor)
        self.window = np.zeros((0, monitor.cfg.history_steps, PAIR_DIM), dtype=np.float32)
        """``(N, history_steps, PAIR_DIM)`` each drone's pairs, newest first (zeros where none yet)."""
        self.last_window: torch.Tensor | None = None
        """``(N, history_steps * PAIR_DIM)`` the flat window of the last :meth:`correct`."""

    def reset(self, mask: np.ndarray) -> None:
        """Empty the windows of the drones in ``mask`` ``(N,)`` (allocates them for N drones on first use)."""
        mask = np.asarray(mask, dtype=bool)
        if self.window.shape[0] != mask.shape[0]:
            self.window = np.zeros((mask.shape[0], *self.window.shape[1:]), dtype=np.float32)
        self.window[mask] = 0.0

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the drones ``rows`` (indices; a repeated one is copied) and their windows, in that order."""
        self.window = self.window[check_rows("BlindMonitorDefence.take_rows", rows, self.window.shape[0])]

    def push(self, received: np.ndarray, context: DefenceContext) -> torch.Tensor:
        """Add this step's pair ``(o_t, a'_t)`` to every window; returns the flat windows ``(N, input_dim)``."""
        received = np.asarray(received, dtype=np.float32)
        n = received.shape[0]
        if received.shape != (n, 4):
            raise ConfigError(f"BlindMonitorDefence: received has shape {received.shape}; expected (N, 4)")
        if self.window.shape[0] != n:
            self.reset(np.ones(n, dtype=bool))
        state = np.asarray(OBS.get(context.obs, "state"), dtype=np.float32)[:, _STATE_IDX]
        pair = np.concatenate([state, received, np.ones((n, 1), np.float32)], axis=1)
        self.window = np.concatenate([pair[:, None], self.window[:, :-1]], axis=1)
        return torch.from_numpy(self.window.reshape(n, -1).copy())

    @torch.no_grad()
    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        """The executed action ``(N, 4)``, float64, from the window that ends with this step's pair."""
        self.last_window = window = self.push(received, context)
        if self.chunk is None:
            return self.monitor(window).numpy().astype(np.float64)
        executed = invariant_rows(self._rows, window, chunk=self.chunk)
        return executed.numpy().astype(np.float64)
