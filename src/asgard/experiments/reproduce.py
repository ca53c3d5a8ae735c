"""``asgard reproduce``: train what is missing, evaluate every cell, and write the report.

Runs, cells and flights live under ``root`` (default ``runs/reproduce/<preset>``, not committed); the report
(Markdown, CSV, PNG and a copy of the records) goes to ``out`` (default ``results/reproduce/<preset>``). Results
of another code version than this one (:data:`asgard.provenance.RESULTS_VERSION`) in the root or the records are
refused unless ``allow_stale`` (:mod:`asgard.experiments.versions`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from asgard.errors import ConfigError
from asgard.experiments.jobs import EvalJob, SearchJob, TrainJob
from asgard.experiments.presets import Plan, build_plan, get_scale
from asgard.experiments.records import import_records
from asgard.experiments.sweep import Job, estimate_cost_s, run_jobs
from asgard.experiments.versions import check_versions, describe_stale, in_records, in_root

__all__ = ["estimate_s", "reproduce"]


def estimate_s(todo: list[Job], workers: int) -> float:
    """Rough wall seconds of the jobs ``todo``, spread over ``workers``."""
    return sum(estimate_cost_s(j) for j in todo) / max(1, workers)


def spent_s(plan: Plan, root: Path) -> dict[str, float]:
    """Worker seconds the plan's finished jobs took, per phase, read from disk (so runs trained by earlier or
    separate invocations count): a run's ``done.json``, a cell's or flight's JSON beside its CSV, a search's
    attack file (its ``meta``)."""
    out: dict[str, float] = {}
    for job in [*plan.train, *plan.searches, *plan.evals, *plan.flights]:
        if not job.done(root):
            continue
        if isinstance(job, SearchJob):
            seconds = json.loads(job.path(root).read_text()).get("meta", {}).get("wall_s", 0.0)
            out[_phase(job)] = out.get(_phase(job), 0.0) + float(seconds)
            continue
        path = job.run_dir(root) / "done.json" if isinstance(job, TrainJob) else job.path(root).with_suffix(".json")
        if path.is_file():
            out[_phase(job)] = out.get(_phase(job), 0.0) + float(json.loads(path.read_text()).get("wall_s", 0.0))
    out["total (worker time)"] = sum(out.values())
    return out


def _phase(job: Job) -> str:
    if isinstance(job, TrainJob):
        return "students" if job.is_student else "training"
    if isinstance(job, SearchJob):
        return "adaptive attacker"
    return "evaluation" if isinstance(job, EvalJob) else "flights"


def reproduce(preset: str = "quick", root: Path | None = None, out: Path | None = None, workers: int = 2,
              backend: str = "local", address: str | None = None, experiments: tuple[str, ...] | None = None,
              seeds: int | None = None, episodes: int | None = None, progress: bool = True,
              report_only: bool = False, records: Path | None = None, allow_stale: bool = False,
              echo=print) -> Path:
    """Run a reproduction preset end to end (``report_only``: only write the report from what exists); returns
    the report's path. ``records``: a report's ``records/`` folder whose cells, flights, attack files and run
    curves are imported into ``root`` where it lacks them (:mod:`asgard.experiments.records`), so only the rest is run.
    ``experiments``: of :data:`~asgard.experiments.presets.EXPERIMENTS` (None: the preset's ``Scale.experiments``).

    Raises:
        StaleResultsError: ``root`` or ``records`` holds runs, cells or flights of another results version than
            this code's (:mod:`asgard.experiments.versions`), and not ``allow_stale``; nothing is imported or run.
            With ``allow_stale`` they are reused and the report marks them.
    """
    scale = get_scale(preset, seeds=seeds, episodes=episodes)
    plan = build_plan(scale, scale.experiments if experiments is None else experiments)
    root = Path(root or Path("runs") / "reproduce" / preset)
    out = Path(out or Path("results") / "reproduce" / preset)
    if records is not None and not Path(records).is_dir():
        raise ConfigError(f"records={str(records)!r} is not a folder (a report's records/)")
    made = [*in_root(plan, root), *(in_records(plan, root, Path(records)) if records is not None else [])]
    for line in describe_stale(check_versions(made, allow_stale)):
        echo(f"--allow-stale: reusing results of another code version: {line}")
    root.mkdir(parents=True, exist_ok=True)
    if records is not None:
        got = import_records(plan.train, [j.path(root) for j in plan.evals], [j.path(root) for j in plan.flights],
                             root, Path(records), [j.path(root) for j in plan.searches])
        echo(f"imported from {records}: {got['runs']} run curves, {got['cells']} cells, {got['flights']} flights, "
             f"{got.get('attacks', 0)} attack files")
    jobs: list[Job] = [*plan.train, *plan.searches, *plan.evals, *plan.flights]
    todo = plan.todo(root)
    est = estimate_s(todo, workers)
    searches = f"{len(plan.searches)} searches, " if plan.searches else ""
    echo(f"asgard reproduce --preset {preset}: {len(plan.train)} runs, {searches}{len(plan.evals)} cells, "
         f"{len(plan.flights)} flights ({len(jobs) - len(todo)} done or not needed); estimated {est / 60:.0f} min on "
         f"{workers} worker(s) [{scale.attack_timesteps:,} steps under attack, {scale.nominal_timesteps:,} nominal, "
         f"{scale.student_timesteps:,} per student ({scale.nominal_student_timesteps:,} nominal), {scale.seeds} "
         f"seed(s), {scale.episodes} episodes per cell]")
    from asgard.experiments.report import write_report

    if report_only:
        path = write_report(plan, root, out, timings=spent_s(plan, root))
        echo(f"report (from what exists, nothing run): {path}")
        return path
    timings: dict[str, float] = {}
    start = time.time()
    bar = _Progress(len(todo), progress, echo)
    try:
        def done(job: Job, seconds: float) -> None:
            timings[_phase(job)] = timings.get(_phase(job), 0.0) + seconds
            bar.advance(job.label)

        run_jobs(todo, root, workers=workers, backend=backend, address=address, on_done=done)
    finally:
        bar.close()
    timings["wall"] = time.time() - start

    log = root / "timings.json"
    history = json.loads(log.read_text()) if log.is_file() else []
    history.append({"preset": preset, "workers": workers, "backend": backend, "seconds": timings,
                    "finished": time.strftime("%Y-%m-%d %H:%M:%S")})
    log.write_text(json.dumps(history, indent=2))
    spent = spent_s(plan, root)
    spent[f"this invocation, wall ({workers} workers)"] = timings["wall"]
    path = write_report(plan, root, out, timings=spent)
    echo(f"report: {path} ({timings['wall'] / 60:.1f} min)")
    return path


class _Progress:
    """One progress display over the whole reproduction (cells done, ETA), or plain lines when off."""

    def __init__(self, total: int, enabled: bool, echo) -> None:
        self.total, self.n, self.echo, self.bar = total, 0, echo, None
        self.t0 = time.time()
        if enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("reproduce"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                                TextColumn("{task.description}"))
            self.bar.start()
            self.task = self.bar.add_task("", total=total)

    def advance(self, label: str) -> None:
        self.n += 1
        if self.bar is not None:
            self.bar.update(self.task, advance=1, description=label)
        else:
            self.echo(f"[{self.n}/{self.total}] {label} ({(time.time() - self.t0) / 60:.1f} min)")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()

