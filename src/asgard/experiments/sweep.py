"""Running a plan's jobs: a local process pool (one torch thread per worker) or Ray, resumable, with progress.

Jobs run as soon as what they need is done: a student after its teacher, a cell or flight after its run.
Finished jobs are skipped (a run's ``done.json``, a cell's CSV), so an interrupted reproduction picks up where it
stopped, and an unfinished run resumes from its latest checkpoint. Both backends call the same
:func:`run_job`, so they write the same files; Ray needs ``pip install asgard[ray]`` and, across machines, a
``root`` on a filesystem every node shares.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from asgard.errors import ConfigError
from asgard.experiments.cells import run_cell, run_group, run_search
from asgard.experiments.jobs import EvalJob, FlightJob, SearchJob, TrainJob

__all__ = ["BACKENDS", "GROUP_CELLS", "CellGroup", "Job", "estimate_cost_s", "group_cells", "run_job", "run_jobs"]

Job = TrainJob | EvalJob | FlightJob | SearchJob

GROUP_CELLS: int = 8
"""At most this many cells of one run fly as one batch (:class:`CellGroup`): 8 cells of 32 missions are 256
drones, where a deployed student costs 2.6x less per drone-step than at 32 (measured 612 -> 232 us at 192
drones), while a run's cells still split over the workers."""


@dataclass(frozen=True)
class CellGroup:
    """Evaluation cells of one ``EvalJob.group_key`` (run, episodes, seed, defence, threat model), flown as one
    batch by one worker (:func:`asgard.experiments.cells.run_group`); their records are those each gives alone."""

    cells: tuple[EvalJob, ...]
    """The cells (at least one)."""

    @property
    def run(self) -> TrainJob | None:
        """The run the cells fly."""
        return self.cells[0].run

    @property
    def label(self) -> str:
        """The first cell's label and the count."""
        return f"{self.cells[0].label} (+{len(self.cells) - 1} cells)"

    def done(self, root: Path) -> bool:
        """Every cell is done."""
        return all(c.done(root) for c in self.cells)


def group_cells(jobs: Sequence[Job], size: int = GROUP_CELLS) -> list[Job | CellGroup]:
    """``jobs`` with the evaluation cells of one ``EvalJob.group_key`` (run, episodes, seed, defence, threat) and
    one searched attack (or none) gathered into :class:`CellGroup`s of at most ``size`` cells, in their order;
    other jobs unchanged. A searched attack's cells are a group of their own, so they wait for their search only,
    not for every search of the run."""
    out: list[Job | CellGroup] = []
    groups: dict[tuple[Any, ...], list[EvalJob]] = {}
    for j in jobs:
        if isinstance(j, EvalJob):
            groups.setdefault((*j.group_key, j.search), []).append(j)
        else:
            out.append(j)
    for cells in groups.values():
        out.extend(CellGroup(tuple(cells[i:i + size])) for i in range(0, len(cells), size))
    return out
BACKENDS: tuple[str, ...] = ("local", "ray")
"""Sweep backends."""

# measured on the 2-core Xeon, one torch thread per process (docs/benchmarks.md), env steps/s
_SPEED = {"baseline-rl": 20_000.0, "armor-teacher": 15_000.0, "asgard-teacher": 7_500.0,
          "asgard-student": 9_000.0, "armor-student": 10_000.0,
          # measured as 0.77 (rarl) and 0.80-0.94 (nr-ppo, pr-ppo) of Baseline-RL's speed (docs/benchmarks.md)
          "rarl": 15_000.0, "nr-ppo": 16_000.0, "pr-ppo": 16_000.0,
          "recurrent-ppo": 9_500.0}  # 0.45-0.53 of Baseline-RL's (docs/benchmarks.md)
_EVAL_STEP_S = {"scripted": 2e-5, "baseline-rl": 4e-5, "armor-teacher": 5e-5, "asgard-teacher": 6e-5,
                "armor-student": 1.5e-4, "asgard-student": 1.8e-4,
                **dict.fromkeys(("rarl", "nr-ppo", "pr-ppo"), 4e-5),  # as Baseline-RL
                "recurrent-ppo": 1.0e-4}
