"""The ASGARD / ARMOR student encoder: an LSTM temporal VAE over the drone's own recent history.

Paper, Student Phase: ``l_t = E_student(H_t)`` from "the UAV's recent physical state history together with its
own previously executed actions", trained to match the teacher's latent ``l_bar_t`` without the privileged
information x_t. Here:

* **History entry** ``x_k = [o_k (12), a'_{k-1} (4)]`` (:data:`STEP_DIM` = 16, layout
  :data:`asgard.layout.HISTORY_ENTRY`): the physical state at step k and the action the monitor *received* (after
  the attack point, before the monitor) on the step that led to it; ``a'_{-1} = 0`` at an episode's first step.
  The paper's history pairs states with executed actions; ours records the received one, since a monitor that
  restores the clean action hides the bias from a history of executed actions (see :class:`HistoryBuffer`).
  Pairing each state with the action of the step that led to it means the entry for the current step exists
  when the student must act.
  The window at step t holds ``x_{t-79}, ..., x_t``: the paper's 80-step history, plus the current state o_t.
* **Current input** ``c_t = [g_t - p_t (3), a_{t-1} (4), final (1)]`` (:data:`CURRENT_DIM` = 8, layout
  :data:`asgard.layout.CURRENT`): the rest of the policy observation (target relative to the drone, the policy's
  own previous clean action, the final-target flag), read by the heads next to the LSTM's summary of the window.
* **Window form (deployed and trained)**: :meth:`StudentEncoder.forward_window` runs the LSTM over the window
  ``(B, 80, 16)`` from a zero state and reads its output at the last *valid* entry. The window is kept oldest
  first; while an episode is younger than 80 steps its ``length < 80`` valid entries fill the front and the
  tail is zero padding that the (causal) LSTM reads only *after* the output it is read at, so padding never
  reaches the latent: a window of ``k`` valid entries gives exactly what stepping the LSTM from a zero state
  over those ``k`` entries gives (:meth:`StudentEncoder.step`; tested to 1e-6). From step 80 on the window
  slides (:func:`push_history`) and the function is "the last 80 steps", not an unbounded recurrence.
* **Stateful form**: :meth:`StudentEncoder.step` advances one LSTM step from a carried ``(h, c)``. It equals
  the window form over an episode's first <= 80 steps; it is provided for that check and for analysis, not
  deployed (after 80 steps it would remember further back than the window it was trained on).
* **Normalisation** (inside the module, so a deployed artifact carries it): ``o_k`` and ``c_t`` with the
  teacher's observation-normaliser statistics (:meth:`StudentEncoder.set_observation_stats`, stored in
  buffers), received actions divided by a fixed ``action_scale`` (4: attacked values reach +-16), all
  clipped to ``input_clip`` standard deviations like the teacher's normaliser.
* **Outputs** (:class:`StudentOutput`): the latent mean ``mu`` (what the policy and the monitor read), a
  log-variance (temporal VAE; a small KL term regularises it) and attack-class logits (linear head on ``mu``,
  as the teacher's).

:class:`HistoryBuffer` keeps the per-env windows of a batch of drones (training rollouts, the evaluator
adapter, the onboard controller); :func:`push_history` is its pure, ONNX-exportable update.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from asgard.attacks.channels import NUM_ATTACK_CLASSES, NUM_CHANNELS
from asgard.errors import ConfigError
from asgard.layout import CURRENT, HISTORY_ENTRY, OBS
from asgard.nets.actor_critic import Activation, mlp
from asgard.nets.encoder import (
    LOGVAR_RANGE,
    check_activation,
    check_positive_int,
    check_widths,
)
from asgard.nets.monitor import STATE_DIM  # size of the physical state o_t (12)

__all__ = [
    "CURRENT_DIM",
    "HISTORY_LEN",
    "STATE_DIM",
    "STEP_DIM",
    "HistoryBuffer",
    "StudentEncoder",
    "StudentEncoderConfig",
    "StudentOutput",
    "push_history",
]

STEP_DIM = HISTORY_ENTRY.dim
"""Size of one history entry ``[o_k, a'_{k-1}]`` (16, :data:`asgard.layout.HISTORY_ENTRY`)."""
CURRENT_DIM = CURRENT.dim
"""Size of the current input ``[g_t - p_t, a_{t-1}, final]`` (8, :data:`asgard.layout.CURRENT`): the
observation after o_t."""
HISTORY_LEN = 80
"""The paper's history length, control steps."""


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class StudentEncoderConfig:
    """Architecture and input scaling of :class:`StudentEncoder`."""

    history_len: int = HISTORY_LEN
    """Window length H, control steps (the paper's 80); a history of another length is a ConfigError."""
    lstm_hidden: int = 48
    """LSTM hidden size, units. The deployed form reruns the LSTM over all 80 entries every control step, so
    its cost grows with hidden^2: the whole onboard step in onnxruntime (one thread, batch 1,
    benchmarks/bench_onboard.py) measured 68 / 83 / 110 us for 32 / 48 / 64 on the shared 2-core dev
    machine while two trainings ran on it; 48 keeps the step under the 100 us target (36 k parameters)."""
    lstm_layers: int = 1
    """Stacked LSTM layers."""
    head_hidden: tuple[int, ...] = (64,)
    """Hidden widths of the MLP ``[LSTM summary, current input] -> [mu, logvar]``, units."""
    activation: Activation = Activation.ELU
    """Nonlinearity of the head MLP (the teacher encoder's)."""
    latent_dim: int = 15
    """Size of the latent l_t; must equal the teacher's (the paper's 15)."""
    num_classes: int = NUM_ATTACK_CLASSES
    """Attack classes y_t predicted from mu (6: none, pitch, roll, thrust, gain, multi)."""
    action_scale: float = 4.0
    """Received actions in the history are divided by this, action units (attacked values reach +-16)."""
    input_clip: float | None = 10.0
    """Normalised inputs are clipped to +-this many standard deviations (the teacher normaliser's clip)."""

    def __post_init__(self) -> None:
        for name, minimum in (("history_len", 1), ("lstm_hidden", 1), ("lstm_layers", 1), ("latent_dim", 1),
                              ("num_classes", 2)):
            value = check_positive_int(f"StudentEncoderConfig.{name}", getattr(self, name), minimum)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "head_hidden", check_widths("StudentEncoderConfig.head_hidden", self.head_hidden))
        object.__setattr__(self, "activation", check_activation("StudentEncoderConfig.activation", self.activation))
        a = self.action_scale
        if isinstance(a, bool) or not isinstance(a, int | float) or not math.isfinite(a) or a <= 0:
            raise ConfigError(f"StudentEncoderConfig.action_scale={a!r} must be a finite number > 0, action units")
        object.__setattr__(self, "action_scale", float(a))
        c = self.input_clip
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | float) or not c > 0):
            raise ConfigError(f"StudentEncoderConfig.input_clip={c!r} must be a number > 0 or None")


