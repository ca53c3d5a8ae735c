"""ONNX export of one onboard control step, and an onnxruntime runner with the controller's step API.

The graph is :meth:`~asgard.deploy.onboard.OnboardPipeline.forward` (opset >= 17; the batch dimension B is
symbolic, or fixed at 1 with ``dynamic_batch=False``):

==================  ===============  ================================================================
input               shape / dtype    meaning
==================  ===============  ================================================================
``state``           (B, 12) float32  o_t [x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz] (SI units)
``target_rel``      (B, 3) float32   target waypoint minus position, m
``final``           (B, 1) float32   1 if the target is the mission's last waypoint, else 0
``attack_bias``     (B, 4) float32   bias added at the attack point (zeros: no attack)
``h``               (L, B, N)        recurrent state: the student LSTM's hidden state (L layers, N units)
``c``               (L, B, N)        recurrent state: the student LSTM's cell state
``prev_action``     (B, 4) float32   recurrent state: the policy's previous action
``prev_received``   (B, 4) float32   recurrent state: the previous received action (what the monitor received)
==================  ===============  ================================================================

Outputs: ``executed_action`` and ``clean_action`` (B, 4), and the new recurrent state ``h_out``, ``c_out``,
``prev_action_out``, ``prev_received_out``, to feed back as the next step's state inputs. A new episode starts
from all-zero state tensors. One call is one LSTM step (the graph is the same function as
:class:`~asgard.deploy.onboard.OnboardController`'s step, to float32 rounding). ``h`` and ``c`` are in ONNX's LSTM
layout, layers first (the PyTorch controllers keep theirs batch first); the exported module is the pipeline with
its constants folded (:mod:`asgard.deploy.graph`), for fewer nodes.

Recurrent PPO's graph (:meth:`~asgard.deploy.recurrent.RecurrentOnboardPipeline.forward`) has the same inputs and
outputs less ``prev_received`` (it has no monitor, so the received action feeds nothing): its LSTM's ``h``, ``c``
and ``prev_action`` are its state. Each pipeline names its state inputs (``STATE_INPUTS``), and
:class:`OnnxOnboard` reads them from the graph, so it runs either.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asgard.deploy.graph import export_module
from asgard.deploy.onboard import load_onboard
from asgard.errors import ConfigError, check_array

__all__ = ["ONNX_INPUTS", "ONNX_OUTPUTS", "ONNX_STATE", "OnnxOnboard", "export_onnx", "graph_names", "put_checked"]

ONNX_INPUTS: tuple[str, ...] = ("state", "target_rel", "final", "attack_bias", "h", "c", "prev_action",
                                "prev_received")
"""Input names of the exported graph, in order."""
ONNX_OUTPUTS: tuple[str, ...] = ("executed_action", "clean_action", "h_out", "c_out", "prev_action_out",
                                 "prev_received_out")
"""Output names of the exported graph, in order."""
ONNX_STATE: tuple[tuple[str, str], ...] = (("h", "h_out"), ("c", "c_out"),
                                           ("prev_action", "prev_action_out"), ("prev_received", "prev_received_out"))
"""(state input, the output that feeds it on the next step)."""


def graph_names(state_inputs: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The input and output names of a graph whose recurrent state is ``state_inputs`` (of :data:`ONNX_STATE`,
    in its order): the onboard student's all four, Recurrent PPO's ``h``, ``c``, ``prev_action``."""
    fed = dict(ONNX_STATE)
    return (*ONNX_INPUTS[:4], *state_inputs), (*ONNX_OUTPUTS[:2], *(fed[name] for name in state_inputs))


def _example_inputs(names: tuple[str, ...], layers: int, hidden: int, batch: int = 1) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(0)
    every = {
        "state": torch.randn(batch, 12, generator=g),
        "target_rel": torch.randn(batch, 3, generator=g),
        "final": torch.zeros(batch, 1),
        "attack_bias": torch.zeros(batch, 4),
        "h": torch.randn(layers, batch, hidden, generator=g),
        "c": torch.randn(layers, batch, hidden, generator=g),
        "prev_action": torch.zeros(batch, 4),
        "prev_received": torch.zeros(batch, 4),
    }
    return tuple(every[name] for name in names)


def export_onnx(source: Any, path: Path | str, *, opset: int = 17, dynamic_batch: bool = True) -> Path:
    """Write the onboard step of ``source`` (a controller, an artifact or a run) as ONNX to ``path``.

    Args:
        source: an :class:`OnboardController` (or Recurrent PPO's
            :class:`~asgard.deploy.recurrent.RecurrentOnboardController`), an onboard artifact (folder or file), or a
            student or recurrent-ppo run directory (:func:`~asgard.deploy.onboard.load_onboard`).
        path: the ``.onnx`` file to write.
        opset: ONNX opset, >= 17.
        dynamic_batch: a symbolic batch dimension (any number of drones per call); False fixes it at 1, which
            drops the graph's shape arithmetic (measured about 7 us less per step in onnxruntime).
    """
    if opset < 17:
        raise ConfigError(f"export_onnx: opset={opset} must be >= 17")
    controller = load_onboard(source) if isinstance(source, str | Path) else source
    pipeline = controller.pipeline.eval()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    inputs, outputs = graph_names(pipeline.STATE_INPUTS)
    args = _example_inputs(inputs, *pipeline.hidden_shape)
    batch_axis = {"h": 1, "c": 1, "h_out": 1, "c_out": 1}  # ONNX's LSTM layout: (layers, B, hidden)
    dynamic = {name: {batch_axis.get(name, 0): "batch"} for name in (*inputs, *outputs)} if dynamic_batch else None
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation and tracer notices
        torch.onnx.export(export_module(pipeline), args, str(path), opset_version=opset, dynamo=False,
                          input_names=list(inputs), output_names=list(outputs), dynamic_axes=dynamic)
    return path


