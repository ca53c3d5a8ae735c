"""One place to seed, save and restore the global random number generators (Python, NumPy, PyTorch).

The env carries its own generator in its state (see :mod:`asgard.envs.protocol`); these are the process-wide
ones that PyTorch sampling, ``torch.randperm`` and any code using ``np.random``/``random`` draw from.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


def seed_everything(seed: int, *, deterministic_torch: bool = False) -> None:
    """Seed Python's ``random``, NumPy's legacy global RNG and PyTorch's CPU generator with ``seed``.

    Args:
        seed: any non-negative integer below 2**32.
        deterministic_torch: also make PyTorch refuse non-deterministic kernels
            (``torch.use_deterministic_algorithms``); the CPU kernels asgard uses are deterministic already.
    """
    if not 0 <= int(seed) < 2**32:
        from asgard.errors import ConfigError

        raise ConfigError(f"seed={seed!r} must be an integer in [0, 2**32)")
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    if deterministic_torch:
        torch.use_deterministic_algorithms(True)


@dataclass(frozen=True)
class RngState:
    """The global generators' states split for a checkpoint: ``torch`` as a tensor, the rest JSON-ready."""

    torch: torch.Tensor
    """PyTorch CPU generator state, uint8 tensor."""
    numpy: dict[str, Any]
    """NumPy legacy global state: bit generator name, 624 keys, position, gauss flag and cached value."""
    python: list[Any]
    """Python ``random`` state: ``[version, list of 625 ints, gauss_next]``."""


def capture_rng_state() -> RngState:
    """Return the current state of the three global generators."""
    name, keys, pos, has_gauss, cached = np.random.get_state(legacy=True)
    version, internal, gauss_next = random.getstate()
    return RngState(
        torch=torch.get_rng_state().clone(),
        numpy={
            "name": str(name),
            "keys": [int(k) for k in keys],
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        python=[int(version), [int(v) for v in internal], gauss_next],
    )


def restore_rng_state(state: RngState) -> None:
    """Put the three global generators back into ``state`` (from :func:`capture_rng_state`)."""
    torch.set_rng_state(state.torch)
    n = state.numpy
    np.random.set_state(
        (n["name"], np.asarray(n["keys"], dtype=np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"])
    )
    version, internal, gauss_next = state.python
    random.setstate((version, tuple(internal), gauss_next))
