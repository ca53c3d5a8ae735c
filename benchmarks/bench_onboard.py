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
  tensor minus one of none, over 40 (the onboard step costs about the floor plus its node count times this);
* ``onboard_step_us_c``: the exported C step (``asgard.deploy.export_c``, compiled with ``c_export.C_FLAGS``) timed
  in C (a generated loop of ``--steps`` calls with changing inputs, median of 21 rounds; no Python in it);
  ``onboard_step_us_c_fast_math`` the same compiled with ``-O3 -march=native -ffast-math``;
  ``onboard_step_us_c_ctypes`` the default build through ``CompiledOnboard.step`` (input checks, ctypes);
  ``c_vs_torch_max_abs`` / ``c_fast_math_vs_torch_max_abs``: the largest executed-action difference from the
  PyTorch controller over 500 consecutive steps of random inputs with bursts of attack bias.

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


_C_TIMER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "asgard_onboard.h"

static int cmp(const void *a, const void *b) { double x = *(const double *)a, y = *(const double *)b;
                                               return (x > y) - (x < y); }

int main(int argc, char **argv) {
    int steps = atoi(argv[1]);
    asgard_onboard_state s;
    asgard_onboard_reset(&s);
    float st[12] = {0}, tr[3] = {1.0f, 2.0f, 0.5f}, b[4] = {0}, ex[4], cl[4];
    double rounds[21], sink = 0.0;
    for (int r = 0; r < 21; ++r) {
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (int k = 0; k < steps; ++k) {
            st[0] = 0.001f * (float)k; st[6] = -0.002f * (float)k; tr[0] = 1.0f + 0.001f * (float)(k % 50);
            asgard_onboard_step(&s, st, tr, 0.0f, b, ex, cl);
            sink += ex[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        rounds[r] = ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) / steps / 1e3;
    }
    qsort(rounds, 21, sizeof(double), cmp);
    printf("%.4f %g\n", rounds[10], sink);
    return 0;
}
"""


def c_figures(ctrl, steps: int, folder: Path) -> dict[str, float]:
    """The exported C step timed in C (default flags and fast math), through ctypes, and its agreement with the
    PyTorch controller (module docstring)."""
    import subprocess

    from asgard.deploy.c_export import C_FLAGS, CompiledOnboard, compile_c, export_c

    _, source = export_c(ctrl, folder)
    (folder / "timer.c").write_text(_C_TIMER)
    fast = ("-O3", "-march=native", "-ffast-math")
    out: dict[str, float] = {}
    for key, flags in (("onboard_step_us_c", C_FLAGS), ("onboard_step_us_c_fast_math", fast)):
        exe = compile_c(folder / "timer.c", folder / key, flags=flags, shared=False, extra=(source,))
        out[key] = round(float(subprocess.run([str(exe), str(steps)], capture_output=True, text=True,
                                              check=True).stdout.split()[0]), 2)
    rng = np.random.default_rng(1)
    seq = [(rng.normal(size=12), rng.normal(size=3) * 3, rng.normal(size=4) * (t % 100 > 50)) for t in range(500)]
    for key, flags in (("c_vs_torch_max_abs", C_FLAGS), ("c_fast_math_vs_torch_max_abs", fast)):
        compiled = CompiledOnboard(folder, flags=flags)
        ctrl.reset()
        out[key] = float(max(np.abs(ctrl.step(s, g, bias=b) - compiled.step(s, g, bias=b)).max() for s, g, b in seq))
        if flags == C_FLAGS:
            out["onboard_step_us_c_ctypes"] = round(median_us(
                lambda c=compiled, s=seq[0][0], g=seq[0][1]: c.step(s, g), steps), 1)
    ctrl.reset()
    return out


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
        c = c_figures(ctrl, args.steps, Path(tmp) / "c")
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
        **c,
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
    print(f"targets: onnxruntime < 20 us (the deployed, bound step: {'met' if us_bound < 20 else 'NOT met'}; the C "
          f"step {c['onboard_step_us_c']} us: {'under' if c['onboard_step_us_c'] < 20 else 'NOT under'} 20 us), "
          f"params < 100 000 ({'met' if ctrl.num_parameters < 100_000 else 'NOT met'})")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
