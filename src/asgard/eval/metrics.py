"""Metric primitives: distance from drones to their mission paths."""

from __future__ import annotations

import numpy as np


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
