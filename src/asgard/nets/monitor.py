"""The ASGARD expected-state head F and the monitor M (paper, Teacher Phase; the student reuses both).

* :class:`ExpectedStateHead`: ``s_hat_{t+1} = F(l_t)``, the physical state the drone should reach one control
  step after the policy's *clean* action. It predicts the change of the 12-d physical state
  o_t = [x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz] over that step, divided by a fixed per-dimension
  scale (:attr:`ExpectedStateConfig.delta_scale`), not the absolute state: the absolute position is
  unbounded and the latent already encodes o_t, so the delta carries the same information at O(1) scale.
  :meth:`ExpectedStateHead.target` builds the regression target from (s_t, s_{t+1}^clean),
  :meth:`ExpectedStateHead.next_state` turns a prediction back into an absolute state.
* :class:`Monitor`: ``a_tilde = M(l_t, a'_t, s_hat_{t+1})`` maps the received (possibly attacked) action to
  the corrected one that is executed. Three forms (``MonitorConfig.residual``, ``MonitorConfig.gated``):

  - residual (the default): ``a' + MLP(l, a', s_hat)`` with a zero-initialised last layer, so an untrained
    monitor is the identity on actions;
  - direct: ``MLP(l, a', s_hat)``, the corrected action itself;
  - gated: ``a' + g * (a_hat - a')`` with an anchor ``a_hat = MLP_a(l, s_hat)``, the action the latent implies
    (it never reads a'), and a per-channel gate ``g_c = G(|a'_c - a_hat_c|)`` in (0, 1), one small MLP shared by
    the four channels. The gate reads only how far the received action is from the anchor, the same function on
    every channel, so a gate trained to open on one channel's attacks opens on another's, and a received action
    that agrees with the anchor passes (almost) unchanged. The anchor has its own loss to the clean action
    (:meth:`Monitor.anchor`), so it learns on clean steps too, where the gate is shut.

  The output is *not* clipped: the velocity actuator path caps the commanded speed itself, and a clip at +-1
  would make a monitor that must undo a +-15 gain bias depend on saturation instead of on the correction.
* Losses (:func:`monitor_loss`: MSE or L1, :meth:`ExpectedStateHead.loss`: MSE) are unweighted; the method
  preset that sums them into the PPO loss owns their weights. Diagnostics (:func:`monitor_diagnostics` and its
  pieces) are detached and for logging only.

Gradient routing. ``detach_inputs`` cuts the gradient of these heads' losses at their inputs, so the loss trains
only the head's own parameters, never the encoder or (through it) the policy. It is on by default in both
configs, and the methods choose: the ASGARD teacher turns it *off* for the monitor
(``TeacherConfig.monitor``: the monitor loss trains the encoder too, end to end as the paper trains it, and its
weight sets the monitor's share of the encoder's gradient) and keeps the expected-state head's input detached;
the student monitor keeps it on (its loss never reaches the student encoder).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from asgard.attacks.channels import CHANNELS, NUM_CHANNELS
from asgard.errors import ConfigError
from asgard.nets.actor_critic import Activation, mlp
from asgard.nets.encoder import check_activation, check_widths

__all__ = [
    "ANGLE_DIMS",
    "DEFAULT_DELTA_SCALE",
    "MONITOR_LOSSES",
    "STATE_DIM",
    "ExpectedStateConfig",
    "ExpectedStateHead",
    "Monitor",
    "MonitorConfig",
    "mean_correction",
    "monitor_diagnostics",
    "monitor_loss",
    "passthrough_error",
    "restoration_error",
    "wrap_angle",
]

STATE_DIM: int = 12
"""Size of the physical state o_t [x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz] (the first 12
observation entries, ``asgard.tasks.waypoint.OBS_FIELDS``)."""

ANGLE_DIMS: slice = slice(3, 6)
"""Columns of o_t holding Euler angles (roll, pitch, yaw), rad: their differences are wrapped."""

DEFAULT_DELTA_SCALE: tuple[float, ...] = (
    0.01, 0.01, 0.01,
    0.02, 0.02, 0.02,
    0.02, 0.02, 0.02,
    1.0, 1.0, 1.0,
)  # fmt: skip
"""Default per-dimension scale of one control step's state change (units of o_t: m, rad, m/s, rad/s).

