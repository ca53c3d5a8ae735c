"""The ASGARD / ARMOR student encoder: an LSTM temporal VAE over the drone's own history, one step per control step.

Paper, Student Phase: ``l_t = E_student(H_t)`` from "the UAV's recent physical state history together with its
own previously executed actions", trained to match the teacher's latent ``l_bar_t`` without the privileged
information x_t. Here:

* **History entry** ``x_k = [o_k (12), a'_{k-1} (4)]`` (:data:`STEP_DIM` = 16, layout
  :data:`asgard.layout.HISTORY_ENTRY`): the physical state at step k and the action the monitor *received* (after
  the attack point, before the monitor) on the step that led to it; ``a'_{-1} = 0`` at an episode's first step.
  The paper's history pairs states with executed actions; ours records the received one, since a monitor that
  restores the clean action hides the bias from a history of executed actions (see :class:`StudentMemory`).
  Pairing each state with the action of the step that led to it means the entry for the current step exists
  when the student must act.
* **Current input** ``c_t = [g_t - p_t (3), a_{t-1} (4), final (1)]`` (:data:`CURRENT_DIM` = 8, layout
  :data:`asgard.layout.CURRENT`): the rest of the policy observation (target relative to the drone, the policy's
  own previous clean action, the final-target flag), read by the heads next to the LSTM's output.
* **Stateful form (deployed, rolled out, evaluated)**: :meth:`StudentEncoder.step` advances the LSTM by one
  entry from the drone's carried ``(h, c)``: one recurrent step per control step. The state starts at zero with
  an episode and is carried until the episode ends (:class:`StudentMemory`).
* **Training form**: :meth:`StudentEncoder.forward_sequences`, truncated BPTT over a stored rollout as rsl_rl
  does for recurrent policies: each env's rollout is split at its episode ends into sequences, they are padded
  to one length, the LSTM runs once over the padded batch from each sequence's initial state (the stored
  ``(h, c)`` at the rollout's start for an env's first sequence, zeros after an episode end) and the outputs are
  unpadded. It computes what the rollout's steps computed (tested to 1e-5); gradients reach back at most one
  rollout (``DistillConfig.n_steps`` = 80 control steps, the paper's "80-step history" read as the BPTT length).
* **Normalisation** (inside the module, so a deployed artifact carries it): ``o_k`` and ``c_t`` with the
  teacher's observation-normaliser statistics (:meth:`StudentEncoder.set_observation_stats`, stored in
  buffers), received actions divided by a fixed ``action_scale`` (4: attacked values reach +-16), all
  clipped to ``input_clip`` standard deviations like the teacher's normaliser.
* **Outputs** (:class:`StudentOutput`): the latent mean ``mu`` (what the policy and the monitor read), a
  log-variance (temporal VAE; a small KL term regularises it) and attack-class logits (linear head on ``mu``,
  as the teacher's).

Recurrent state tensors are batch-first everywhere outside the LSTM call: ``h`` and ``c`` are each
``(B, layers, hidden)``, so a mask or a row chunk indexes dim 0 (:class:`StudentMemory`, the onboard pipeline,
the ONNX graph).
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
from asgard.errors import ConfigError, check_rows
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
    "STATE_DIM",
    "STEP_DIM",
    "Hidden",
    "SequenceIndex",
    "StudentEncoder",
    "StudentEncoderConfig",
    "StudentMemory",
    "StudentOutput",
    "lstm_sequences",
    "sequence_index",
]

STEP_DIM = HISTORY_ENTRY.dim
"""Size of one history entry ``[o_k, a'_{k-1}]`` (16, :data:`asgard.layout.HISTORY_ENTRY`)."""
CURRENT_DIM = CURRENT.dim
"""Size of the current input ``[g_t - p_t, a_{t-1}, final]`` (8, :data:`asgard.layout.CURRENT`): the
observation after o_t."""
Hidden = tuple[torch.Tensor, torch.Tensor]
"""An LSTM state ``(h, c)``, each ``(B, layers, hidden)`` (batch first)."""


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class StudentEncoderConfig:
    """Architecture and input scaling of :class:`StudentEncoder`."""

    lstm_hidden: int = 48
    """LSTM hidden size, units (36 k onboard parameters in all with the default heads; budget 100 k)."""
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
        for name, minimum in (("lstm_hidden", 1), ("lstm_layers", 1), ("latent_dim", 1),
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



# ----------------------------------------------------------------------------- per-env recurrent state
class StudentMemory:
    """The student's recurrent state for a batch of N drones: the LSTM ``(h, c)`` and the last received action.

    Per control step: :meth:`entry` pairs the new physical state with the action recorded by the previous
    :meth:`record_received` (the history entry the LSTM reads), the owner advances :attr:`hidden` with
    :meth:`StudentEncoder.step`, then :meth:`record_received` takes the action at the monitor's input (the
    received, possibly attacked action; for ARMOR, which has no monitor, that is also the executed one). Why the
    received and not the corrected action: when the monitor restores the clean action, the states that follow
    look unattacked, so a history of executed actions hides the very bias the student latent must carry for the
    monitor (measured: an ASGARD student monitor trained that way left 1.47x the bias under the roll attack,
    worse than no defence); the received actions show it directly. :meth:`reset` zeroes the state of the envs
    whose episode ended, and only theirs.

    Args:
        num_envs: N.
        cfg: the encoder's architecture (its LSTM layers and hidden size).
    """

    def __init__(self, num_envs: int, cfg: StudentEncoderConfig) -> None:
        n = check_positive_int("StudentMemory.num_envs", num_envs)
        self.num_envs = n
        shape = (n, cfg.lstm_layers, cfg.lstm_hidden)
        self.h = torch.zeros(shape)
        """``(N, layers, hidden)`` LSTM hidden state."""
        self.c = torch.zeros(shape)
        """``(N, layers, hidden)`` LSTM cell state."""
        self.prev_received = torch.zeros(n, NUM_CHANNELS)
        """``(N, 4)`` received action of the last step (action units; 0 at an episode's start)."""

    @property
    def hidden(self) -> Hidden:
        """``(h, c)``, each ``(N, layers, hidden)``."""
        return self.h, self.c

    @hidden.setter
    def hidden(self, value: Hidden) -> None:
        h, c = value
        if h.shape != self.h.shape or c.shape != self.c.shape:
            raise ConfigError(f"StudentMemory.hidden: got shapes {tuple(h.shape)}, {tuple(c.shape)}; expected "
                              f"{tuple(self.h.shape)} each (N, layers, hidden)")
        self.h, self.c = h, c

    def entry(self, state: torch.Tensor) -> torch.Tensor:
        """The history entry ``[state (N, 12), previous received action (N, 4)]`` ``(N, 16)`` of this step."""
        if state.shape != (self.num_envs, STATE_DIM):
            raise ConfigError(f"StudentMemory.entry: state has shape {tuple(state.shape)}; "
                              f"expected ({self.num_envs}, {STATE_DIM})")
        return HISTORY_ENTRY.pack(state=state.float(), prev_received=self.prev_received)

    def record_received(self, received: np.ndarray | torch.Tensor) -> None:
        """Remember the action ``(N, 4)`` the monitor received this step (the next entry's action)."""
        r = torch.as_tensor(np.asarray(received), dtype=torch.float32)
        if r.shape != (self.num_envs, NUM_CHANNELS):
            raise ConfigError(f"StudentMemory.record_received: received has shape {tuple(r.shape)}; "
                              f"expected ({self.num_envs}, {NUM_CHANNELS})")
        self.prev_received = r.clone()

    def reset(self, mask: np.ndarray | torch.Tensor) -> None:
        """Zero ``(h, c)`` and the previous received action of the envs in ``mask`` ``(N,)`` bool (new episodes)."""
        m = torch.as_tensor(np.asarray(mask, dtype=bool))
        if m.shape != (self.num_envs,):
            raise ConfigError(f"StudentMemory.reset: mask has shape {tuple(m.shape)}; expected ({self.num_envs},)")
        if bool(m.any()):  # where, not a product: a NaN state (a numerical fault) is cleared too
            self.h = torch.where(m[:, None, None], 0.0, self.h)
            self.c = torch.where(m[:, None, None], 0.0, self.c)
            self.prev_received = torch.where(m[:, None], 0.0, self.prev_received)

    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the envs ``rows`` (indices; a repeated one is copied) and their state, in that
        order (N becomes K)."""
        idx = torch.from_numpy(check_rows("StudentMemory.take_rows", rows, self.num_envs))
        self.h, self.c, self.prev_received = self.h[idx], self.c[idx], self.prev_received[idx]
        self.num_envs = int(idx.shape[0])

    def tensors(self, prefix: str) -> dict[str, torch.Tensor]:
        """The state as named tensors (for checkpoints): ``<prefix>h``, ``<prefix>c``, ``<prefix>prev_received``."""
        return {f"{prefix}{name}": getattr(self, name).clone() for name in ("h", "c", "prev_received")}

    def load(self, tensors: Mapping[str, torch.Tensor], prefix: str, source: str = "checkpoint") -> None:
        """Restore :meth:`tensors` output; a missing key or a wrong shape raises ConfigError."""
        for name in ("h", "c", "prev_received"):
            key, want = prefix + name, getattr(self, name)
            if key not in tensors:
                raise ConfigError(f"{source}: missing key {key!r} (shape {tuple(want.shape)})")
            if tensors[key].shape != want.shape or tensors[key].dtype != want.dtype:
                raise ConfigError(f"{source}: key {key!r} has shape {tuple(tensors[key].shape)} "
                                  f"{tensors[key].dtype}; expected {tuple(want.shape)} {want.dtype}")
            setattr(self, name, tensors[key].clone())


# ----------------------------------------------------------------------------- stored sequences
class SequenceIndex(NamedTuple):
    """Where each step of a ``(T, N)`` rollout lies in its padded sequences (see :func:`sequence_index`).

    Steps are numbered env-major, ``k = n * T + t``.
    """

    seq: torch.Tensor
    """``(N * T,)`` int64: the sequence of step k."""
    pos: torch.Tensor
    """``(N * T,)`` int64: step k's position in its sequence (0 at the sequence's start)."""
    first: torch.Tensor
    """``(N,)`` int64: each env's first sequence (it starts at the rollout's first step)."""
    count: int
    """Number of sequences S."""
    max_len: int
    """Length of the longest sequence, steps (the padded length)."""


def sequence_index(dones: torch.Tensor) -> SequenceIndex:
    """Split each env's rollout at its episode ends into sequences.

    Args:
        dones: ``(T, N)`` bool, True where the episode ended at that step (the next step starts a new one); the
            last step's value does not matter (the rollout ends there anyway).
    """
    if dones.ndim != 2 or dones.dtype != torch.bool:
        raise ConfigError(f"sequence_index: dones has shape {tuple(dones.shape)} dtype {dones.dtype}; "
                          "expected (T, N) bool")
    t, n = dones.shape
    start = torch.zeros(n, t, dtype=torch.bool)
    start[:, 0] = True
    start[:, 1:] = dones.T[:, :-1]
    flat = start.reshape(-1)  # (N * T,) env-major
    seq = flat.long().cumsum(0) - 1
    begin = torch.nonzero(flat).squeeze(1)  # (S,) the step each sequence starts at
    pos = torch.arange(n * t) - begin[seq]
    return SequenceIndex(seq=seq, pos=pos, first=seq.view(n, t)[:, 0], count=int(begin.shape[0]),
                         max_len=int(pos.max()) + 1)


def lstm_sequences(lstm: nn.LSTM, x: torch.Tensor, hidden: Hidden, dones: torch.Tensor) -> torch.Tensor:
    """A time-first LSTM over stored ``(T, N)`` steps whose state is zeroed after each episode end, in one call.

    Each env's steps are split at its episode ends (:func:`sequence_index`), the sequences padded to one length
    and run from their initial states (``hidden`` for an env's first sequence, zeros after an episode end), and
    the outputs unpadded: what stepping the LSTM one step at a time, zeroing the state where an episode ended,
    gives (to float rounding).

    Args:
        lstm: the LSTM (``batch_first=False``).
        x: ``(T, N, input)`` inputs of every step.
        hidden: ``(h, c)`` of each env before its first step, each ``(N, layers, hidden)``.
        dones: ``(T, N)`` bool, True where the episode ended at that step.

    Returns:
        The LSTM output of every step, flat ``(T * N, hidden)`` in row ``t * N + n``.
    """
    t, n = x.shape[:2]
    idx = sequence_index(dones)
    flat = x.transpose(0, 1).reshape(n * t, x.shape[2])  # env-major steps
    padded = flat.new_zeros(idx.max_len, idx.count, x.shape[2])  # (T_max, S, input), each sequence from position 0
    padded[idx.pos, idx.seq] = flat
    h0, c0 = (flat.new_zeros(idx.count, *h.shape[1:]).index_copy(0, idx.first, h) for h in hidden)  # (S, L, H)
    out, _ = lstm(padded, (h0.transpose(0, 1).contiguous(), c0.transpose(0, 1).contiguous()))
    summary = out[idx.pos, idx.seq]  # (N * T, hidden): the causal LSTM never reads a sequence's padding
    return summary.view(n, t, -1).transpose(0, 1).reshape(t * n, -1)


# ----------------------------------------------------------------------------- module
class StudentEncoder(nn.Module):
    """LSTM temporal VAE ``(entry (B, 16), current (B, 8), (h, c)) -> (StudentOutput, (h, c))`` (see the module
    docstring).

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
        self.out_dim = cfg.latent_dim
        self.lstm = nn.LSTM(STEP_DIM, cfg.lstm_hidden, cfg.lstm_layers)  # time first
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
    def check_hidden(self, hidden: Hidden, batch: int, where: str) -> None:
        """Raise :class:`ConfigError` unless ``hidden`` is ``(h, c)``, each ``(batch, layers, hidden)``."""
        want = (batch, self.cfg.lstm_layers, self.cfg.lstm_hidden)
        if len(hidden) != 2 or any(tuple(x.shape) != want for x in hidden):
            raise ConfigError(f"{where}: hidden has shapes {[tuple(x.shape) for x in hidden]}; expected (h, c), each "
                              f"{want} (B, StudentEncoderConfig.lstm_layers, StudentEncoderConfig.lstm_hidden)")

    # ---- forward ----
    def _heads(self, summary: torch.Tensor, current: torch.Tensor) -> StudentOutput:
        x = torch.cat((summary, self.normalize_current(current)), dim=-1)  # (B, hidden + 8)
        y, d = self.head(x), self.out_dim  # (B, 2D); slices, not chunk(): 2 ONNX nodes instead of 6
        mu, logvar = y[:, :d], y[:, d:]  # (B, D), (B, D)
        return StudentOutput(mu=mu, logvar=logvar.clamp(*LOGVAR_RANGE), class_logits=self.classifier(mu))

    def zero_hidden(self, batch: int) -> Hidden:
        """A zero LSTM state ``(h, c)``, each ``(B, layers, hidden)``."""
        shape = (batch, self.cfg.lstm_layers, self.cfg.lstm_hidden)
        return torch.zeros(shape), torch.zeros(shape)

    def step(self, entry: torch.Tensor, current: torch.Tensor, hidden: Hidden) -> tuple[StudentOutput, Hidden]:
        """The stateful form: one LSTM step from ``hidden``.

        Args:
            entry: ``(B, 16)`` raw history entry ``[o_t, a'_{t-1}]``.
            current: ``(B, 8)`` raw current input ``[g_t - p_t, a_{t-1}, final]``.
            hidden: ``(h, c)`` before this step, each ``(B, layers, hidden)`` (zeros at an episode's start).

        Returns:
            The output at this step (each ``(B, ...)``) and the new ``(h, c)``.
        """
        if entry.ndim != 2 or entry.shape[1] != STEP_DIM:
            raise ConfigError(f"StudentEncoder.step: entry has shape {tuple(entry.shape)}; expected (B, {STEP_DIM}) "
                              "[o_t (12), received action (4)]")
        b = entry.shape[0]
        if current.shape != (b, CURRENT_DIM):
            raise ConfigError(f"StudentEncoder.step: current has shape {tuple(current.shape)}; expected ({b}, "
                              f"{CURRENT_DIM}): [target - position (3), previous action (4), final-target flag (1)]")
        self.check_hidden(hidden, b, "StudentEncoder.step")
        h, c = (x.transpose(0, 1).contiguous() for x in hidden)  # (layers, B, hidden)
        out, (h, c) = self.lstm(self.normalize_steps(entry)[None], (h, c))  # (1, B, hidden)
        return self._heads(out[0], current), (h.transpose(0, 1), c.transpose(0, 1))

    def forward(self, entry: torch.Tensor, current: torch.Tensor, hidden: Hidden) -> tuple[StudentOutput, Hidden]:
        """:meth:`step`."""
        return self.step(entry, current, hidden)

    def forward_sequences(
        self, entries: torch.Tensor, currents: torch.Tensor, hidden: Hidden, dones: torch.Tensor
    ) -> StudentOutput:
        """The training form: truncated BPTT over a stored ``(T, N)`` rollout (see the module docstring).

        Args:
            entries: ``(T, N, 16)`` raw history entries of every step.
            currents: ``(T, N, 8)`` raw current inputs.
            hidden: ``(h, c)`` of each env at the rollout's first step, each ``(N, layers, hidden)``.
            dones: ``(T, N)`` bool, True where the episode ended at that step (the env's state was zeroed before
                the next step).

        Returns:
            The output of every step, flat ``(T * N, ...)`` in row ``t * N + n`` (the order of the rollout's
            fields reshaped ``(T * N, ...)``): what :meth:`step` gave at each step of the rollout.
        """
        if entries.ndim != 3 or entries.shape[2] != STEP_DIM:
            raise ConfigError(f"StudentEncoder.forward_sequences: entries has shape {tuple(entries.shape)}; "
                              f"expected (T, N, {STEP_DIM})")
        t, n = entries.shape[:2]
        if currents.shape != (t, n, CURRENT_DIM) or dones.shape != (t, n):
            raise ConfigError(f"StudentEncoder.forward_sequences: currents {tuple(currents.shape)} and dones "
                              f"{tuple(dones.shape)} must be ({t}, {n}, {CURRENT_DIM}) and ({t}, {n})")
        self.check_hidden(hidden, n, "StudentEncoder.forward_sequences")
        summary = lstm_sequences(self.lstm, self.normalize_steps(entries), hidden, dones)
        return self._heads(summary, currents.reshape(t * n, CURRENT_DIM))
