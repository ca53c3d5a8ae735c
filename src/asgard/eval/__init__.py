"""Evaluation: metrics (success, crash, drift) and the batched episode runner producing records."""

from asgard.eval.evaluate import (
    Controller,
    EpisodeRecord,
    evaluate,
    evaluate_cells,
    evaluate_forks,
    evaluate_seeds,
    read_records,
    summarize,
    write_records,
)
from asgard.eval.metrics import closest_final_approach, distance_to_path, pooled_restore_ratio

__all__ = [
    "Controller",
    "EpisodeRecord",
    "closest_final_approach",
    "distance_to_path",
    "evaluate",
    "evaluate_cells",
    "evaluate_forks",
    "evaluate_seeds",
    "pooled_restore_ratio",
    "read_records",
    "summarize",
    "write_records",
]