"""Seconds per evaluated env step (batched), by the run's method (:func:`_flown`)."""
_SEARCH_STEP_S = {"scripted": (1.4e-3, 5e-6), "baseline-rl": (1.8e-3, 5.7e-6), "armor-student": (2.3e-3, 1.06e-5),
                  "asgard-student": (2.55e-3, 1.4e-5),
                  # not measured: between Baseline-RL's policy and a student's networks (Recurrent PPO: an LSTM
                  # step as the students'); the adversarial methods and the privileged critic fly as Baseline-RL
                  "armor-teacher": (2.0e-3, 8e-6), "asgard-teacher": (2.2e-3, 1e-5), "recurrent-ppo": (2.3e-3, 1e-5),
                  **dict.fromkeys(("rarl", "nr-ppo", "pr-ppo"), (1.8e-3, 5.7e-6))}
"""A batch step of a search generation costs ``a + b * missions * candidates`` seconds, ``(a, b)`` by method (one
candidate's step: ``a + b * missions``): measured (2026-12-17,
the shared 2-core Xeon at load average 4.1-4.4, one torch thread, the env's default missions) over 300 steps of 16
and 100 drones: Baseline-RL 1.89 / 2.37 ms, ARMOR's onboard student 2.45 / 3.34 ms, ASGARD's 2.78 / 3.96 ms per
step (the last agrees with a 24-candidate x 100-mission thrust search against the quick ASGARD student, 331 s:
results/attacks)."""


_FORK_SHARE = 0.65
"""The drone-steps a generation flies with its candidates forked from one clean flight per mission
(:func:`asgard.eval.evaluate_forks`) over those without, from the windows of the paper search's first three
generations (512 x 100, 16 a generation; crashes and compaction not counted): 0.65 on the thrust row, 0.72 on gain,
0.57 on pitch, 0.48 on all. Measured (benchmarks/bench_search_forks.py, docs/benchmarks.md): a 16 x 100 thrust
generation against the paper-scale ASGARD student flew 0.60 of the drone-steps in 0.59 of the time."""


def _flown(job: EvalJob | SearchJob | FlightJob) -> str:
    """The method whose networks a cell, search or flight runs: its run's ``TrainJob.method`` (a variant, such as
    the privileged critic or a monitor form, costs what its method does), or ``scripted``."""
    return "scripted" if job.run is None else job.run.method


def estimate_cost_s(job: Job | CellGroup) -> float:
    """Rough seconds one worker needs for ``job`` (for ordering work and the printed estimate)."""
    if isinstance(job, CellGroup):
        alone = sum(estimate_cost_s(c) for c in job.cells)
        return alone if len(job.cells) == 1 else 0.4 * alone
    if isinstance(job, TrainJob):
        return job.timesteps / _SPEED[job.method] + 5.0
    if isinstance(job, EvalJob):
        return 5.0 + job.episodes * 5000 * _EVAL_STEP_S[_flown(job)]
    if isinstance(job, SearchJob):  # a generation's candidates fly as one batch, as long as its longest flight
        a, b = _SEARCH_STEP_S[_flown(job)]
        full, last = divmod(job.budget, job.population)
        sizes = [job.population] * full + ([last] if last else [])
        return 5.0 + sum(_generation_steps() * (a + b * _FORK_SHARE * job.missions * n) for n in sizes)
    return 3.0 + 5000 * _EVAL_STEP_S[_flown(job)] * 10


def _generation_steps() -> float:
    """Control steps a search generation's batch lasts: as long as its longest flight, which stops ``settle_s``
    after its window ends, and a window of any row may end as late as the horizon (the missions' shortest nominal
    time; the candidates of a generation spread over it; crashes, which end flights earlier, are not counted)."""
    from asgard.eval.search import SearchConfig
    from asgard.sim.simulator import SimConfig
    from asgard.tasks.missions import MissionConfig

    return (MissionConfig().min_nominal_s + SearchConfig().settle_s) * SimConfig().ctrl_hz


def _deps(job: Job | CellGroup) -> list[TrainJob | SearchJob]:
    if isinstance(job, TrainJob):
        return [job.teacher] if job.teacher is not None else []
    runs: list[TrainJob | SearchJob] = [job.run] if job.run is not None else []
    cells = job.cells if isinstance(job, CellGroup) else (job,)
    searches = {c.search: None for c in cells if isinstance(c, EvalJob) and c.search is not None}
    return [*runs, *searches]


def _order(job: Job | CellGroup) -> tuple[bool, float]:
    """Dispatch order among ready jobs: the cells of a searched attack first, as soon as their search is done (they
    take minutes and give a result that otherwise waits behind every search yet to start), then longest first,
    which balances the workers."""
    return not any(isinstance(d, SearchJob) for d in _deps(job)), -estimate_cost_s(job)


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch is imported, so it takes effect
    import torch

    torch.set_num_threads(1)
    _exit_with_parent(os.getppid())


