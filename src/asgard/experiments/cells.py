"""Flying the cells of a reproduction: a controller from a job, its evaluation env, and the records it writes.

Every cell's CSV has the cell's keys (method, training scenario and seed, attack) in front of the
:class:`~asgard.eval.EpisodeRecord` columns, so any table is a group-by over the concatenated records. A cell
with ``trace`` also writes ``<label>_attitude.csv``: the roll and pitch error (deg, against level flight, the
attitude the velocity PID holds at a constant commanded velocity in our drag-free model) of every episode at
each second since its attack started (the paper's Fig. 5). The JSON beside a cell's or flight's CSV holds its
worker time and the code version that made it (:mod:`asgard.provenance`).
"""

from __future__ import annotations

import csv
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from asgard.attacks.files import attack_settings
from asgard.defences.registry import fly_under, use_defence
from asgard.envs import EnvConfig
from asgard.errors import ConfigError
from asgard.eval import evaluate_cells
from asgard.eval.evaluate import Controller
from asgard.experiments.jobs import EvalJob, FlightJob, SearchJob, TrainJob
from asgard.provenance import PROVENANCE_KEY, current
from asgard.threat import ThreatModel
from asgard.utils.config import to_plain

__all__ = ["attack_env", "controller_for", "evaluate_group", "fly_cell", "read_cells", "run_cell", "run_group",
           "run_search"]


def controller_for(job: TrainJob | None, root: Path) -> tuple[Controller, EnvConfig]:
    """The deployed controller of a finished job (students: the onboard pipeline) and its env; None: scripted."""
    if job is None:
        from asgard.controllers.scripted import ScriptedController

        return ScriptedController(), EnvConfig()
    from asgard.deploy.fly import load_controller

    controller, env, _ = load_controller(job.run_dir(root))
    return controller, env


def attack_env(env: EnvConfig, attack: str) -> EnvConfig:
    """``env`` with every episode under ``attack`` (a preset name, the zoo's included; ``none``: no attack; or an
    attack file, :mod:`asgard.attacks.files`) and no training extras."""
    sampler, window = attack_settings(attack)
    return replace(env, attack=sampler, attack_window=window, clean_next_state=False)


