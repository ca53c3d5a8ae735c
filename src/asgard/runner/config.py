"""Configuration of an on-policy training run (its JSON form: :func:`asgard.utils.config.to_plain`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from asgard.errors import ConfigError

VOLATILE_RUN_FIELDS = frozenset(
    {"resume", "progress", "tensorboard", "log_every", "checkpoint_every", "out_dir", "torch_threads", "save_git"}
)
"""RunConfig fields that may differ between an interrupted run and its resumption (they do not change results)."""


@dataclass(frozen=True)
class RunConfig:
    """One training run: budget, seed, where its files go and how often they are written."""

    seed: int = 0
    """Seed of Python, NumPy and PyTorch's global generators and of the env's first reset."""
    total_timesteps: int = 1_000_000
    """Training budget, env steps summed over all envs (rounded up to whole iterations)."""
    num_envs: int = 64
    """Number of parallel envs; must equal the env's ``num_envs``."""
    out_dir: str = "runs"
    """Parent folder of run directories."""
    experiment: str = "ppo"
    """Experiment (method) name, the first part of the default run name."""
    run_name: str | None = None
    """Run directory name under ``out_dir``; default ``"<experiment>_seed<seed>"``, filled in on construction."""
    checkpoint_every: int = 50
    """Iterations between checkpoints (0: only the final one); the final iteration is always saved."""
    log_every: int = 1
    """Iterations between rows of metrics.csv / tensorboard points."""
    resume: bool = False
    """Continue from the run directory's latest checkpoint (start fresh if it has none)."""
    progress: bool = True
    """Show a rich progress bar (turn off in tests and batch jobs)."""
    tensorboard: bool = True
    """Also write tensorboard event files (``<run_dir>/tb``)."""
    torch_threads: int | None = 1
    """``torch.set_num_threads`` for the run (None: leave PyTorch's default)."""
    save_git: bool = True
    """Record the git commit and ``git diff`` of the asgard source tree (never fails outside a repository)."""

    def __post_init__(self) -> None:
        for name in ("seed", "checkpoint_every"):
            if int(getattr(self, name)) < 0:
                raise ConfigError(f"RunConfig.{name}={getattr(self, name)!r} must be >= 0")
        for name in ("total_timesteps", "num_envs", "log_every"):
            if int(getattr(self, name)) <= 0:
                raise ConfigError(f"RunConfig.{name}={getattr(self, name)!r} must be > 0")
        if self.torch_threads is not None and self.torch_threads <= 0:
            raise ConfigError(f"RunConfig.torch_threads={self.torch_threads!r} must be > 0 or None")
        if self.run_name is None:
            object.__setattr__(self, "run_name", f"{self.experiment}_seed{self.seed}")
        if not self.run_name or "/" in self.run_name or self.run_name in (".", ".."):
            raise ConfigError(f"RunConfig.run_name={self.run_name!r} must be a plain, non-empty folder name")

    @property
    def run_dir(self) -> Path:
        """``out_dir / run_name``."""
        return Path(self.out_dir) / str(self.run_name)



__all__ = ["VOLATILE_RUN_FIELDS", "RunConfig"]
