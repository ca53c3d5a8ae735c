"""Onboard inference: one control step of the deployed pipeline at batch 1, one thread, PyTorch and onnxruntime.

The step is the whole onboard pipeline, stateful: the history entry, one step of the student LSTM from the carried
``(h, c)``, the policy, the expected-state head F and the student monitor (ASGARD). Timed per call, after a
warm-up; the figure is the median over ``--steps`` calls:

* ``onboard_step_us_torch``: ``OnboardPipeline.forward`` on tensors under ``torch.inference_mode``;
* ``onboard_step_us_torch_controller``: ``OnboardController.step`` (NumPy in and out, checks, state kept);
* ``onboard_step_us_onnxruntime``: the exported graph (``asgard.deploy.export_onnx``, batch fixed at 1, the
  onboard setting) with ``InferenceSession.run``, one intra-op thread, sequential execution;
  ``onboard_step_us_onnxruntime_dynamic_batch`` the same with a symbolic batch dimension;
* ``onboard_step_us_onnxruntime_iobinding``: ``OnnxOnboard.step`` on the fixed-batch graph, the deployed call
  (input checks, the graph run through IO bindings on buffers allocated once, the state ping-ponged between two
  sets of them); ``onboard_graph_us_iobinding`` the bound graph call alone (``OnnxOnboard.run_bound``), and
  ``onboard_graph_nodes`` its node count after onnxruntime's graph optimisation;
* ``onnxruntime_floor_us`` / ``onnxruntime_floor_us_iobinding``: ``run`` / a bound run of a graph with the same
  inputs and outputs that only adds 1 to the state and reads every input (what a call costs before any network:
  feeds, outputs, about ten small nodes), for scale;
* ``onnxruntime_node_us``: what one more node costs at batch 1: a bound run of a chain of 40 Relu nodes on a (1, 8)
  tensor minus one of none, over 40 (the onboard step costs about the floor plus its node count times this).

Also: parameters, bytes of every saved tensor (weights + input statistics) and of the ONNX file. Without
``--run`` the pipeline has the default architecture and random weights (timing does not depend on them).

Prints a table, then as its last line one JSON object: {"onboard_step_us_torch": .., "onboard_step_us_onnxruntime":
.., "onboard_params": .., "onboard_weight_bytes": .., ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from asgard.deploy import OnboardController, OnboardPipeline, OnboardSpec, OnnxOnboard, export_onnx  # noqa: E402
from asgard.deploy.onboard import load_onboard  # noqa: E402
from asgard.methods.teacher import TeacherConfig  # noqa: E402
from asgard.nets import Activation, ExpectedStateConfig, StudentEncoderConfig  # noqa: E402


def default_controller(method: str, lstm_hidden: int | None) -> OnboardController:
    """The default onboard architecture (the teacher presets' actor and heads, the default gated monitor) with
    random weights."""
    enc = StudentEncoderConfig() if lstm_hidden is None else StudentEncoderConfig(lstm_hidden=lstm_hidden)
    asgard = method == "asgard-student"
    spec = OnboardSpec(method=method, encoder=enc, actor_hidden=(64, 64), actor_activation=Activation.TANH,
                       expected_state=ExpectedStateConfig() if asgard else None,
                       monitor=TeacherConfig().monitor if asgard else None)
    torch.manual_seed(0)
    return OnboardController(OnboardPipeline(spec), source="random weights")


def median_us(fn, steps: int, warmup: int = 200) -> float:
    """Median wall time of ``fn()`` in microseconds."""
    for _ in range(warmup):
        fn()
    times = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


class _Floor(torch.nn.Module):
    """The onboard graph's inputs and outputs with no network between them."""

    def forward(self, state, target_rel, final, attack_bias, h, c, prev_action, prev_received):
        executed = attack_bias + state[:, :4] + target_rel[:, :1] + final  # every input read (else dropped)
        return executed, prev_action + 1, h + 1, c + 1, prev_action + 1, prev_received + 1


def floor_us(feeds: dict[str, np.ndarray], path: Path, steps: int) -> tuple[float, float]:
    """Median ``InferenceSession.run`` time of :class:`_Floor` on ``feeds`` and of a run through an IO binding on
    preallocated buffers, us."""
    import warnings

    from asgard.deploy.export import ONNX_INPUTS, ONNX_OUTPUTS

    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(_Floor(), tuple(torch.from_numpy(feeds[k]) for k in ONNX_INPUTS), str(path), dynamo=False,
                          opset_version=17, input_names=list(ONNX_INPUTS), output_names=list(ONNX_OUTPUTS))
    runner = OnnxOnboard(path, threads=1)  # the deployed runner's session and IO binding on the floor graph
    return (median_us(lambda: runner.session.run(None, feeds), steps),
            median_us(runner.run_bound, steps))


def node_us(steps: int) -> float:
    """Cost of one trivial node at batch 1 in a bound onnxruntime run (a chain of 40 Relu against none), us."""
    import onnxruntime as ort
    from onnx import TensorProto, helper

    def bound_us(nodes: int) -> float:
        names = ["x", *(f"t{k}" for k in range(nodes))]
        graph = helper.make_graph(
            [*(helper.make_node("Relu", [names[k]], [names[k + 1]]) for k in range(nodes)),
             helper.make_node("Neg", [names[-1]], ["y"])], "chain",
            [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 8])],
            [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 8])])
        model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = 1, 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL  # keep every node
        session = ort.InferenceSession(model.SerializeToString(), opts, providers=["CPUExecutionProvider"])
        x, y = np.zeros((1, 8), np.float32), np.zeros((1, 8), np.float32)
        binding = session.io_binding()
        binding.bind_input("x", "cpu", 0, np.float32, [1, 8], x.ctypes.data)
        binding.bind_output("y", "cpu", 0, np.float32, [1, 8], y.ctypes.data)
        return median_us(lambda: session.run_with_iobinding(binding), steps)

    return (bound_us(40) - bound_us(0)) / 40


