"""The on-policy runner every method trains with: run directory, logging, checkpoints, exact resume."""

from asgard.runner.checkpoint import (
    IMPORTED_MARKER,
    latest_checkpoint,
    load_model_weights,
    read_checkpoint,
    write_checkpoint,
)
from asgard.runner.config import RunConfig
from asgard.runner.logger import MetricsLog, ProgressBar, git_info
from asgard.runner.on_policy import IterationCallback, OnPolicyRunner

__all__ = [
    "IMPORTED_MARKER",
    "IterationCallback",
    "MetricsLog",
    "OnPolicyRunner",
    "ProgressBar",
    "RunConfig",
    "git_info",
    "latest_checkpoint",
    "load_model_weights",
    "read_checkpoint",
    "write_checkpoint",
]
