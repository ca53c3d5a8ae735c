"""The onboard step as one self-contained C file: no runtime, no allocation, for a flight controller's loop.

onnxruntime spends about a microsecond per graph node at batch 1 whatever the node computes, so the exported
ONNX step cannot go under about 20 us on this project's CPU (docs/benchmarks.md); a Crazyflie's STM32 runs no
onnxruntime at all. :func:`export_c` writes the same function as C99: the folded graph of :mod:`asgard.deploy.graph`
(:class:`~asgard.deploy.graph.StudentGraph` for the ASGARD and ARMOR students, every monitor form, and Recurrent
PPO's pipeline) with its weights as ``static const float`` arrays, every buffer on the stack, and only
``<math.h>`` (``expf``, ``expm1f``, ``tanhf``) beyond the language. Two files:

``<name>.h``::

    #define ASGARD_ONBOARD_LAYERS 1            // LSTM layers (L)
    #define ASGARD_ONBOARD_HIDDEN 48           // LSTM units (N)
    #define ASGARD_ONBOARD_HAS_PREV_RECEIVED 1 // 1 for the students, 0 for Recurrent PPO (no such field)
    typedef struct {
        float h[L][N], c[L][N];                // the LSTM's state
        float prev_action[4];                  // the policy's previous action, as the next observation shows it
        float prev_received[4];                // the previous received action, as the history holds it (students)
    } asgard_onboard_state;
    void asgard_onboard_reset(asgard_onboard_state *s);          // zero state: a new episode
    void asgard_onboard_step(asgard_onboard_state *s,
                             const float state[12],    // o_t: x, y, z, roll, pitch, yaw, vx, vy, vz, wx, wy, wz (SI)
                             const float target_rel[3],  // target waypoint minus position, m
                             float final,                // 1 on the mission's last waypoint, else 0
                             const float attack_bias[4], // the attack point's bias (zeros: none; tests and sims)
                             float executed[4],          // the action to execute (after the monitor)
                             float clean[4]);            // the policy's clean action

``<name>.c``: the weights and the step. The step advances ``*s`` in place. The state struct holds floats only
(``ASGARD_ONBOARD_STATE_FLOATS`` of them, in the order above), so a caller may also treat it as one float array.

:class:`CompiledOnboard` compiles the file with the machine's C compiler into a shared library and calls it through
ctypes with :class:`~asgard.deploy.export.OnnxOnboard`'s ``reset``/``step``/``state`` API: the tests fly it beside
the PyTorch controller for a whole episode (1e-5), and ``benchmarks/bench_onboard.py`` times the step in C itself
(a generated timing loop, no Python in it) and through ctypes.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from asgard.deploy.export import put_checked
from asgard.deploy.graph import RecurrentGraph, StudentGraph, export_module
from asgard.deploy.onboard import load_onboard
from asgard.errors import ConfigError
from asgard.nets import ACTION_BOUND

__all__ = ["C_FLAGS", "C_PREFIX", "CompiledOnboard", "compile_c", "export_c"]

C_PREFIX = "asgard_onboard"
"""Default file stem and C prefix of the exported step."""

C_FLAGS: tuple[str, ...] = ("-O3", "-fno-math-errno")
"""Default compiler flags: full optimisation, and no ``errno`` from the math functions (which lets them inline; the
results are IEEE's, unchanged). ``-ffast-math`` is about 3.5x faster again (vectorised ``expf``), as close to
PyTorch in what was measured, but it assumes no NaN or inf inside the step (docs/deployment.md)."""

_ACT_CODE = {nn.Tanh: "v = tanhf(v);", nn.ReLU: "v = v > 0.0f ? v : 0.0f;"}


def _float(x: float) -> str:
    """A float32 literal that reads back to the same float32 (9 significant digits)."""
    v = float(np.float32(x))
    if not np.isfinite(v):
        raise ConfigError(f"export_c: a weight is {v}; only finite weights can be exported")
    text = f"{v:.9g}"
    return f"{text}f" if ("e" in text or "." in text) else f"{text}.0f"


class _Writer:
    """Accumulates the C file: weight arrays (``const``), the step's statements (``lines``) and stack buffers."""

    def __init__(self) -> None:
        self.consts: list[str] = []
        self.lines: list[str] = []
        self._names: set[str] = set()

    def name(self, stem: str) -> str:
        k, name = 0, stem
        while name in self._names:
            k += 1
            name = f"{stem}{k}"
        self._names.add(name)
        return name

    def const(self, stem: str, values: torch.Tensor) -> str:
        name = self.name(f"k_{stem}")
        flat = values.detach().float().reshape(-1).tolist()
        rows = [", ".join(_float(v) for v in flat[i:i + 8]) for i in range(0, len(flat), 8)]
        body = ",\n    ".join(rows)
        self.consts.append(f"static const float {name}[{len(flat)}] = {{\n    {body}\n}};")
        return name

    def buffer(self, stem: str, size: int) -> str:
        name = self.name(stem)
        self.lines.append(f"float {name}[{size}];")
        return name

    def emit(self, *lines: str) -> None:
        self.lines.extend(lines)

    # ------------------------------------------------------------------ layers
    def linear(self, lin: nn.Linear, x: str, stem: str) -> str:
        """``y = W x + b`` into a new buffer (a diagonal ``W`` as one product per element)."""
        w, b = lin.weight.detach(), lin.bias.detach()
        out, inp = w.shape
        y = self.buffer(stem, out)
        if out == inp and torch.equal(w, torch.diag(torch.diagonal(w))):
            d, bb = self.const(f"{stem}_d", torch.diagonal(w)), self.const(f"{stem}_b", b)
            self.emit(f"for (int i = 0; i < {out}; ++i) {y}[i] = {x}[i] * {d}[i] + {bb}[i];")
            return y
        wn, bn = self.const(f"{stem}_wt", w.t()), self.const(f"{stem}_b", b)
        self.emit(f"affine({wn}, {bn}, {inp}, {out}, {x}, {y});")
        return y

    def activation(self, module: nn.Module, y: str, size: int) -> None:
        if isinstance(module, nn.ELU):
            alpha = _float(module.alpha)
            code = f"v = v > 0.0f ? v : {alpha} * expm1f(v);"
        elif type(module) in _ACT_CODE:
            code = _ACT_CODE[type(module)]
        else:
            raise ConfigError(f"export_c: activation {type(module).__name__} is not supported; allowed: ELU, Tanh, "
                              "ReLU")
        self.emit(f"for (int i = 0; i < {size}; ++i) {{ float v = {y}[i]; {code} {y}[i] = v; }}")

    def mlp(self, net: nn.Sequential, x: str, stem: str) -> tuple[str, int]:
        """A Sequential of Linears and activations; returns its output buffer and size."""
        y, size = x, 0
        for k, module in enumerate(net):
            if isinstance(module, nn.Linear):
                y, size = self.linear(module, y, f"{stem}{k}"), module.out_features
            else:
                self.activation(module, y, size)
        return y, size

    def concat(self, stem: str, parts: list[tuple[str, int]]) -> tuple[str, int]:
        size = sum(n for _, n in parts)
        y = self.buffer(stem, size)
        at = 0
        for src, n in parts:
            self.emit(f"memcpy({y} + {at}, {src}, {n} * sizeof(float));")
            at += n
        return y, size

    def clamp(self, y: str, size: int, bound: float) -> None:
        lo, hi = _float(-bound), _float(bound)
        self.emit(f"for (int i = 0; i < {size}; ++i) {y}[i] = {y}[i] < {lo} ? {lo} : ({y}[i] > {hi} ? {hi} : {y}[i]);")

    def lstm(self, lstm: nn.LSTM, x: str) -> str:
        """One step of every layer on ``s->h``, ``s->c`` (PyTorch's gate order i, f, g, o); returns the last
        layer's new ``h``."""
        if lstm.bidirectional or lstm.proj_size or not lstm.bias or lstm.batch_first:
            raise ConfigError("export_c: only a unidirectional LSTM with biases, no projection and time-first "
                              "input is supported")
        inp = x
        for layer in range(lstm.num_layers):
            w_ih = self.const(f"lstm{layer}_wih_t", getattr(lstm, f"weight_ih_l{layer}").t())
            w_hh = self.const(f"lstm{layer}_whh_t", getattr(lstm, f"weight_hh_l{layer}").t())
            bias = self.const(f"lstm{layer}_b", getattr(lstm, f"bias_ih_l{layer}") + getattr(lstm, f"bias_hh_l{layer}"))
            size = lstm.input_size if layer == 0 else lstm.hidden_size
            self.emit(f"lstm_cell({w_ih}, {w_hh}, {bias}, {size}, {inp}, s->h[{layer}], s->c[{layer}]);")
            inp = f"s->h[{layer}]"
        return inp


_RUNTIME = """\
/* y = W x + b, W stored transposed (in x out, wt[i * out + o] = W[o][i]): the inner loop runs over the outputs,
   so a compiler vectorises it without reordering any sum (each y[o] adds its terms in the order i = 0, 1, ...). */
static void affine(const float *wt, const float *b, int in, int out, const float *x, float *y) {
    for (int o = 0; o < out; ++o) y[o] = b[o];
    for (int i = 0; i < in; ++i) {
        const float xi = x[i], *col = wt + i * out;
        for (int o = 0; o < out; ++o) y[o] += col[o] * xi;
    }
}

static float sigmoidf(float v) { return 1.0f / (1.0f + expf(-v)); }

/* One LSTM step in place on h, c (N units): gates = W_ih x + W_hh h + b, PyTorch's order i, f, g, o; both
   weights stored transposed, as affine's. */
static void lstm_cell(const float *wt_ih, const float *wt_hh, const float *b, int in, const float *x, float *h,
                      float *c) {
    float gates[4 * N];
    affine(wt_ih, b, in, 4 * N, x, gates);
    for (int i = 0; i < N; ++i) {
        const float hi = h[i], *col = wt_hh + i * 4 * N;
        for (int r = 0; r < 4 * N; ++r) gates[r] += col[r] * hi;
    }
    for (int i = 0; i < N; ++i) {
        float ig = sigmoidf(gates[i]), fg = sigmoidf(gates[N + i]);
        float gg = tanhf(gates[2 * N + i]), og = sigmoidf(gates[3 * N + i]);
        c[i] = fg * c[i] + ig * gg;
        h[i] = og * tanhf(c[i]);
    }
}
"""


def _student_step(w: _Writer, g: StudentGraph) -> None:
    width = g.normalize.in_features
    raw, _ = w.concat("raw", [("state", 12), ("s->prev_received", 4),
                              ("target_rel", 3), ("s->prev_action", 4), ("&final_", 1)])
    x = w.linear(g.normalize, raw, "x")
    if g.clip is not None:
        w.clamp(x, width, float(g.clip))
    h = w.lstm(g.lstm, x)
    hidden = g.lstm.hidden_size
    head_in, _ = w.concat("head_in", [(h, hidden), (x, width)])
    mu, latent = w.mlp(g.head, head_in, "head")
    action, _ = w.mlp(g.actor, mu, "actor")
    w.clamp(action, 4, ACTION_BOUND)
    w.emit("float received[4];", "for (int i = 0; i < 4; ++i) received[i] = " + action + "[i] + attack_bias[i];")
    if g.gated:
        feat, fdim = w.mlp(g.expected_hidden, mu, "expected")
        anchor_in, _ = w.concat("anchor_in", [(mu, latent), (feat, fdim)])
        anchor, _ = w.mlp(g.anchor, anchor_in, "anchor")
        w.emit("float gap[4], gap_abs[4];",
               f"for (int i = 0; i < 4; ++i) {{ gap[i] = {anchor}[i] - received[i]; gap_abs[i] = fabsf(gap[i]); }}")
        gate, _ = w.mlp(g.gate, "gap_abs", "gate")
        w.emit(f"for (int i = 0; i < 4; ++i) executed[i] = received[i] + sigmoidf({gate}[i]) * gap[i];")
    elif g.monitor is not None and g.expected is not None:
        monitor = g.monitor
        scale = _float(monitor.cfg.action_scale)
        expected, sdim = w.mlp(g.expected.net, mu, "expected")
        w.emit("float scaled[4];", f"for (int i = 0; i < 4; ++i) scaled[i] = received[i] / {scale};")
        mon_in, _ = w.concat("monitor_in", [(mu, latent), ("scaled", 4), (expected, sdim)])
        out, _ = w.mlp(monitor.net, mon_in, "monitor")
        plus = "received[i] + " if monitor.cfg.residual else ""
        w.emit(f"for (int i = 0; i < 4; ++i) executed[i] = {plus}{scale} * {out}[i];")
    else:
        w.emit("for (int i = 0; i < 4; ++i) executed[i] = received[i];")
    threat = g.threat
    observed = "received" if threat.echo else action
    history = action if threat.blind and not threat.echo else "received"
    w.emit(f"for (int i = 0; i < 4; ++i) {{ clean[i] = {action}[i]; s->prev_action[i] = {observed}[i]; "
           f"s->prev_received[i] = {history}[i]; }}")


def _recurrent_step(w: _Writer, g: RecurrentGraph) -> None:
    p = g.pipeline
    raw, width = w.concat("raw", [("state", 12), ("target_rel", 3), ("s->prev_action", 4), ("&final_", 1)])
    norm = p.obs_normalizer
    x = raw
    if norm.enabled and norm.dim:
        mean = w.const("obs_mean", norm.mean.float())
        std = w.const("obs_std", torch.sqrt(norm.var + norm.eps).float())  # as RunningNormalizer.forward
        x = w.buffer("x", width)
        w.emit(f"for (int i = 0; i < {width}; ++i) {x}[i] = ({raw}[i] - {mean}[i]) / {std}[i];")
        if norm.clip is not None:
            w.clamp(x, width, float(norm.clip))
    h = w.lstm(p.memory.lstm, x)
    hidden = p.memory.lstm.hidden_size
    features, _ = w.concat("features", [(h, hidden), (x, width)]) if p.memory.cfg.obs_skip else (h, hidden)
    action, _ = w.mlp(p.actor, features, "actor")
    w.clamp(action, 4, ACTION_BOUND)
    w.emit(f"for (int i = 0; i < 4; ++i) {{ clean[i] = {action}[i]; executed[i] = {action}[i] + attack_bias[i]; "
           f"s->prev_action[i] = {action}[i]; }}")


def _source(graph: nn.Module, prefix: str, layers: int, hidden: int) -> tuple[str, str, tuple[str, ...]]:
    """(header, source, the state struct's fields after h and c) of ``graph``."""
    w = _Writer()
    if isinstance(graph, StudentGraph):
        fields = ("prev_action", "prev_received")
        _student_step(w, graph)
    elif isinstance(graph, RecurrentGraph):
        fields = ("prev_action",)
        _recurrent_step(w, graph)
    else:
        raise ConfigError(f"export_c: {type(graph).__name__} is not an onboard graph; allowed: StudentGraph, "
                          "RecurrentGraph")
    up = prefix.upper()
    state_floats = 2 * layers * hidden + 4 * len(fields)
    members = "\n".join(f"    float {f}[4];" for f in fields)
    header = f"""\
/* The deployed onboard step, exported by asgard (asgard.deploy.c_export); C99, needs only <math.h>. */
#ifndef {up}_H
#define {up}_H

#define {up}_LAYERS {layers}
#define {up}_HIDDEN {hidden}
#define {up}_STATE_FLOATS {state_floats}
#define {up}_HAS_PREV_RECEIVED {int("prev_received" in fields)}

typedef struct {{
    float h[{up}_LAYERS][{up}_HIDDEN];
    float c[{up}_LAYERS][{up}_HIDDEN];
{members}
}} {prefix}_state;

/* Zero state: call before each episode. */
void {prefix}_reset({prefix}_state *s);

/* One control step: reads o_t (12, SI), the target minus the position (3, m), final (1 on the last waypoint),
   the attack point's bias (4; zeros: none); writes the executed and the clean action (4 each) and advances *s. */
void {prefix}_step({prefix}_state *s, const float state[12], const float target_rel[3], float final_,
                   const float attack_bias[4], float executed[4], float clean[4]);

#endif
"""
    body = "\n    ".join(w.lines)
    consts = "\n".join(w.consts)
    source = f"""\
/* Generated by asgard.deploy.c_export: the onboard step's weights and function (see {prefix}.h). */
#include <math.h>
#include <string.h>

#include "{prefix}.h"

#define N {up}_HIDDEN

{consts}

{_RUNTIME}
void {prefix}_reset({prefix}_state *s) {{ memset(s, 0, sizeof(*s)); }}

void {prefix}_step({prefix}_state *s, const float state[12], const float target_rel[3], float final_,
                   const float attack_bias[4], float executed[4], float clean[4]) {{
    {body}
}}
"""
    return header, source, fields


def export_c(source: Any, out_dir: Path | str, *, prefix: str = C_PREFIX) -> tuple[Path, Path]:
    """Write the onboard step of ``source`` (a controller, an artifact, a run or a pretrained model's name, as
    :func:`~asgard.deploy.export.export_onnx` takes) as ``<prefix>.h`` and ``<prefix>.c`` in ``out_dir``; returns
    their paths."""
    if not prefix.isidentifier():
        raise ConfigError(f"export_c: prefix={prefix!r} must be a C identifier (letters, digits, underscores)")
    controller = load_onboard(source) if isinstance(source, str | Path) else source
    pipeline = controller.pipeline.eval()
    with torch.no_grad():
        header, code, _ = _source(export_module(pipeline), prefix, *pipeline.hidden_shape)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{prefix}.h").write_text(header)
    (out / f"{prefix}.c").write_text(code)
    return out / f"{prefix}.h", out / f"{prefix}.c"


def compile_c(c_file: Path | str, out: Path | str, *, flags: tuple[str, ...] = C_FLAGS, shared: bool = True,
              extra: tuple[str, ...] = ()) -> Path:
    """Compile ``c_file`` (and ``extra`` sources) with the machine's C compiler (``cc``, else ``gcc``/``clang``)
    into ``out``: a shared library, or a program with ``shared=False``. Raises ConfigError without a compiler or
    when the compiler fails (its output in the message)."""
    cc = next((shutil.which(c) for c in ("cc", "gcc", "clang") if shutil.which(c)), None)
    if cc is None:
        raise ConfigError("compile_c: no C compiler on PATH (looked for cc, gcc, clang)")
    c_file, out = Path(c_file), Path(out)
    cmd = [cc, "-std=c99", *flags, *(("-shared", "-fPIC") if shared else ()), "-o", str(out), str(c_file),
           *map(str, extra), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise ConfigError(f"compile_c: {' '.join(cmd)} failed:\n{done.stderr}")
    return out


class CompiledOnboard:
    """An exported C step (:func:`export_c`) compiled into a shared library and called through ctypes, with
    :class:`~asgard.deploy.export.OnnxOnboard`'s ``reset``/``step``/``state`` API (batch 1).

    Args:
        source: the folder :func:`export_c` wrote (or its ``.c`` file), or anything :func:`export_c` takes (it is
            exported into a temporary folder first).
        prefix: the C prefix it was exported with.
        flags: compiler flags.
    """

    def __init__(self, source: Any, *, prefix: str = C_PREFIX, flags: tuple[str, ...] = C_FLAGS) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="asgard_c_")
        path = Path(source) if isinstance(source, str | Path) else None
        if path is not None and path.suffix == ".c":
            c_file = path
        elif path is not None and (path / f"{prefix}.c").is_file():
            c_file = path / f"{prefix}.c"
        else:
            c_file = export_c(source, self._tmp.name, prefix=prefix)[1]
        header = (c_file.parent / f"{prefix}.h").read_text()
        up = prefix.upper()
        consts = {line.split()[1]: int(line.split()[2]) for line in header.splitlines()
                  if line.startswith(f"#define {up}_") and len(line.split()) == 3}
        layers, hidden = consts[f"{up}_LAYERS"], consts[f"{up}_HIDDEN"]
        self.hidden_shape = (layers, hidden)
        """(LSTM layers, hidden units) of the recurrent state."""
        self.lib = ctypes.CDLL(str(compile_c(c_file, Path(self._tmp.name) / f"lib{prefix}.so", flags=flags)))
        self._buf = np.zeros(consts[f"{up}_STATE_FLOATS"], np.float32)
        n = layers * hidden
        views = {"h": self._buf[:n].reshape(layers, 1, hidden), "c": self._buf[n:2 * n].reshape(layers, 1, hidden)}
        fields = ("prev_action", "prev_received") if consts[f"{up}_HAS_PREV_RECEIVED"] else ("prev_action",)
        for k, name in enumerate(fields):
            views[name] = self._buf[2 * n + 4 * k:2 * n + 4 * (k + 1)].reshape(1, 4)
        self.state = views
        """The recurrent state the next :meth:`step` reads, by ONNX graph input name (views of the C state)."""
        self._in = {name: np.zeros(size, np.float32) for name, size in (("state", 12), ("target_rel", 3),
                                                                        ("attack_bias", 4))}
        self._executed, self._clean = np.zeros(4, np.float32), np.zeros(4, np.float32)
        ptr = ctypes.POINTER(ctypes.c_float)
        self._step = getattr(self.lib, f"{prefix}_step")
        self._step.argtypes = [ptr, ptr, ptr, ctypes.c_float, ptr, ptr, ptr]
        self._step.restype = None
        self._ptrs = [a.ctypes.data_as(ptr) for a in (self._buf, self._in["state"], self._in["target_rel"])]
        self._tail = [a.ctypes.data_as(ptr) for a in (self._in["attack_bias"], self._executed, self._clean)]
        self.reset()

    def reset(self) -> None:
        """Zero recurrent state (a new episode)."""
        self._buf.fill(0.0)

    def step(self, state: np.ndarray, target_rel: np.ndarray, *, final: bool = False,
             bias: np.ndarray | None = None) -> np.ndarray:
        """The executed action ``(4,)`` (inputs as :meth:`OnboardController.step
        <asgard.deploy.onboard.OnboardController.step>`; NaN or inf is refused with the field's name)."""
        put_checked(self._in["state"], "state", state)
        put_checked(self._in["target_rel"], "target_rel", target_rel)
        if bias is None:
            self._in["attack_bias"].fill(0.0)
        else:
            put_checked(self._in["attack_bias"], "bias", bias)
        self._step(*self._ptrs, float(bool(final)), *self._tail)
        return self._executed.astype(np.float64)

    @property
    def clean_action(self) -> np.ndarray:
        """The policy's clean action of the last :meth:`step` ``(4,)``."""
        return self._clean.astype(np.float64)
