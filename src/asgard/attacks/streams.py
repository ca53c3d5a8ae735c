"""Counter-based random streams for attacks that draw a number every control step (random walk, noise).

A stream is keyed by one integer per env (drawn with the window, or written into an explicit one); its value at
(step, channel, use) is a hash of the four, so it is vectorised over envs, needs no generator state between
steps, and is the same whatever else draws random numbers, in whatever order the steps are evaluated (the env
asks the injector twice per step: once for the privileged information, once for the action). The hash is
SplitMix64's finaliser (Steele, Lea and Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014),
whose output passes BigCrush; uniform floats take its top 53 bits.
"""

from __future__ import annotations

import numpy as np

__all__ = ["NOISE_STREAM", "WALK_STREAM", "uniform"]

WALK_STREAM: int = 0
"""``use`` of the random walk's increments."""

NOISE_STREAM: int = 1
"""``use`` of the per-step noise."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_STEP = np.uint64(0xD1B54A32D192ED03)
_LANE = np.uint64(0x8CB92BA72F3D8DD7)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def uniform(key: np.ndarray, step: np.ndarray, channels: int, use: int) -> np.ndarray:
    """Uniform numbers in [0, 1), one per env and channel, from each env's stream at ``step``.

    Args:
        key: (N,) int64 >= 0, each env's stream key.
        step: (N,) int64 >= 0, the position in the stream (the window's elapsed steps).
        channels: number of channels C.
        use: which use of the stream (:data:`WALK_STREAM`, :data:`NOISE_STREAM`), so uses are independent.

    Returns:
        (N, C) float64 in [0, 1).
    """
    with np.errstate(over="ignore"):
        k = np.asarray(key).astype(np.uint64)[:, None]
        t = np.asarray(step).astype(np.uint64)[:, None]
        lane = (np.arange(channels, dtype=np.uint64) * np.uint64(2) + np.uint64(use))[None, :]
        z = _mix(k * _GOLDEN + np.uint64(1)) + t * _STEP + lane * _LANE
        z = _mix(_mix(z))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 2.0**53)