def _exit_with_parent(parent: int, period_s: float = 2.0) -> None:
    """End this worker when the sweep that started it is gone (killed, say): an orphaned worker would go on
    training or evaluating with nobody to collect its result. Half-done work is safe: runs resume from their
    last checkpoint and a cell's records appear atomically, so either is simply done again next time."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def run_job(job: Job | CellGroup, root: str) -> tuple[str, float]:
    """Run one job (unless done) in this process; returns its label and wall seconds."""
    start = time.time()
    if isinstance(job, TrainJob):
        job.run(Path(root))
    elif isinstance(job, CellGroup):
        run_group(job.cells, Path(root))
    elif isinstance(job, SearchJob):
        run_search(job, Path(root))
    else:
        run_cell(job, Path(root))
    return job.label, time.time() - start


class _LocalBackend:
    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                        initializer=_worker_init)

    def submit(self, job: Job, root: Path) -> Any:
        return self.pool.submit(run_job, job, str(root))

    def wait(self, pending: Sequence[Any]) -> list[Any]:
        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return list(done)

    @staticmethod
    def result(handle: Future) -> tuple[str, float]:
        return handle.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class _RayBackend:
    def __init__(self, workers: int, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise ConfigError("backend='ray' needs Ray: pip install 'asgard[ray]'") from None
        self.ray = ray
        if not ray.is_initialized():
            ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                     log_to_driver=False)
        self.remote = ray.remote(num_cpus=1)(_ray_run_job)

    def submit(self, job: Job, root: Path) -> Any:
        return self.remote.remote(job, str(root))

    def wait(self, pending: Sequence[Any]) -> list[Any]:
        done, _ = self.ray.wait(list(pending), num_returns=1)
        return done

    def result(self, handle: Any) -> tuple[str, float]:
        return self.ray.get(handle)

    def close(self) -> None:
        """Leave Ray running for the caller (``ray.shutdown()`` ends a local instance)."""


def _ray_run_job(job: Job, root: str) -> tuple[str, float]:
    _worker_init()
    return run_job(job, root)


def run_jobs(jobs: Sequence[Job], root: Path, workers: int = 2, backend: str = "local", address: str | None = None,
             on_done: Callable[[Job, float], None] | None = None) -> dict[str, float]:
    """Run ``jobs`` (skipping finished ones) with dependencies respected; returns wall seconds per job label.

    Jobs whose dependency is not in ``jobs`` and not done are an error. ``on_done(job, seconds)`` is called as
    each job finishes (skipped ones with 0 s).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend={backend!r} is unknown; allowed: {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers <= 0:
        raise ConfigError(f"workers={workers!r} must be a positive integer")
    root = Path(root)
    todo = list(dict.fromkeys(jobs))
    finished: set[Job] = set()
    times: dict[str, float] = {}
    for j in todo:
        if j.done(root):
            finished.add(j)
            times[j.label] = 0.0
            if on_done is not None:
                on_done(j, 0.0)
    queue = [j for j in todo if j not in finished]
    known = set(todo)
    for j in queue:
        for d in _deps(j):
            if d not in known and not d.done(root):
                raise ConfigError(f"{j.label} needs {d.label}, which is neither done nor among the jobs to run")
    if not queue:
        return times
    queue = group_cells(queue)  # a run's cells fly together: one batch costs less per drone than many
    queue.sort(key=_order)
    runner = _LocalBackend(workers) if backend == "local" else _RayBackend(workers, address)
    running: dict[Any, Job | CellGroup] = {}
    try:
        while queue or running:
            ready = [j for j in queue if all(d in finished or d.done(root) for d in _deps(j))]
            for j in ready[: max(0, workers - len(running))]:
                queue.remove(j)
                running[runner.submit(j, root)] = j
            if not running:
                raise ConfigError(f"jobs cannot start, their dependencies failed: {[j.label for j in queue]}")
            for handle in runner.wait(list(running)):
                job = running.pop(handle)
                _, seconds = runner.result(handle)  # re-raises a job's exception here
                members = job.cells if isinstance(job, CellGroup) else (job,)
                for member in members:  # a group's cells share its time
                    finished.add(member)
                    times[member.label] = seconds / len(members)
                    if on_done is not None:
                        on_done(member, seconds / len(members))
    finally:
        runner.close()
    return times
