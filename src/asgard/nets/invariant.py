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

Mechanism: the rows are cut into chunks of exactly :data:`INVARIANT_CHUNK` rows, the last chunk padded with
copies of its last row (always a valid input, e.g. a window length >= 1; the padded outputs are dropped), and
the function runs once per chunk. Every call then has the same shape, hence the same kernels and the same
per-row reduction order, whatever the batch; rows never mix in these networks (MLPs, LSTM over each window),
so a row's output is a function of that row alone.

Measured (benchmarks/bench_batch_invariance.py; torch 2.13 CPU, MKL, AVX2, one thread, the shared 2-core dev
machine at load average 0.7-1.2; random seeded networks; "bitwise" = ``torch.equal`` of a row alone and the
same row inside batches of 1, 2, 7, 16, 64, 100, 128):

================================  ========  =======================================================
mechanism                         bitwise   cost per control step vs today's float32 (1 / 100 drones)
================================  ========  =======================================================
float32, one call (before)        no        1 / 1 (AC 97 / 162 us, teacher 362 / 640 us, onboard 0.81 / 8.2 ms)
float64 copies, inputs cast       no        AC 1.04 / 1.43, teacher 1.02 / 1.38, onboard 2.39 / 2.47
mkldnn disabled                   no        (same kernels as float32: MKL, not oneDNN, runs these shapes)
chunks of 1 row                   yes       AC 1.23 / 70, teacher 1.10 / 61, onboard 0.98 / 10.0
chunks of 16 rows (chosen)        yes       AC 1.69 / 6.0, teacher 1.39 / 5.2, onboard 2.43 / 1.63
chunks of 32 rows                 yes       AC 1.79 / 3.8, teacher 1.51 / 3.2, onboard 3.99 / 1.50
================================  ========  =======================================================

Float64 is not invariant: its rows also change with the batch (here the product rounds rows differently by
their index modulo 4 and at 1-3 rows); cast back to float32 it usually hides this but not always, which the
closed loop does not forgive. In float32 the differing shapes were 1-3 rows against 4 or more, but which
shapes agree is the kernel's business (another CPU, another BLAS), so only one fixed shape is a guarantee.
Chunks of 16 keep the dearest network (the student LSTM over its 80-step window, whose cost is what an
evaluation cell pays) within 1.6x at 100 drones and 2.4x at one drone; the MLP controllers pay Python
overhead per chunk (about 0.9 ms more per step at 100 drones), small beside the simulator's step. Also
bitwise-invariant at two threads (the chunks split no reduction).

Not covered: training (rollouts keep their one-call float32 path), and the ONNX export (batch fixed at 1,
its own kernels: it matches PyTorch to a tolerance, not bitwise).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

__all__ = ["INVARIANT_CHUNK", "invariant_rows"]

INVARIANT_CHUNK = 16
"""Rows of every network call made by :func:`invariant_rows` (see the module docstring for why 16)."""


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
