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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

__all__ = ["INVARIANT_CHUNK", "invariant_rows"]

INVARIANT_CHUNK = 64
"""Rows per network call of :func:`invariant_rows` by default, for every evaluation controller (policy, teacher,
onboard student: per-call overhead dominates their cost, so fewer, larger chunks cost least; see the module
docstring)."""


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