class StudentOutput(NamedTuple):
    """What the student encoder returns; all ``(B, ...)``."""

    mu: torch.Tensor
    """``(B, latent_dim)`` mean latent l_t (the policy's and the monitor's input)."""
    logvar: torch.Tensor
    """``(B, latent_dim)`` log-variance, clamped to :data:`~asgard.nets.encoder.LOGVAR_RANGE`."""
    class_logits: torch.Tensor
    """``(B, num_classes)`` attack-class logits from ``mu``."""


# ----------------------------------------------------------------------------- ring buffer
def push_history(
    history: torch.Tensor, length: torch.Tensor, entry: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Append one entry to oldest-first windows (pure; the ONNX graph uses it too).

    Args:
        history: ``(B, H, D)`` windows, valid entries first.
        length: ``(B,)`` int64 number of valid entries, 0..H.
        entry: ``(B, D)`` the new entry.

    Returns:
        The new windows (entry written at index ``length``, or the window shifted left by one and the entry
        written last when it was full) and the new lengths ``min(length + 1, H)``.
    """
    h = history.shape[1]
    pos = torch.arange(h, dtype=length.dtype, device=length.device)  # (H,)
    slot = (pos[None, :] == length[:, None]).unsqueeze(-1)  # (B, H, 1)
    written = torch.where(slot, entry[:, None, :], history)  # (B, H, D)
    shifted = torch.cat((history[:, 1:], entry[:, None, :]), dim=1)  # (B, H, D)
    full = (length >= h)[:, None, None]  # (B, 1, 1)
    return torch.where(full, shifted, written), torch.clamp(length + 1, max=h)


class HistoryBuffer:
    """Per-env student windows of a batch of N drones, and the last recorded action of each.

    Per control step: :meth:`push` the new physical state (it is paired with the action recorded by the previous
    :meth:`record_received`) before the student acts, then :meth:`record_received` with the action at the
    monitor's input (the received, possibly attacked action; for ARMOR, which has no monitor, that is also the
    executed one). Why the received and not the corrected action: when the monitor restores the clean action,
    the states that follow look unattacked, so a history of executed actions hides the very bias the student
    latent must carry for the monitor (measured: an ASGARD student monitor trained that way left 1.47x the bias
    under the roll attack, worse than no defence); the received actions show it directly. :meth:`reset` empties
    the windows of new episodes (zeros, length 0, previous recorded action 0).

    Args:
        num_envs: N.
        history_len: H.
    """

    def __init__(self, num_envs: int, history_len: int = HISTORY_LEN) -> None:
        n = check_positive_int("HistoryBuffer.num_envs", num_envs)
        h = check_positive_int("HistoryBuffer.history_len", history_len)
        self.num_envs, self.history_len = n, h
        self.history = torch.zeros(n, h, STEP_DIM)  # (N, H, 16) raw entries, valid ones first
        self.length = torch.zeros(n, dtype=torch.int64)  # (N,)
        self.prev_received = torch.zeros(n, NUM_CHANNELS)  # (N, 4) received action of the last step

    def push(self, state: torch.Tensor) -> None:
        """Append ``[state (N, 12), previous received action]`` to every window."""
        if state.shape != (self.num_envs, STATE_DIM):
            raise ConfigError(f"HistoryBuffer.push: state has shape {tuple(state.shape)}; "
                              f"expected ({self.num_envs}, {STATE_DIM})")
        entry = HISTORY_ENTRY.pack(state=state.float(), prev_received=self.prev_received)
        self.history, self.length = push_history(self.history, self.length, entry)

    def record_received(self, received: torch.Tensor | np.ndarray) -> None:
        """Remember the action ``(N, 4)`` the monitor received this step (the next entry's action)."""
        t = torch.as_tensor(np.asarray(received, dtype=np.float32) if isinstance(received, np.ndarray) else received)
        if t.shape != (self.num_envs, NUM_CHANNELS):
            raise ConfigError(f"HistoryBuffer.record_received: shape {tuple(t.shape)}; "
                              f"expected ({self.num_envs}, {NUM_CHANNELS})")
        self.prev_received = t.float().clone()

    def reset(self, mask: np.ndarray | torch.Tensor) -> None:
        """Empty the windows of the envs in ``mask`` (N,) bool."""
        m = torch.as_tensor(np.asarray(mask, dtype=bool))
        if m.shape != (self.num_envs,):
            raise ConfigError(f"HistoryBuffer.reset: mask has shape {tuple(m.shape)}; expected ({self.num_envs},)")
        self.history[m] = 0.0
        self.length[m] = 0
        self.prev_received[m] = 0.0

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        """The buffer as named tensors (for checkpoints)."""
        return {f"{prefix}history": self.history.clone(), f"{prefix}length": self.length.clone(),
                f"{prefix}prev_received": self.prev_received.clone()}

    def load(self, tensors: Mapping[str, torch.Tensor], prefix: str, source: str = "checkpoint") -> None:
        """Restore :meth:`tensors` output; a missing key or a wrong shape raises ConfigError."""
        for name in ("history", "length", "prev_received"):
            key, want = prefix + name, getattr(self, name)
            if key not in tensors:
                raise ConfigError(f"{source}: missing key {key!r} (shape {tuple(want.shape)})")
            if tensors[key].shape != want.shape or tensors[key].dtype != want.dtype:
                raise ConfigError(f"{source}: key {key!r} has shape {tuple(tensors[key].shape)} "
                                  f"{tensors[key].dtype}; expected {tuple(want.shape)} {want.dtype}")
            setattr(self, name, tensors[key].clone())


# ----------------------------------------------------------------------------- module
class StudentEncoder(nn.Module):
    """LSTM temporal VAE ``(window (B, H, 16), current (B, 8)) -> StudentOutput`` (see the module docstring).

    Inputs are raw (SI units, action units); the module normalises them with its buffers ``step_mean``,
    ``step_std`` (16) and ``current_mean``, ``current_std`` (8), which are saved with its state.

    Args:
        cfg: architecture and input scaling.
    """

    step_mean: torch.Tensor
    step_std: torch.Tensor
    current_mean: torch.Tensor
    current_std: torch.Tensor

    def __init__(self, cfg: StudentEncoderConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or StudentEncoderConfig()
        self.cfg = cfg
        self.history_len = cfg.history_len
        self.out_dim = cfg.latent_dim
        self.lstm = nn.LSTM(STEP_DIM, cfg.lstm_hidden, cfg.lstm_layers, batch_first=True)
        self.head = mlp(cfg.lstm_hidden + CURRENT_DIM, cfg.head_hidden, 2 * cfg.latent_dim, cfg.activation)
        self.classifier = mlp(cfg.latent_dim, (), cfg.num_classes, cfg.activation)
        step_std = torch.ones(STEP_DIM)
        step_std[STATE_DIM:] = cfg.action_scale
        self.register_buffer("step_mean", torch.zeros(STEP_DIM))
        self.register_buffer("step_std", step_std)
        self.register_buffer("current_mean", torch.zeros(CURRENT_DIM))
        self.register_buffer("current_std", torch.ones(CURRENT_DIM))

    # ---- normalisation ----
    @torch.no_grad()
    def set_observation_stats(self, mean: torch.Tensor, var: torch.Tensor, eps: float = 1e-8) -> None:
        """Use the (teacher's) 20-d observation statistics for o_t and the current input.

        Args:
            mean: ``(20,)`` observation mean.
            var: ``(20,)`` observation variance (``std = sqrt(var + eps)``, as the teacher's normaliser).
            eps: added to the variance.
        """
        mean, var = torch.as_tensor(mean, dtype=torch.float64), torch.as_tensor(var, dtype=torch.float64)
        width = OBS.dim
        if mean.shape != (width,) or var.shape != (width,):
            raise ConfigError(f"StudentEncoder.set_observation_stats: mean {tuple(mean.shape)} and var "
                              f"{tuple(var.shape)} must both be ({width},), the observation's statistics")
        std = torch.sqrt(var + eps)
        self.step_mean[:STATE_DIM] = mean[:STATE_DIM].float()
        self.step_std[:STATE_DIM] = std[:STATE_DIM].float()
        self.current_mean.copy_(mean[STATE_DIM:].float())
        self.current_std.copy_(std[STATE_DIM:].float())

    def _clip(self, x: torch.Tensor) -> torch.Tensor:
        c = self.cfg.input_clip
        return x if c is None else x.clamp(-c, c)

    def normalize_steps(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised history entries ``(..., 16)``."""
        return self._clip((x - self.step_mean) / self.step_std)

    def normalize_current(self, current: torch.Tensor) -> torch.Tensor:
        """Normalised current input ``(B, 8)``."""
        return self._clip((current - self.current_mean) / self.current_std)

    # ---- checks ----
    def check_window(self, history: torch.Tensor, current: torch.Tensor, length: torch.Tensor | None) -> None:
        """Raise :class:`ConfigError` unless the shapes are ``(B, H, 16)``, ``(B, 8)`` and ``(B,)`` in 1..H."""
        h = self.history_len
        if history.ndim != 3 or history.shape[1] != h or history.shape[2] != STEP_DIM:
            raise ConfigError(
                f"StudentEncoder: history has shape {tuple(history.shape)}; expected (B, {h}, {STEP_DIM}): exactly "
                f"StudentEncoderConfig.history_len={h} steps of [o_t (12), received action (4)]"
            )
        b = history.shape[0]
        if current.shape != (b, CURRENT_DIM):
            raise ConfigError(f"StudentEncoder: current has shape {tuple(current.shape)}; expected ({b}, "
                              f"{CURRENT_DIM}): [target - position (3), previous action (4), final-target flag (1)]")
        if length is not None:
            if length.shape != (b,) or length.dtype not in (torch.int64, torch.int32):
                raise ConfigError(f"StudentEncoder: length has shape {tuple(length.shape)} and dtype "
                                  f"{length.dtype}; expected integers ({b},)")
            if not torch.jit.is_tracing() and bool(((length < 1) | (length > h)).any()):
                raise ConfigError(f"StudentEncoder: length must lie in 1..{h} (valid entries of each window)")

    # ---- forward ----
    def _heads(self, summary: torch.Tensor, current: torch.Tensor) -> StudentOutput:
        x = torch.cat((summary, self.normalize_current(current)), dim=-1)  # (B, hidden + 8)
        mu, logvar = self.head(x).chunk(2, dim=-1)  # (B, D), (B, D)
        return StudentOutput(mu=mu, logvar=logvar.clamp(*LOGVAR_RANGE), class_logits=self.classifier(mu))

    def forward_window(
        self, history: torch.Tensor, current: torch.Tensor, length: torch.Tensor | None = None
    ) -> StudentOutput:
        """The windowed form: the LSTM over each window from a zero state, read at its last valid entry.

        Args:
            history: ``(B, H, 16)`` raw entries ``[o_k, a'_{k-1}]``, oldest first, valid ones first.
            current: ``(B, 8)`` raw ``[g_t - p_t, a_{t-1}, final]``.
            length: ``(B,)`` valid entries per window, 1..H (None: every window is full).
        """
        self.check_window(history, current, length)
        out, _ = self.lstm(self.normalize_steps(history))  # (B, H, hidden)
        if length is None:
            summary = out[:, -1]
        else:
            rows = torch.arange(history.shape[0], device=history.device)
            summary = out[rows, length.long() - 1]  # (B, hidden)
        return self._heads(summary, current)

    def forward(self, history: torch.Tensor, current: torch.Tensor, length: torch.Tensor | None = None) -> torch.Tensor:
        """Mean latent ``(B, latent_dim)`` of :meth:`forward_window`."""
        return self.forward_window(history, current, length).mu

    def zero_hidden(self, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """A zero LSTM state ``(h, c)``, each ``(layers, B, hidden)``."""
        shape = (self.cfg.lstm_layers, batch, self.cfg.lstm_hidden)
        return torch.zeros(shape), torch.zeros(shape)

    def step(
        self, entry: torch.Tensor, current: torch.Tensor, hidden: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[StudentOutput, tuple[torch.Tensor, torch.Tensor]]:
        """The stateful form: one LSTM step from ``hidden`` (None: zeros).

        Args:
            entry: ``(B, 16)`` raw history entry ``[o_t, a'_{t-1}]``.
            current: ``(B, 8)`` raw current input.
            hidden: ``(h, c)`` from the previous call, each ``(layers, B, hidden)``.

        Returns:
            The output at this step and the new ``(h, c)``.
        """
        if entry.ndim != 2 or entry.shape[1] != STEP_DIM:
            raise ConfigError(f"StudentEncoder.step: entry has shape {tuple(entry.shape)}; expected (B, {STEP_DIM})")
        if current.shape != (entry.shape[0], CURRENT_DIM):
            raise ConfigError(f"StudentEncoder.step: current has shape {tuple(current.shape)}; "
                              f"expected ({entry.shape[0]}, {CURRENT_DIM})")
        hidden = hidden if hidden is not None else self.zero_hidden(entry.shape[0])
        out, new_hidden = self.lstm(self.normalize_steps(entry)[:, None, :], hidden)  # (B, 1, hidden)
        return self._heads(out[:, 0], current), new_hidden
