"""What a run writes besides checkpoints: resolved config, git state, metrics.csv, tensorboard, a progress bar."""

from __future__ import annotations

import csv
import math
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from asgard.runner.checkpoint import write_json_atomic

_GIT_TIMEOUT_S = 10.0


def _git(args: list[str], cwd: Path) -> str:
    out = subprocess.run(
        ["git", *args], cwd=cwd, capture_output=True, text=True, timeout=_GIT_TIMEOUT_S, check=True
    )
    return out.stdout


OUTPUT_DIRS = ("results", "models")
"""Top-level folders of the repository that hold what the code makes (reports, records, saved models), not code:
their changes do not make the code dirty (a report rebuilt in a clean checkout rewrites its own files)."""
_CODE_PATHS = [":/", *(f":(top,exclude){d}" for d in OUTPUT_DIRS)]


def git_info(source_dir: Path | None = None) -> tuple[dict[str, Any], str]:
    """Commit, branch and dirty flag of the repository holding ``source_dir`` (default: asgard's sources),
    and the output of ``git diff HEAD``, both over the whole repository but :data:`OUTPUT_DIRS`. Never raises:
    outside a repository (or without git) it returns ``{"available": False, "reason": ...}`` and an empty diff."""
    if source_dir is None:
        source_dir = Path(__file__).resolve().parent
    try:
        commit = _git(["rev-parse", "HEAD"], source_dir).strip()
        branch = _git(["rev-parse", "--abbrev-ref", "HEAD"], source_dir).strip()
        status = _git(["status", "--porcelain", "--", *_CODE_PATHS], source_dir)
        diff = _git(["diff", "HEAD", "--", *_CODE_PATHS], source_dir)
    except (OSError, subprocess.SubprocessError) as e:
        return {"available": False, "reason": f"{type(e).__name__}: {e}".strip()}, ""
    return {"available": True, "commit": commit, "branch": branch, "dirty": bool(status.strip())}, diff


class MetricsLog:
    """``metrics.csv`` (one row per logged iteration) and, optionally, tensorboard scalars.

    The CSV header is fixed by the first row; later keys it lacks are kept in tensorboard only. On resume,
    rows after the checkpoint's iteration (written before the interruption) are dropped first, and
    tensorboard purges its points after the checkpoint's step.

    Args:
        run_dir: run directory.
        tensorboard: also write ``run_dir/tb``.
        resume_iteration: iteration of the checkpoint resumed from (None: fresh run, the CSV is started anew).
        resume_step: global step (timesteps) of that checkpoint, for tensorboard's purge.
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        tensorboard: bool,
        resume_iteration: int | None = None,
        resume_step: int | None = None,
    ) -> None:
        self.path = Path(run_dir) / "metrics.csv"
        self._fields: list[str] | None = None
        if resume_iteration is not None and self.path.is_file():
            with open(self.path, newline="") as f:
                reader = csv.DictReader(f)
                fields = list(reader.fieldnames or [])
                rows = [r for r in reader if r.get("iteration") and int(float(r["iteration"])) <= resume_iteration]
            with open(self.path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=fields)
                w.writeheader()
                w.writerows(rows)
            self._fields = fields or None
        elif self.path.exists():
            self.path.unlink()
        self._writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            purge = None if resume_step is None else resume_step + 1
            self._writer = SummaryWriter(log_dir=str(Path(run_dir) / "tb"), purge_step=purge)

    def log(self, row: Mapping[str, float], step: int) -> None:
        """Append ``row`` (must hold ``iteration``) to the CSV and its finite values to tensorboard at ``step``."""
        new_file = self._fields is None
        if new_file:
            self._fields = list(row)
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self._fields, extrasaction="ignore", restval="")
            if new_file:
                w.writeheader()
            w.writerow(row)
        if self._writer is not None:
            for k, v in row.items():
                if k not in ("iteration", "timesteps") and isinstance(v, int | float) and math.isfinite(v):
                    self._writer.add_scalar(k, v, global_step=step)

    def close(self) -> None:
        """Flush and close tensorboard."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def write_run_files(run_dir: Path, config: Mapping[str, Any], *, save_git: bool, tag: str = "") -> None:
    """Write ``config<tag>.json``, and ``git<tag>.json`` + ``git<tag>.diff`` (when ``save_git``)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / f"config{tag}.json", dict(config))
    if save_git:
        info, diff = git_info()
        write_json_atomic(run_dir / f"git{tag}.json", info)
        (run_dir / f"git{tag}.diff").write_text(diff)


class ProgressBar:
    """A rich progress bar over timesteps, with mean episodic return and steps/s; a no-op when disabled."""

    def __init__(self, total: int, *, enabled: bool, completed: int = 0, description: str = "train") -> None:
        self._progress = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("return {task.fields[ret]}"),
            TextColumn("{task.fields[sps]} steps/s"),
            TimeRemainingColumn(),
        )
        self._task = self._progress.add_task(description, total=total, completed=completed, ret="-", sps="-")
        self._progress.start()

    def update(self, completed: int, mean_return: float, steps_per_s: float) -> None:
        """Move to ``completed`` timesteps and show the latest mean return and throughput."""
        if self._progress is None:
            return
        ret = f"{mean_return:8.2f}" if math.isfinite(mean_return) else "       -"
        self._progress.update(self._task, completed=completed, ret=ret, sps=f"{steps_per_s:,.0f}")

    def close(self) -> None:
        """Stop drawing."""
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
