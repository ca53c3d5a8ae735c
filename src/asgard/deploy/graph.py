"""The exported form of one onboard step: the pipeline's function with its constants folded, in fewer ONNX nodes.

At batch 1, onnxruntime spends about a microsecond per graph node whatever the node computes (measured on the
project's CPU, docs/benchmarks.md), so the onboard step costs about its node count. The modules here compute what
:meth:`OnboardPipeline.forward <asgard.deploy.pipeline.OnboardPipeline.forward>` and
:meth:`RecurrentOnboardPipeline.forward <asgard.deploy.recurrent.RecurrentOnboardPipeline.forward>` compute, to
float32 rounding, with the work of constant nodes moved into the weights (folded in float64, stored in float32):

* the recurrent state ``h``, ``c`` in ONNX's LSTM layout ``(layers, B, hidden)``, so no Transposes around the LSTM;
* the student's eight normalised inputs concatenated once ``[o_t, a'_{t-1}, g_t - p_t, a_{t-1}, final]`` (28),
  normalised by one affine map and clipped once; the LSTM and the encoder head read the whole vector, with zero
  weights on the columns they do not use (zero products add exact zeros);
* the encoder head's log-variance rows dropped (the step reads only the latent mean);
* the expected-state head's last (linear) layer folded into the first layer of the gated monitor's anchor, and
  the anchor's ``action_scale`` into its last layer;
* the gate's per-channel MLP as one block-diagonal MLP over the four channels, ``1 / gate_scale`` folded into its
  first layer, and one difference ``anchor - received`` for both the gap and the correction.

The ASGARD student's graph goes from 44 nodes (after onnxruntime's own fusions) to 27. The residual and direct
monitor forms keep their modules (only the shared parts are folded). The tests fly the folded graph in onnxruntime
beside the PyTorch controller for a whole episode (tests/test_deploy.py, tests/test_recurrent_ppo.py).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from asgard.deploy.pipeline import OnboardPipeline
from asgard.deploy.recurrent import RecurrentOnboardPipeline
from asgard.errors import ConfigError
from asgard.layout import CURRENT, HISTORY_ENTRY
from asgard.nets import ACTION_BOUND

__all__ = ["RecurrentGraph", "StudentGraph", "export_module"]


def _linear_positions(net: nn.Sequential) -> list[int]:
    return [i for i, m in enumerate(net) if isinstance(m, nn.Linear)]


def _linears(net: nn.Sequential) -> list[nn.Linear]:
    return [net[i] for i in _linear_positions(net)]


def _linear(weight: torch.Tensor, bias: torch.Tensor) -> nn.Linear:
    """A new Linear holding ``weight (out, in)`` and ``bias (out,)`` (float64 folds, stored float32)."""
    out = nn.Linear(weight.shape[1], weight.shape[0])
    with torch.no_grad():
        out.weight.copy_(weight.float())
        out.bias.copy_(bias.float())
    return out


def _f64(linear: nn.Linear) -> tuple[torch.Tensor, torch.Tensor]:
    return linear.weight.detach().double(), linear.bias.detach().double()


def _replace_linear(net: nn.Sequential, index: int, weight: torch.Tensor, bias: torch.Tensor) -> nn.Sequential:
    """A copy of ``net`` with its ``index``-th Linear (of the Linears; negative counts from the last) replaced by
    ``weight``, ``bias``."""
    net = copy.deepcopy(net)
    net[_linear_positions(net)[index]] = _linear(weight, bias)
    return net


class StudentGraph(nn.Module):
    """The ASGARD or ARMOR student's onboard step, folded (module docstring); inputs and outputs as
    :meth:`OnboardPipeline.forward`, except ``h`` and ``c``, each ``(layers, B, hidden)``."""

    def __init__(self, pipeline: OnboardPipeline) -> None:
        super().__init__()
        pipeline = copy.deepcopy(pipeline).eval().requires_grad_(False)
        enc, spec = pipeline.encoder, pipeline.spec
        self.threat = spec.threat
        step_dim, cur_dim = HISTORY_ENTRY.dim, CURRENT.dim
        width = step_dim + cur_dim
        mean = torch.cat((enc.step_mean, enc.current_mean)).double()
        std = torch.cat((enc.step_std, enc.current_std)).double()
        # the normaliser as x @ diag(1 / std) - mean / std (one Gemm), then one clip
        self.normalize = _linear(torch.diag(1.0 / std), -mean / std)
        self.clip = enc.cfg.input_clip
        # the LSTM reads the whole normalised vector: zero weights on the current input's columns
        self.lstm = copy.deepcopy(enc.lstm)
        w_ih = self.lstm.weight_ih_l0.detach()
        padded = torch.cat((w_ih, torch.zeros(w_ih.shape[0], cur_dim)), dim=1)
        self.lstm.weight_ih_l0 = nn.Parameter(padded, requires_grad=False)
        self.lstm.input_size = width
        # encoder head: [h_t, normalised current] -> mu, reading [h_t, whole vector], log-variance rows dropped
        hidden, latent = enc.cfg.lstm_hidden, enc.cfg.latent_dim
        w0, b0 = _f64(_linears(enc.head)[0])
        w0 = torch.cat((w0[:, :hidden], torch.zeros(w0.shape[0], step_dim, dtype=w0.dtype), w0[:, hidden:]), dim=1)
        head = _replace_linear(enc.head, 0, w0, b0)
        wl, bl = _f64(_linears(head)[-1])
        self.head = _replace_linear(head, -1, wl[:latent], bl[:latent])
        self.actor = pipeline.actor
        self.gated = pipeline.monitor is not None and pipeline.monitor.cfg.gated
        self.monitor = None if self.gated else pipeline.monitor
        self.expected = pipeline.head if not self.gated else None
        if self.gated:
            self._fold_gated(pipeline)

    def _fold_gated(self, pipeline: OnboardPipeline) -> None:
        monitor, head = pipeline.monitor, pipeline.head
        assert monitor is not None and head is not None
        latent = monitor.latent_dim
        # F without its last layer; that layer folded into the anchor's first: A [l; W3 f + b3] + a
        last = _linear_positions(head.net)[-1]
        self.expected_hidden = copy.deepcopy(head.net[:last])
        w3, b3 = _f64(head.net[last])
        a0, c0 = _f64(_linears(monitor.net)[0])
        a_lat, a_f = a0[:, :latent], a0[:, latent:]
        anchor = _replace_linear(monitor.net, 0, torch.cat((a_lat, a_f @ w3), dim=1), a_f @ b3 + c0)
        scale = monitor.cfg.action_scale
        wl, bl = _f64(_linears(anchor)[-1])
        self.anchor = _replace_linear(anchor, -1, scale * wl, scale * bl)
        # the per-channel gate as one block-diagonal MLP over the channels, 1 / gate_scale in its first layer
        channels = monitor.act_dim
        gate = copy.deepcopy(monitor.gate)
        for k, lin in enumerate(_linears(monitor.gate)):
            w, b = _f64(lin)
            if k == 0:
                w = w / monitor.cfg.gate_scale
            gate = _replace_linear(gate, k, torch.block_diag(*([w] * channels)), b.repeat(channels))
        self.gate = gate

    def forward(
        self, state: torch.Tensor, target_rel: torch.Tensor, final: torch.Tensor, attack_bias: torch.Tensor,
        h: torch.Tensor, c: torch.Tensor, prev_action: torch.Tensor, prev_received: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.normalize(torch.cat((state, prev_received, target_rel, prev_action, final), dim=-1))  # (B, 28)
        if self.clip is not None:
            x = x.clamp(-self.clip, self.clip)
        _, (h, c) = self.lstm(x[None], (h, c))  # h, c: (layers, B, hidden)
        mu = self.head(torch.cat((h[-1], x), dim=-1))  # (B, latent)
        action = self.actor(mu).clamp(-ACTION_BOUND, ACTION_BOUND)  # (B, 4)
        received = action + attack_bias
        if self.gated:
            anchor = self.anchor(torch.cat((mu, self.expected_hidden(mu)), dim=-1))  # (B, 4), action units
            gap = anchor - received
            executed = received + torch.sigmoid(self.gate(gap.abs())) * gap
        elif self.monitor is not None and self.expected is not None:
            executed = self.monitor(mu, received, self.expected(mu))
        else:
            executed = received
        threat = self.threat
        return executed, action, h, c, threat.observed_prev_action(action, received), \
            threat.history_action(action, received)


class RecurrentGraph(nn.Module):
    """Recurrent PPO's onboard step with its LSTM state in ONNX's layout (``h``, ``c`` each ``(layers, B,
    hidden)``); otherwise :meth:`RecurrentOnboardPipeline.forward`'s modules and function."""

    def __init__(self, pipeline: RecurrentOnboardPipeline) -> None:
        super().__init__()
        self.pipeline = copy.deepcopy(pipeline).eval().requires_grad_(False)

    def forward(self, state: torch.Tensor, target_rel: torch.Tensor, final: torch.Tensor, attack_bias: torch.Tensor,
                h: torch.Tensor, c: torch.Tensor, prev_action: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        p = self.pipeline
        x = p.obs_normalizer(torch.cat((state, target_rel, prev_action, final), dim=-1))  # (B, 20)
        out, (h, c) = p.memory.lstm(x[None], (h, c))
        features = p.memory._out(out[0], x)
        action = p.actor(features).clamp(-ACTION_BOUND, ACTION_BOUND)
        return action + attack_bias, action, h, c, action


def export_module(pipeline: nn.Module) -> nn.Module:
    """The graph form of an onboard pipeline (:class:`StudentGraph` or :class:`RecurrentGraph`)."""
    if isinstance(pipeline, OnboardPipeline):
        return StudentGraph(pipeline)
    if isinstance(pipeline, RecurrentOnboardPipeline):
        return RecurrentGraph(pipeline)
    raise ConfigError(f"export_module: {type(pipeline).__name__} is not an onboard pipeline; allowed: "
                      "OnboardPipeline, RecurrentOnboardPipeline")