_FLOAT32_MAX = float(np.finfo(np.float32).max)
_SQUARE_MAX = 1e77
"""Below float32 max squared (1.16e77): an input whose sum of squares is under it holds only values float32 can
hold (the one-dot-product fast check of :meth:`OnnxOnboard._put`)."""
_STEP_INPUTS: tuple[str, ...] = ONNX_INPUTS[:4]
"""The inputs written every step (the rest is the recurrent state)."""


def put_checked(row: np.ndarray, field: str, value: np.ndarray) -> None:
    """Write ``value`` into the float32 input buffer ``row``; raise :func:`check_array`'s error (naming ``field``)
    if it has the wrong shape or a NaN or inf, also one that float32 rounding makes (abs > 3.4e38). The usual case
    costs one dot product (the exact check runs only when it fails)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != row.shape:
        check_array(field, arr, row.shape)
    if not arr.dot(arr) <= _SQUARE_MAX and not np.abs(arr).max() <= _FLOAT32_MAX:  # also True for NaN
        check_array(field, arr, row.shape)
        raise ConfigError(f"{field}={arr.tolist()} overflows float32 (abs above 3.4e38); the graph's inputs are "
                          "float32")
    row[...] = arr


class OnnxOnboard:
    """An exported onboard step run by onnxruntime, with :class:`OnboardController`'s ``reset``/``step`` API.

    :meth:`step` runs the graph through onnxruntime IO bindings on buffers allocated once (batch 1): every input
    and output is a float32 array whose memory onnxruntime reads and writes directly. The recurrent state lives in
    two sets of buffers, and two bindings alternate: one reads set 0 and writes the new state into set 1, the next
    reads set 1 and writes set 0, so the state is never copied. That skips the per-call conversion and allocation
    of ``InferenceSession.run`` (docs/benchmarks.md); :meth:`run` keeps the plain call for any batch.

    Args:
        path: the ``.onnx`` file.
        threads: onnxruntime intra-op threads (1: the onboard setting).
    """

    def __init__(self, path: Path | str, threads: int = 1) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        inputs = {i.name: i for i in self.session.get_inputs()}
        self.state_names = tuple((i, o) for i, o in ONNX_STATE if i in inputs)
        """(state input, the output that feeds it) of this graph's recurrent state (see :func:`graph_names`)."""
        self.outputs = [o.name for o in self.session.get_outputs()]
        shape = inputs["h"].shape
        self.hidden_shape = (int(shape[0]), int(shape[2]))
        """(LSTM layers, hidden units) of the recurrent state (``h``, ``c`` are ``(layers, 1, hidden)``)."""
        shapes = {name: tuple(d if isinstance(d, int) else 1 for d in i.shape) for name, i in inputs.items()}
        self._step_in = {name: np.zeros(shapes[name], np.float32) for name in _STEP_INPUTS}
        self._sets = [{name: np.zeros(shapes[name], np.float32) for name, _ in self.state_names} for _ in range(2)]
        self._actions = {name: np.zeros((1, 4), np.float32) for name in ONNX_OUTPUTS[:2]}
        self._bindings = []
        for k in range(2):
            binding = self.session.io_binding()
            fed_by = dict(self.state_names)
            for name, buf in (*self._step_in.items(), *self._sets[k].items()):
                binding.bind_input(name, "cpu", 0, np.float32, list(buf.shape), buf.ctypes.data)
            outputs = {**self._actions, **{fed_by[name]: buf for name, buf in self._sets[1 - k].items()}}
            for name, buf in outputs.items():
                binding.bind_output(name, "cpu", 0, np.float32, list(buf.shape), buf.ctypes.data)
            self._bindings.append(binding)
        self._rows = {name: buf[0] for name, buf in self._step_in.items()}  # the (k,) rows the step writes
        self._executed = self._actions["executed_action"][0]
        self._current = 0  # the set the next step reads
        self.reset()

    @property
    def state(self) -> dict[str, np.ndarray]:
        """The recurrent state the next :meth:`step` reads, by graph input name (views of the bound buffers)."""
        return self._sets[self._current]

    def reset(self) -> None:
        """Zero recurrent state (a new episode)."""
        for buf in self.state.values():
            buf.fill(0.0)

    def run(self, feeds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One raw graph call: every input by name -> every output by name (any batch; no state kept)."""
        return dict(zip(self.outputs, self.session.run(self.outputs, feeds), strict=True))

    def run_bound(self) -> None:
        """One graph call on the bound buffers as they are (no input checks; the state does not advance): what
        :meth:`step` spends in onnxruntime (benchmarks/bench_onboard.py)."""
        self.session.run_with_iobinding(self._bindings[self._current])

    def _put(self, name: str, field: str, value: np.ndarray) -> None:
        put_checked(self._rows[name], field, value)

    def step(self, state: np.ndarray, target_rel: np.ndarray, *, final: bool = False,
             bias: np.ndarray | None = None) -> np.ndarray:
        """The executed action ``(4,)`` (inputs as :meth:`OnboardController.step`)."""
        self._put("state", "state", state)
        self._put("target_rel", "target_rel", target_rel)
        self._rows["final"][0] = float(bool(final))
        if bias is None:
            self._rows["attack_bias"].fill(0.0)
        else:
            self._put("attack_bias", "bias", bias)
        self.session.run_with_iobinding(self._bindings[self._current])
        self._current = 1 - self._current
        return self._executed.astype(np.float64)