Chosen so a typical step's normalised delta is O(1). At 30 Hz a clean command moves the drone at most
speed_limit = 0.25 m/s, i.e. < 0.83 cm per step (measured with the batched sim and a target-seeking policy:
std 0.5-0.6 cm, p99 1.0 cm in x/y; gain attacks raise it up to ~12 cm, 12 units, still well-scaled), hence
0.01 m. Measured angle changes per step: std 0.02 rad (p99 0.045-0.06), hence 0.02 rad. Velocity changes:
std 0.01-0.05 m/s (vz the largest under jittery actions), hence 0.02 m/s. Angular-rate changes: std 1.0-1.2
rad/s (the velocity PID's attitude loop oscillates by about +-1.5 rad/s at ~5 Hz even under a constant
command), hence 1.0 rad/s rather than a smaller value that would make the rates dominate the MSE."""


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """Wrap angles (rad) to [-pi, pi)."""
    return torch.remainder(x + math.pi, 2.0 * math.pi) - math.pi


def _check_scale(field: str, value: Any, length: int | None) -> tuple[float, ...]:
    try:
        scale = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{field}={value!r} must be a sequence of {length} positive numbers") from None
    if length is not None and len(scale) != length:
        raise ConfigError(
            f"{field} has {len(scale)} values; expected {length} (one per o_t entry: x, y, z, roll, pitch, yaw, "
            f"vx, vy, vz, wx, wy, wz)"
        )
    if not all(math.isfinite(v) and v > 0 for v in scale):
        raise ConfigError(f"{field}={scale} must hold finite numbers > 0")
    return scale


def _check_shape(field: str, t: torch.Tensor, width: int) -> None:
    if t.ndim != 2 or t.shape[-1] != width:
        raise ConfigError(f"{field} has shape {tuple(t.shape)}; expected (N, {width})")


# ----------------------------------------------------------------------------- expected-state head
@dataclass(frozen=True)
class ExpectedStateConfig:
    """Architecture and target scaling of :class:`ExpectedStateHead`."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the MLP latent -> normalised state delta, units."""
    activation: Activation = Activation.ELU
    """Hidden-layer nonlinearity."""
    delta_scale: tuple[float, ...] = DEFAULT_DELTA_SCALE
    """Per-dimension scale dividing s_{t+1}^clean - s_t, 12 positive values in units of o_t (m, rad, m/s,
    rad/s); see :data:`DEFAULT_DELTA_SCALE` for why these values."""
    detach_inputs: bool = True
    """Cut the gradient at the latent, so the state loss trains only this head (not the encoder/policy)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", check_widths("ExpectedStateConfig.hidden", self.hidden))
        object.__setattr__(self, "activation", check_activation("ExpectedStateConfig.activation", self.activation))
        object.__setattr__(
            self, "delta_scale", _check_scale("ExpectedStateConfig.delta_scale", self.delta_scale, STATE_DIM)
        )
        if not isinstance(self.detach_inputs, bool):
            raise ConfigError(f"ExpectedStateConfig.detach_inputs={self.detach_inputs!r} must be True or False")


class ExpectedStateHead(nn.Module):
    """F: latent ``(N, latent_dim)`` -> normalised clean state change ``(N, 12)``.

    Args:
        latent_dim: size of the latent it reads (the encoder's ``out_dim``).
        cfg: architecture and target scaling.
    """

    delta_scale: torch.Tensor

    def __init__(self, latent_dim: int, cfg: ExpectedStateConfig | None = None) -> None:
        super().__init__()
        cfg = cfg or ExpectedStateConfig()
        if isinstance(latent_dim, bool) or not isinstance(latent_dim, int) or latent_dim <= 0:
            raise ConfigError(f"ExpectedStateHead: latent_dim={latent_dim!r} must be a positive integer")
        self.cfg = cfg
        self.latent_dim = int(latent_dim)
        self.out_dim = STATE_DIM
        self.net = mlp(self.latent_dim, cfg.hidden, STATE_DIM, cfg.activation)
        self.register_buffer("delta_scale", torch.tensor(cfg.delta_scale, dtype=torch.float32), persistent=False)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Predicted normalised delta ``(N, 12)`` (the monitor's ``expected_state`` input)."""
        _check_shape("ExpectedStateHead: latent", latent, self.latent_dim)
        if self.cfg.detach_inputs:
            latent = latent.detach()
        return self.net(latent)

    def target(self, state_t: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """Regression target ``(s_{t+1}^clean - s_t) / delta_scale`` ``(N, 12)``, angle differences wrapped.

        Args:
            state_t: ``(N, 12)`` physical state o_t (raw units, not the running-normalised observation).
            next_state: ``(N, 12)`` state after one control step with the policy's clean action.
        """
        _check_shape("ExpectedStateHead.target: state_t", state_t, STATE_DIM)
        _check_shape("ExpectedStateHead.target: next_state", next_state, STATE_DIM)
        delta = next_state - state_t  # (N, 12)
        delta = torch.cat((delta[:, :3], wrap_angle(delta[:, ANGLE_DIMS]), delta[:, 6:]), dim=-1)
        return delta / self.delta_scale.to(delta)

    def next_state(self, state_t: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
        """Absolute predicted next state ``(N, 12)`` from o_t and a prediction (angles wrapped to [-pi, pi))."""
        _check_shape("ExpectedStateHead.next_state: state_t", state_t, STATE_DIM)
        _check_shape("ExpectedStateHead.next_state: pred", pred, STATE_DIM)
        s = state_t + pred * self.delta_scale.to(pred)  # (N, 12)
        return torch.cat((s[:, :3], wrap_angle(s[:, ANGLE_DIMS]), s[:, 6:]), dim=-1)

    @staticmethod
    def loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """L_state: MSE between prediction and target, mean over rows and the 12 dims (unweighted)."""
        if pred.shape != target.shape:
            raise ConfigError(f"ExpectedStateHead.loss: pred {tuple(pred.shape)} != target {tuple(target.shape)}")
        return nn.functional.mse_loss(pred, target)


# ----------------------------------------------------------------------------- monitor
_GATE_INIT_BIAS = -4.0
"""Initial bias of the gate's last layer: sigmoid(-4) = 0.018 plus what its small default-initialised weights
add, so an untrained gated monitor passes actions near its anchor almost unchanged (the residual form's zero
init passes every action exactly)."""

@dataclass(frozen=True)
class MonitorConfig:
    """Architecture of :class:`Monitor`."""

    hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the monitor MLP, units (the paper's "lightweight MLP")."""
    activation: Activation = Activation.ELU
    """Hidden-layer nonlinearity."""
    action_scale: float = 4.0
    """Action units per network unit: the received action is divided by it on the way in and the network's
    output multiplied by it on the way out. Attacked values reach +-16 (a +-15 gain bias on a [-1, 1]
    action) and clean ones +-1, so 4 keeps both inputs and the corrections the net must produce O(1)."""
    residual: bool = True
    """Output ``received + correction`` with the last layer zero-initialised (an untrained monitor passes
    actions through exactly); False outputs the corrected action directly (default init)."""
    gated: bool = False
    """The gated form (module docstring): ``received + g * (anchor - received)``; needs ``residual=True`` (it
    is a residual form whose correction is gated). Its gate starts nearly shut where the gap is small (the last
    layer's bias is -4: g ~ 0.02 on clean steps), a near pass-through of clean actions; at large gaps its
    default-initialised weights decide (measured with this init, see ``TeacherConfig.monitor``)."""
    gate_hidden: tuple[int, ...] = (16,)
    """Hidden widths of the gated form's per-channel gate MLP (1 input: |received - anchor| / gate_scale)."""
    gate_scale: float = 0.1
    """Action units dividing the gap |received - anchor| the gate reads: a few times the anchor's error on
    clean steps, so a clean gap reads < 1 and an attack's reads >> 1. On a toy (clean = tanh of a linear map of
    the latent, trained on channel-0 biases), a scale of 4 (the action scale) left a clean pass-through error
    of 0.024, 0.25 of 0.0020 and 0.1 of 0.0012 (unseen thrust channel restore ratio 0.052, 0.024, 0.019)."""
    detach_inputs: bool = True
    """Cut the gradient at the latent and the expected state, so the monitor loss trains only the monitor
    (not the encoder, the policy or the expected-state head)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", check_widths("MonitorConfig.hidden", self.hidden))
        object.__setattr__(self, "activation", check_activation("MonitorConfig.activation", self.activation))
        a = self.action_scale
        if isinstance(a, bool) or not isinstance(a, int | float) or not math.isfinite(a) or a <= 0:
            raise ConfigError(f"MonitorConfig.action_scale={a!r} must be a finite number > 0, action units")
        object.__setattr__(self, "action_scale", float(a))
        g = self.gate_scale
        if isinstance(g, bool) or not isinstance(g, int | float) or not math.isfinite(g) or g <= 0:
            raise ConfigError(f"MonitorConfig.gate_scale={g!r} must be a finite number > 0, action units")
        object.__setattr__(self, "gate_scale", float(g))
        for name in ("residual", "gated", "detach_inputs"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"MonitorConfig.{name}={getattr(self, name)!r} must be True or False")
        object.__setattr__(self, "gate_hidden", check_widths("MonitorConfig.gate_hidden", self.gate_hidden))
        if self.gated and not self.residual:
            raise ConfigError("MonitorConfig.gated=True needs residual=True (the gated form gates a residual "
                              "correction); allowed: gated=False with either residual, or gated=True, residual=True")


class Monitor(nn.Module):
    """M: ``(latent, received action, expected state) -> corrected action``; the executed action.

    Args:
        latent_dim: size of the latent (the encoder's ``out_dim``).
        act_dim: action size (4).
        state_dim: size of the expected-state input (12, the head's normalised delta).
        cfg: architecture.
    """

    def __init__(
        self,
        latent_dim: int,
        act_dim: int = NUM_CHANNELS,
        state_dim: int = STATE_DIM,
        cfg: MonitorConfig | None = None,
    ) -> None:
        super().__init__()
        cfg = cfg or MonitorConfig()
        for name, value in (("latent_dim", latent_dim), ("act_dim", act_dim), ("state_dim", state_dim)):
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"Monitor: {name}={value!r} must be a positive integer")
        self.cfg = cfg
        self.latent_dim, self.act_dim, self.state_dim = int(latent_dim), int(act_dim), int(state_dim)
        if cfg.gated:  # anchor MLP(l, s_hat) and a gate shared by the channels
            self.net = mlp(self.latent_dim + self.state_dim, cfg.hidden, self.act_dim, cfg.activation)
            self.gate = mlp(1, cfg.gate_hidden, 1, cfg.activation)
            last = self.gate[-1]
            assert isinstance(last, nn.Linear)
            nn.init.constant_(last.bias, _GATE_INIT_BIAS)
            return
        self.net = mlp(self.latent_dim + self.act_dim + self.state_dim, cfg.hidden, self.act_dim, cfg.activation)
        if cfg.residual:
            last = self.net[-1]
            assert isinstance(last, nn.Linear)
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)

    def forward(
        self, latent: torch.Tensor, received_action: torch.Tensor, expected_state: torch.Tensor
    ) -> torch.Tensor:
        """Corrected action ``(N, act_dim)``, action units, not clipped.

        Args:
            latent: ``(N, latent_dim)`` the encoder's (mean) latent.
            received_action: ``(N, act_dim)`` the action after the attacker (raw action units).
            expected_state: ``(N, state_dim)`` the expected-state head's output (normalised delta).
        """
        return self.forward_parts(latent, received_action, expected_state)[0]

    def forward_parts(
        self, latent: torch.Tensor, received_action: torch.Tensor, expected_state: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(corrected action, anchor)``: :meth:`forward`'s output and, for the gated form, the anchor it was
        computed from (None for the other forms), so a loss on both runs the anchor MLP once."""
        _check_shape("Monitor: received_action", received_action, self.act_dim)
        scale = self.cfg.action_scale
        if self.cfg.gated:
            anchor = self.anchor(latent, expected_state)  # (N, A), action units
            gap = (received_action - anchor.detach()).abs() / self.cfg.gate_scale  # (N, A); never moves the anchor
            gate = torch.sigmoid(self.gate(gap.reshape(-1, 1))).reshape(gap.shape)  # (N, A) in (0, 1)
            return received_action + gate * (anchor - received_action), anchor
        latent, expected_state = self._inputs(latent, expected_state)
        x = torch.cat((latent, received_action / scale, expected_state), dim=-1)  # (N, L + A + S)
        out = scale * self.net(x)  # (N, A), action units
        return (received_action + out if self.cfg.residual else out), None

    def _inputs(self, latent: torch.Tensor, expected_state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        _check_shape("Monitor: latent", latent, self.latent_dim)
        _check_shape("Monitor: expected_state", expected_state, self.state_dim)
        if self.cfg.detach_inputs:
            return latent.detach(), expected_state.detach()
        return latent, expected_state

    def anchor(self, latent: torch.Tensor, expected_state: torch.Tensor) -> torch.Tensor:
        """The gated form's anchor ``a_hat = MLP_a(l, s_hat)`` ``(N, act_dim)``, action units: the action the
        latent implies, regressed on the clean action by its own loss (the methods add it as
        ``monitor_anchor``). Raises ConfigError for the other forms, which have none."""
        if not self.cfg.gated:
            raise ConfigError("Monitor.anchor: only the gated form (MonitorConfig.gated=True) has an anchor")
        latent, expected_state = self._inputs(latent, expected_state)
        return self.cfg.action_scale * self.net(torch.cat((latent, expected_state), dim=-1))


# ----------------------------------------------------------------------------- losses and diagnostics
_MONITOR_LOSS_FNS = {"mse": nn.functional.mse_loss, "l1": nn.functional.l1_loss}
MONITOR_LOSSES: tuple[str, ...] = tuple(_MONITOR_LOSS_FNS)
"""Allowed kinds of :func:`monitor_loss`."""


def monitor_loss(pred: torch.Tensor, clean_action: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    """Monitor regression loss to the policy's clean action, mean over rows and channels (unweighted).

    ``kind`` "mse" (squared error) or "l1" (absolute error: its gradient does not fade as a residual shrinks,
    so it drives the small errors on unattacked channels to zero; see ``TeacherConfig.monitor_loss``).
    Computed on clean and attacked rows alike (the paper's mixture), so the monitor learns both to pass
    through and to restore.
    """
    if pred.shape != clean_action.shape:
        raise ConfigError(f"monitor_loss: pred {tuple(pred.shape)} != clean_action {tuple(clean_action.shape)}")
    if kind not in _MONITOR_LOSS_FNS:
        raise ConfigError(f"monitor_loss: kind={kind!r} is unknown; allowed: {list(MONITOR_LOSSES)}")
    return _MONITOR_LOSS_FNS[kind](pred, clean_action.detach())


def _rows(attacked: torch.Tensor, n: int) -> torch.Tensor:
    if attacked.shape != (n,):
        raise ConfigError(f"attacked mask has shape {tuple(attacked.shape)}; expected ({n},)")
    return attacked.bool()


@torch.no_grad()
def restoration_error(
    pred: torch.Tensor, received: torch.Tensor, clean: torch.Tensor, attacked: torch.Tensor
) -> torch.Tensor:
    """``mean |pred - clean| / mean |received - clean|`` over attacked rows (scalar; NaN if there are none).

    1 means the monitor did nothing, 0 a perfect restoration, > 1 it made things worse.
    """
    rows = _rows(attacked, pred.shape[0])
    if not rows.any():
        return pred.new_tensor(float("nan"))
    bias = (received[rows] - clean[rows]).abs().mean()
    return (pred[rows] - clean[rows]).abs().mean() / bias.clamp_min(1e-12)


@torch.no_grad()
def passthrough_error(pred: torch.Tensor, received: torch.Tensor, attacked: torch.Tensor) -> torch.Tensor:
    """``mean |pred - received|`` over clean rows, action units (scalar; NaN if there are none)."""
    rows = ~_rows(attacked, pred.shape[0])
    if not rows.any():
        return pred.new_tensor(float("nan"))
    return (pred[rows] - received[rows]).abs().mean()


@torch.no_grad()
def mean_correction(pred: torch.Tensor, received: torch.Tensor, attacked: torch.Tensor) -> torch.Tensor:
    """Signed mean correction ``pred - received`` per channel over clean rows ``(act_dim,)`` (NaN if none).

    Unlike :func:`passthrough_error` it shows a *systematic* push on clean steps (e.g. a monitor that always
    lowers the gain), which an absolute error cannot tell apart from noise.
    """
    rows = ~_rows(attacked, pred.shape[0])
    if not rows.any():
        return pred.new_full((pred.shape[1],), float("nan"))
    return (pred[rows] - received[rows]).mean(dim=0)


@torch.no_grad()
def monitor_diagnostics(
    pred: torch.Tensor, received: torch.Tensor, clean: torch.Tensor, attacked: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Detached scalars for logging (never a loss); a key is left out when its rows are absent.

    Keys: ``monitor_restore_ratio`` (:func:`restoration_error`), ``monitor_passthrough_err``
    (:func:`passthrough_error`), ``monitor_clean_correction_<channel>`` (:func:`mean_correction`, channel
    names as in ``asgard.sim.control.CHANNELS`` for a 4-d action, else indices).
    """
    out: dict[str, torch.Tensor] = {}
    ratio = restoration_error(pred, received, clean, attacked)
    if not torch.isnan(ratio):
        out["monitor_restore_ratio"] = ratio
    passthrough = passthrough_error(pred, received, attacked)
    if not torch.isnan(passthrough):
        out["monitor_passthrough_err"] = passthrough
        names = CHANNELS if pred.shape[1] == NUM_CHANNELS else tuple(str(i) for i in range(pred.shape[1]))
        for name, value in zip(names, mean_correction(pred, received, attacked), strict=True):
            out[f"monitor_clean_correction_{name}"] = value
    return out
