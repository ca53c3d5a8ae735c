"""Batch-invariant evaluation: a row's network output must not depend on the batch it is computed in.

Why. A float32 matrix product's rounding depends on the number of rows of the call (the BLAS picks other
kernels and tails for other shapes), so the same observation row gave other actions alone than inside a batch,
and the closed loop over thousands of control steps amplifies the last bit into another flight (issue 14,
item 7: one mission with one attack window crashed at 52.8 s in a batch of 16 and at 105.7 s flown alone).
The simulator is batch-invariant; :func:`invariant_rows` makes the networks so too, and every evaluation
controller calls its networks through it (:class:`asgard.methods.policy.PolicyController`,
:class:`~asgard.methods.policy.TeacherController`, :class:`asgard.deploy.onboard.OnboardBatchController` and
the one-drone :class:`~asgard.deploy.onboard.OnboardController`), so a cell of 100 drones, ``asgard fly``
with one drone and a user's own batch of the same missions fly the same function.

Mechanism: the rows are cut into chunks of a fixed number of rows (:data:`INVARIANT_CHUNK` = 64 for every
controller), the last chunk padded with copies of its last row (always a valid input; the padded outputs are
dropped), and the function runs once per chunk. Every call then has the same shape, hence the same kernels and
the same per-row reduction order, whatever the batch; rows never mix in these networks (MLPs, one LSTM step per
row), so a row's output is a function of that row alone.

Measured with benchmarks/bench_batch_invariance.py (torch 2.13 CPU, MKL, AVX2, one thread, on the shared
2-core dev machine; three runs at load average 1.7-1.8, 1.8-2.1 and 2.2-2.6; random seeded networks).
"bitwise": ``torch.equal`` of every row alone and the same row inside batches of 1, 2, 7, 16, 64, 100 and
128. Cost: one control step's network calls at 1 / 100 drones as a ratio to today's one float32 call timed in
the same run (float32 itself: Baseline-RL 91-93 / 159-167 us, teacher 349-380 / 622-680 us, onboard
0.75-0.83 / 10.7-17 ms; the onboard ratios are the noisiest, up to 2x apart between runs):

================  =======  ===================  ===================  =======================
mechanism         bitwise  Baseline-RL          teacher + monitor    onboard student
================  =======  ===================  ===================  =======================
float32 (before)  no       1 / 1                1 / 1                1 / 1
float64, cast     yes (*)  1.06-1.09 / 1.43     0.97-1.03 / 1.3-1.4  2.5-2.8 / 1.7-4.0
float64, raw      no       1.04-1.06 / 1.4-1.5  0.95-1.01 / 1.3-1.4  2.5-7.3 / 1.6-2.7
mkldnn disabled   no       1.29-1.30 / 1.2      1.1-1.2 / 1.05-1.1   2.3-2.4 / 0.9-1.4
chunks of 1       yes      1.05-1.07 / 66-144   1.0 / 59-92          1.0 / 6.6-8.8
chunks of 16      yes      1.85-2.1 / 5.8-6.0   1.44-1.46 / 5.1-5.2  2.6-2.7 (7.3) / 1.1-2.0
chunks of 64      yes      2.2-2.3 / 2.3        1.7-1.8 / 1.9        6.6-14 / 1.2-1.4
================  =======  ===================  ===================  =======================

(*) Float64 is not invariant: its own rows change with the batch (on this CPU by their index modulo 4 and at
1-3 rows), and cast back to float32 the checked rows happened to round alike, which nothing guarantees and
the closed loop does not forgive. In float32 the differing shapes here were 1-3 rows against 4 or more, but
which shapes agree is the kernel's business (another CPU, another BLAS), so only one fixed shape is a
guarantee. Disabling oneDNN changes the kernels but not their dependence on the shape. Per control step the
simulator adds about 1.2 ms (1 drone) / 1.4 ms (100 drones), so with the chosen chunks a 100-drone step costs
about 1.1x (Baseline-RL), 1.3x (teacher) and 1.1-2x (onboard) what it did; ``asgard fly`` with one drone
about 1.2x (teacher) to 1.6x (the onboard pipeline's 16-row LSTM). Chunks of 1 and 16 were also
bitwise-invariant at two threads (the chunks split no reduction). Chunks of 1 would make the evaluation
compute exactly the deployed batch-1 step, but cost 6-9x (onboard) and 60-140x (MLPs) at 100 drones.

The onboard chunk was 16 while the student reran its LSTM over an 80-step window each step (compute growing
with the rows). With the stateful student (one LSTM step; 2026-12-16, same machine, load average 2.5-2.6) the
per-call overhead dominates instead: the onboard networks of one control step (``policy`` and the student
monitor) took 0.78 / 4.45 ms at 1 / 100 drones in chunks of 16, 0.95 / 1.70 ms in chunks of 64 and 1.12 / 1.13 ms
in chunks of 128 (8: 0.76 / 7.8 ms). 64, the MLP controllers' chunk already, keeps a 100-drone cell near the
teacher's for a 0.17 ms dearer ``asgard fly`` step.

Not covered: training (rollouts keep their one-call float32 path), and the ONNX export (batch fixed at 1,
its own kernels: it matches PyTorch to a tolerance, not bitwise).

Traced calls (:class:`RowFunction`). Every chunk has the same shape, so the controllers' row functions are
traced once per input signature with TorchScript (``torch.jit.trace_module``) and the chunks run the traced
graph: the same aten kernels on the same shapes, without the Python of the module calls, which at 64 rows was
most of a call's time. The graph runs unoptimised (``torch.jit.optimized_execution(False)``: no fusion or
other rewriting, and no specialisation to the strides of the profiled inputs, whose guards failed and fell
back to a slow path when a batch's first chunk was a view and its padded last one was not). A trace is used
only if, on its first inputs, it returns outputs ``torch.equal`` to the eager call's; otherwise the function
runs eagerly (with a warning). Measured (2026-12-25, 2-core AMD EPYC, one thread, load average about 1):
the deployed student's policy step on 64 rows 286 vs 380 us eager; one generation of the adaptive search (16
candidates x 100 missions against the committed paper-scale student, 1 600 rows, 25 chunks a step) 56.0 s vs
61.7 s (best of two each, alternating; the same objectives), 1.10x; a 100-drone evaluation cell of 300 steps
about 1.0x, since tracing costs 50-70 ms per controller and two chunks a step save little
(benchmarks/bench_eval.py prints both). The traced graph reads the modules' parameters and buffers, so
in-place updates (an optimiser step, ``load_state_dict``) are seen; Python control flow is fixed at the trace,
which a row function must not have beyond its configuration and input shapes. :data:`TRACE_ROWS` turns it off.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from typing import Any

import torch
from torch import nn

__all__ = ["INVARIANT_CHUNK", "TRACE_ROWS", "RowFunction", "invariant_rows"]

INVARIANT_CHUNK = 64
"""Rows per network call of :func:`invariant_rows` by default, for every evaluation controller (policy, teacher,
onboard student: per-call overhead dominates their cost, so fewer, larger chunks cost least; see the module
docstring)."""


TRACE_ROWS = True
"""Whether :class:`RowFunction` runs its traced graph (False: always the eager function; the outputs are
bitwise the same either way, only slower)."""


def _flatten(out: Any, leaves: list[torch.Tensor]) -> Any:
    """The structure of ``out`` (tensors, (named) tuples of them, None) with its tensors appended to ``leaves``;
    None where ``out`` holds something else (then it cannot be traced)."""
    if isinstance(out, torch.Tensor):
        leaves.append(out)
        return "t"
    if out is None:
        return "none"
    if isinstance(out, tuple):
        parts = [_flatten(x, leaves) for x in out]
        return None if any(p is None for p in parts) else (type(out), parts)
    return None


def _unflatten(spec: Any, leaves: Iterator[torch.Tensor]) -> Any:
    """Rebuild what :func:`_flatten` took apart, taking its tensors from ``leaves`` in order."""
    if spec == "t":
        return next(leaves)
    if spec == "none":
        return None
    kind, parts = spec
    fields = [_unflatten(p, leaves) for p in parts]
    return kind(*fields) if hasattr(kind, "_fields") else kind(fields)


class _Flat(nn.Module):
    """``fn`` with its outputs flattened to a tuple of tensors, owning ``modules`` (so the trace reads their
    parameters and buffers instead of copying them in as constants)."""

    def __init__(self, fn: Callable[..., Any], modules: tuple[nn.Module, ...]) -> None:
        super().__init__()
        object.__setattr__(self, "fn", fn)  # not registered (a module given as ``fn`` is among ``modules``)
        self.owned = nn.ModuleList(modules)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        leaves: list[torch.Tensor] = []
        _flatten(self.fn(*inputs), leaves)
        return tuple(leaves)


class RowFunction:
    """A row-wise function of some modules, traced per input signature (see the module docstring).

    Call it as the function; give it to :func:`invariant_rows` (its fixed chunks give one signature).

    Args:
        fn: the function, of tensors only; returns tensors, (named) tuples of them or None.
        modules: every module whose parameters or buffers ``fn`` reads.
    """

    def __init__(self, fn: Callable[..., Any], *modules: nn.Module) -> None:
        if not modules:
            raise ValueError("RowFunction: name the modules the function reads")
        self.fn, self.modules = fn, modules
        self._traced: dict[tuple[Any, ...], tuple[torch.jit.ScriptModule, Any] | None] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_traced": {}}  # traces do not pickle; they are rebuilt on first use

    @property
    def traced_signatures(self) -> list[tuple[Any, ...]]:
        """The input signatures whose trace is in use (not those that fell back to the eager function)."""
        return [k for k, v in self._traced.items() if v is not None]

    def __call__(self, *inputs: torch.Tensor) -> Any:
        if not TRACE_ROWS or torch.is_grad_enabled():
            return self.fn(*inputs)
        key = tuple((tuple(t.shape), t.dtype) for t in inputs)
        if key not in self._traced:
            return self._trace(key, inputs)
        entry = self._traced[key]
        if entry is None:
            return self.fn(*inputs)
        graph, spec = entry
        with torch.jit.optimized_execution(False):
            return _unflatten(spec, iter(graph(*inputs)))

    def _trace(self, key: tuple[Any, ...], inputs: tuple[torch.Tensor, ...]) -> Any:
        """Trace for ``key``, check the trace against the eager call, keep it if equal; returns the eager output."""
        eager = self.fn(*inputs)
        leaves: list[torch.Tensor] = []
        spec = _flatten(eager, leaves)
        self._traced[key] = None
        if spec is None or not leaves:
            return eager
        name = getattr(self.fn, "__qualname__", type(self.fn).__name__)
        try:
            with warnings.catch_warnings():  # TracerWarning: shape checks fixed at the trace, as intended;
                warnings.simplefilter("ignore", torch.jit.TracerWarning)  # DeprecationWarning: torch.jit (2.13)
                warnings.simplefilter("ignore", DeprecationWarning)
                graph = torch.jit.trace_module(_Flat(self.fn, self.modules), {"forward": inputs},
                                               check_trace=False)
                with torch.jit.optimized_execution(False):
                    got = graph(*inputs)
        except Exception as e:  # what TorchScript cannot trace (or a torch without torch.jit) runs eagerly
            warnings.warn(f"RowFunction: {name} could not be traced ({type(e).__name__}: {e}); running it eagerly",
                          RuntimeWarning, stacklevel=3)
            return eager
        if len(got) == len(leaves) and all(torch.equal(a, b) for a, b in zip(got, leaves, strict=True)):
            self._traced[key] = (graph, spec)
        else:
            warnings.warn(f"RowFunction: the trace of {name} differs from the eager function; running it eagerly",
                          RuntimeWarning, stacklevel=3)
        return eager


def _pad(t: torch.Tensor, rows: int) -> torch.Tensor:
    """``t`` with its last row repeated to ``rows`` rows."""
    extra = rows - t.shape[0]
    return t if extra == 0 else torch.cat((t, t[-1:].expand(extra, *t.shape[1:])), dim=0)


def _join(parts: list[Any], n: int) -> Any:
    """The first ``n`` rows of the chunk outputs ``parts`` joined: tensors concatenated on dim 0, (named)
    tuples field by field, None kept."""
    first = parts[0]
    if first is None:
        return None
    if isinstance(first, torch.Tensor):
        return torch.cat(parts, dim=0)[:n]
    if isinstance(first, tuple):
        fields = [_join([p[i] for p in parts], n) for i in range(len(first))]
        return type(first)(*fields) if hasattr(first, "_fields") else tuple(fields)
    raise TypeError(f"invariant_rows: the function returned a {type(first).__name__}; expected tensors, "
                    "(named) tuples of tensors or None")


def invariant_rows(fn: Callable[..., Any], *inputs: torch.Tensor, chunk: int = INVARIANT_CHUNK) -> Any:
    """``fn(*inputs)`` evaluated so that each output row depends on its input row alone, bitwise.

    Args:
        fn: a row-wise function (no mixing of rows, e.g. a network in eval mode); every tensor it returns,
            possibly inside (named) tuples, has the batch as dim 0.
        inputs: ``(N, ...)`` tensors sharing the batch size N >= 1 on dim 0 (any dtype; other arguments go in
            ``fn`` by closure).
        chunk: rows per call of ``fn``; the same for every call that must agree.

    Returns:
        What ``fn`` returns for the whole batch, ``(N, ...)`` per tensor: ``fn`` called on consecutive chunks
        of exactly ``chunk`` rows (the last one padded with copies of its last row), outputs joined.
    """
    if not inputs:
        raise ValueError("invariant_rows: give at least one input tensor")
    n = inputs[0].shape[0]
    if n < 1 or any(t.shape[0] != n for t in inputs):
        raise ValueError(f"invariant_rows: inputs have batch sizes {[t.shape[0] for t in inputs]}; expected one "
                         "size >= 1 on dim 0")
    if n == chunk:
        return fn(*inputs)
    parts = [fn(*(_pad(t[s:s + chunk], chunk) for t in inputs)) for s in range(0, n, chunk)]
    return _join(parts, n)
