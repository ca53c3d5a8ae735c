"""Metric primitives: distance from drones to their mission paths; the closest approach to the final waypoint;
the pooled restore ratio."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def pooled_restore_ratio(ratios: Sequence[float], bias_sums: Sequence[float]) -> float:
    """Restoration error as a fraction of the bias over all attacked steps of many episodes:
    ``sum_i err_i / sum_i bias_i`` with ``err_i = ratio_i * bias_i`` (NaN when no step was attacked).

    The plain mean of per-episode ratios would weight an episode with a tiny drawn bias (a roll bias of 0.02,
    say) as much as one with a large bias, and a small absolute residual on a tiny bias is a large ratio:
    measured on the ASGARD teacher under roll, the mean of episodes was 0.32, the median 0.12, this 0.14.
    """
    r = np.asarray(ratios, dtype=float)
    w = np.asarray(bias_sums, dtype=float)
    if r.shape != w.shape:
        raise ValueError(f"pooled_restore_ratio: {r.shape[0]} ratios but {w.shape[0]} bias sums")
    ok = np.isfinite(r) & np.isfinite(w) & (w > 0)
    return float((r[ok] * w[ok]).sum() / w[ok].sum()) if ok.any() else float("nan")


def distance_to_path(pos: np.ndarray, path: np.ndarray, count: np.ndarray | None = None) -> np.ndarray:
    """Distance from each drone to its mission polyline.

    Args:
        pos: (N, 3) drone positions, m.
        path: (N, P, 3) polyline vertices (start, then waypoints), m.
        count: (N,) number of real vertices per path (padding repeats the last vertex, which is harmless
            since a zero-length segment is a point on the path); None means all P.

    Returns:
        (N,) distance to the nearest point of the path, m.
    """
    a, b = path[:, :-1], path[:, 1:]  # (N, S, 3) segment ends
    ab = b - a
    ap = pos[:, None, :] - a
    denom = np.sum(ab * ab, axis=2)
    t = np.clip(np.sum(ap * ab, axis=2) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)  # (N, S)
    closest = a + t[..., None] * ab
    d = np.linalg.norm(pos[:, None, :] - closest, axis=2)  # (N, S)
    if count is not None:
        seg = np.arange(d.shape[1])[None]
        d = np.where(seg < (np.asarray(count)[:, None] - 1).clip(min=1), d, np.inf)
    return d.min(axis=1)


def closest_final_approach(closest: np.ndarray, position: np.ndarray, final: np.ndarray, on_final: np.ndarray,
                           crashed: np.ndarray) -> np.ndarray:
    """One step's update of each drone's closest approach to its final waypoint (the paper's 5 m success).

    A drone counts while the final waypoint is its target (``on_final``: the earlier ones reached) and not on
    the step it crashes: a drone's position at its crash (a fall, a numerical blow-up) is not an approach.

    Args:
        closest: (N,) closest distance so far, m (start from ``inf``).
        position: (N, 3) drone positions this step, m.
        final: (N, 3) final waypoints, m.
        on_final: (N,) whether the final waypoint is the target (or was reached) this step.
        crashed: (N,) whether the drone crashed on this step.

    Returns:
        (N,) updated closest distance, m.
    """
    d = np.linalg.norm(np.asarray(position, dtype=float) - final, axis=-1)
    return np.where(np.asarray(on_final) & ~np.asarray(crashed), np.minimum(closest, d), closest)