def graph_nodes(path: Path) -> int:
    """Nodes of the graph at ``path`` after onnxruntime's graph optimisation (its fusions)."""
    import onnx
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.optimized_model_filepath = str(path.with_suffix(".opt.onnx"))
    opts.log_severity_level = 3
    ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    return len(onnx.load(opts.optimized_model_filepath).graph.node)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, default=None, help="student run or onboard artifact (default: random)")
    parser.add_argument("--method", default="asgard-student", choices=("asgard-student", "armor-student"),
                        help="pipeline of the random-weight default (ignored with --run)")
    parser.add_argument("--lstm-hidden", type=int, default=None, help="LSTM size of the default (ignored with --run)")
    parser.add_argument("--steps", type=int, default=5000, help="timed calls per figure")
    args = parser.parse_args()
    torch.set_num_threads(1)

    ctrl = load_onboard(args.run) if args.run is not None else default_controller(args.method, args.lstm_hidden)
    pipe = ctrl.pipeline
    enc = ctrl.spec.encoder
    rng = np.random.default_rng(0)
    feeds = {
        "state": rng.normal(size=(1, 12)).astype(np.float32),
        "target_rel": rng.normal(size=(1, 3)).astype(np.float32),
        "final": np.zeros((1, 1), np.float32),
        "attack_bias": np.zeros((1, 4), np.float32),
        "h": rng.normal(size=(1, enc.lstm_layers, enc.lstm_hidden)).astype(np.float32),  # a live state
        "c": rng.normal(size=(1, enc.lstm_layers, enc.lstm_hidden)).astype(np.float32),
        "prev_action": np.zeros((1, 4), np.float32),
        "prev_received": np.zeros((1, 4), np.float32),
    }
    tensors = tuple(torch.from_numpy(v) for v in feeds.values())

    def torch_step() -> None:
        with torch.inference_mode():
            pipe(*tensors)

    us_torch = median_us(torch_step, args.steps)
    us_ctrl = median_us(lambda: ctrl.step(feeds["state"][0], feeds["target_rel"][0]), args.steps)
    with tempfile.TemporaryDirectory() as tmp:
        us_ort = {}
        for dynamic in (False, True):
            onnx_path = export_onnx(ctrl, Path(tmp) / f"onboard_{dynamic}.onnx", dynamic_batch=dynamic)
            runner = OnnxOnboard(onnx_path, threads=1)
            session = runner.session
            us_ort[dynamic] = median_us(lambda session=session: session.run(None, feeds), args.steps)
            if not dynamic:
                onnx_bytes = onnx_path.stat().st_size
                got = session.run(None, feeds)[0]
                us_bound = median_us(lambda runner=runner: runner.step(feeds["state"][0], feeds["target_rel"][0]),
                                     args.steps)
                us_graph = median_us(runner.run_bound, args.steps)
                nodes = graph_nodes(onnx_path)
        us_floor, us_floor_bound = floor_us(feeds, Path(tmp) / "floor.onnx", args.steps)
    want = pipe(*tensors)[0].detach().numpy()
    figures = {
        "onboard_step_us_torch": round(us_torch, 1),
        "onboard_step_us_torch_controller": round(us_ctrl, 1),
        "onboard_step_us_onnxruntime": round(us_ort[False], 1),
        "onboard_step_us_onnxruntime_dynamic_batch": round(us_ort[True], 1),
        "onboard_step_us_onnxruntime_iobinding": round(us_bound, 1),
        "onboard_graph_us_iobinding": round(us_graph, 1),
        "onboard_graph_nodes": nodes,
        "onnxruntime_node_us": round(node_us(args.steps), 2),
        "onnxruntime_floor_us": round(us_floor, 1),
        "onnxruntime_floor_us_iobinding": round(us_floor_bound, 1),
        "onboard_params": ctrl.num_parameters,
        "onboard_weight_bytes": ctrl.weight_bytes,
        "onboard_onnx_bytes": onnx_bytes,
        "onboard_method": ctrl.spec.method,
        "onboard_lstm_hidden": ctrl.spec.encoder.lstm_hidden,
        "onnx_vs_torch_max_abs": float(np.abs(got - want).max()),
    }
    print(f"pipeline: {ctrl.spec.method}, LSTM hidden {enc.lstm_hidden}, one LSTM step per call, {ctrl.source}")
    print(f"{'figure':<34} {'value':>12}")
    for k, v in figures.items():
        print(f"{k:<34} {v:>12}")
    print(f"targets: onnxruntime < 20 us (the deployed, bound step: {'met' if us_bound < 20 else 'NOT met'}), "
          f"params < 100 000 ({'met' if ctrl.num_parameters < 100_000 else 'NOT met'})")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