class _AttitudeTrace:
    """Collects roll and pitch (deg) of recorded steps under attack, by whole seconds since the attack began."""

    def __init__(self, episodes: int, hz: int) -> None:
        self.hz = hz
        self.since = np.full(episodes, -1)
        self.rows: list[tuple[int, int, float, float]] = []

    def __call__(self, step: int, obs: np.ndarray, info: dict[str, Any], recording: np.ndarray) -> None:
        active = info["attack_active"] & recording
        self.since = np.where(active & (self.since < 0), step, self.since)
        on_second = active & ((step - self.since) % self.hz == 0)
        for i in np.flatnonzero(on_second):
            roll, pitch = np.degrees(obs[i, 3:5])
            self.rows.append((int(i), int((step - self.since[i]) // self.hz), float(roll), float(pitch)))

    def write(self, path: Path, keys: dict[str, Any]) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow([*keys, "episode", "t_attack_s", "roll_err_deg", "pitch_err_deg"])
            for row in self.rows:
                w.writerow([*keys.values(), *row])


def evaluate_group(jobs: tuple[EvalJob, ...], root: Path) -> None:
    """Fly cells of one run, episode count and seed as one batch (:func:`asgard.eval.evaluate_cells`: each
    cell's records are those it gives alone; a single cell flies alone) and write each cell's files; each JSON
    gets an equal share of the group's wall time."""
    import json
    import time

    first = jobs[0]
    if any(j.group_key != first.group_key for j in jobs):
        raise ConfigError("evaluate_group: cells of one group must share their run, episodes, seed, defence and "
                          "threat model (EvalJob.group_key)")
    start = time.time()
    controller, env = controller_for(first.run, root)
    if first.threat is not None:
        env = replace(env, threat=ThreatModel.from_label(first.threat))
        fly_under(controller, env.threat)
    use_defence(controller, first.defence, env.sim, env.threat)
    traces = [_AttitudeTrace(j.episodes, env.sim.ctrl_hz) if j.trace else None for j in jobs]
    envs = [attack_env(env, j.attack_source(root)) for j in jobs]
    detections: list[Any] = [None] * len(jobs)
    if first.detect:  # the same flight, each step scored by the run's attack-class head
        from asgard.eval.detector import evaluate_cells_detection

        flown = evaluate_cells_detection(controller, envs, first.episodes, seed=first.seed, on_step=traces)
        cells, detections = [r for r, _ in flown], [d for _, d in flown]
    else:
        cells = evaluate_cells(controller, envs, episodes=first.episodes, seed=first.seed, on_step=traces)
    share = (time.time() - start) / len(jobs)
    for job, records, trace, detection in zip(jobs, cells, traces, detections, strict=True):
        path = job.path(root)
        keys = job.keys()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            rows = [{**keys, **asdict(r)} for r in records]
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        if trace is not None:
            trace.write(path.with_name(f"{path.stem}_attitude.csv"), keys)
        if detection is not None:
            detection.save(job.detection_path(root))
        path.with_suffix(".json").write_text(json.dumps({**keys, "episodes": job.episodes, "wall_s": share,
                                                         "cells_flown_together": len(jobs),
                                                         PROVENANCE_KEY: to_plain(current())}))
        tmp.replace(path)  # the records appear last: a cell is done exactly when its CSV exists


def fly_cell(job: FlightJob, root: Path, path: Path) -> None:
    """Fly ``job``'s mission once and write ``t_s, x, y, z, attack_active`` rows (and a JSON summary)."""
    import json
    import time

    from asgard.deploy.fly import fly_mission

    start = time.time()
    controller, env = controller_for(job.run, root)
    flight = fly_mission(controller, env, job.mission, job.attack, seed=job.seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    hz = env.sim.ctrl_hz
    active = np.concatenate([[False], flight.attack_active])  # row t: position after step t
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "x", "y", "z", "attack_active"])
        for t, (p, a) in enumerate(zip(flight.positions, active, strict=True)):
            w.writerow([t / hz, *map(float, p), bool(a)])
    summary = {"method": job.method, **flight.summary(), "path": flight.path.tolist(), "wall_s": time.time() - start,
               PROVENANCE_KEY: to_plain(current())}
    path.with_suffix(".json").write_text(json.dumps(summary, indent=2))
    tmp.replace(path)


def run_cell(job: EvalJob | FlightJob, root: Path) -> Path:
    """Fly ``job`` (an evaluation cell or a flight) unless it is done; returns its CSV path."""
    path = job.path(root)
    if not job.done(root):
        if isinstance(job, EvalJob):
            evaluate_group((job,), root)
        else:
            fly_cell(job, root, path)
    return path


def run_search(job: SearchJob, root: Path) -> Path:
    """Run the adaptive attacker of ``job`` unless it is done (:func:`asgard.eval.search.search_attack` against
    the run's deployed controller on its own env, defence and threat model) and write the best attack as the
    job's attack file (its ``meta``: the search's record, the job, the wall time, the code's provenance);
    returns the file's path. The search checkpoints after every generation (``<label>.checkpoint`` beside the
    attack file, removed once the file is written), so an interrupted sweep resumes it where it stopped."""
    import time

    from asgard.attacks import TABLE1
    from asgard.attacks.files import save_attack
    from asgard.eval.search import search_attack, search_env

    path = job.path(root)
    if job.done(root):
        return path
    start = time.time()
    controller, env = controller_for(job.run, root)
    checkpoint = path.with_suffix(".checkpoint")  # resumed after an interruption: the job's key is in its name
    result = search_attack(controller, search_env(env), TABLE1[job.row], job.config(), checkpoint=checkpoint)
    tmp = save_attack(path.with_suffix(".tmp"), result.best.window,
                      {**result.meta(), "job": job.label, "attack": job.attack, "searched_against": job.target,
                       "wall_s": result.wall_s, "wall_s_this_process": time.time() - start,
                       PROVENANCE_KEY: to_plain(current())})
    tmp.replace(path)  # the attack file appears last: a search is done exactly when it exists
    checkpoint.unlink(missing_ok=True)
    return path


def run_group(jobs: tuple[EvalJob, ...], root: Path) -> None:
    """Fly the cells of ``jobs`` that are not done, as one batch (:func:`evaluate_group`)."""
    todo = tuple(j for j in jobs if not j.done(root))
    if todo:
        evaluate_group(todo, root)


def read_cells(paths: list[Path]) -> list[dict[str, Any]]:
    """Rows of cell CSVs, numbers and booleans parsed."""
    out: list[dict[str, Any]] = []
    for p in paths:
        with open(p, newline="") as f:
            for row in csv.DictReader(f):
                out.append({k: _parse(v) for k, v in row.items()})
    return out


def _parse(v: str) -> Any:
    if v in ("True", "False"):
        return v == "True"
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v
