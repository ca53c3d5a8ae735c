"""Training and evaluation jobs of a reproduction, each cached on disk by the hash of its config.

A :class:`TrainJob` is one run (a teacher, a baseline or a student with its teacher job); its directory is
``<root>/runs/<method>_<scenario>_seed<S>_<hash8>``, where the hash covers every field of the resolved config
that changes results (not the output folder, the run name or the runner's volatile fields; a student's teacher
enters as the teacher job's hash). A finished run holds ``done.json`` (wall time, timesteps); an unfinished one is
resumed from its latest checkpoint. An :class:`EvalJob` describes one cell (a controller under one attack, one
batch of missions) whose records are ``<root>/evals/<label>.csv``, one per episode with the cell's keys as columns;
:mod:`asgard.experiments.cells` flies it (that module imports this one, never the other way round).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

from asgard.errors import ConfigError
from asgard.runner.config import VOLATILE_RUN_FIELDS

__all__ = ["EvalJob", "FlightJob", "TrainJob", "config_hash"]

BASE_METHODS = ("baseline-rl", "asgard-teacher", "armor-teacher")
STUDENT_METHODS = ("asgard-student", "armor-student")


ADDED_LATER: dict[str, dict[str, Any]] = {
    "teacher": {"monitor_loss": "mse"},
    "distill": {"monitor_loss": "mse"},
}
"""Config fields added after runs were made, per config section, with the value that gives the behaviour from
before the field: at that value a run key leaves the field out, so the earlier runs keep their names."""


def config_hash(record: dict[str, Any]) -> str:
    """sha256 (hex) of a JSON-ready config, keys sorted."""
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()


def _stable(record: dict[str, Any]) -> dict[str, Any]:
    """A config dict less what never changes results (output folder, run name, volatile runner fields)."""
    out = json.loads(json.dumps(record, default=str))
    run = out.get("run", {})
    for name in (*VOLATILE_RUN_FIELDS, "run_name", "out_dir", "experiment"):
        run.pop(name, None)
    return out


@dataclass(frozen=True)
class TrainJob:
    """One training run of a reproduction."""

    method: str
    """baseline-rl, asgard-teacher, armor-teacher, asgard-student or armor-student."""
    scenario: str
    """Training scenario (``asgard.methods.SCENARIOS``); a student's must equal its teacher's."""
    seed: int
    """Seed of the run."""
    timesteps: int
    """Budget, env steps over all envs."""
    teacher: TrainJob | None = None
    """The teacher job (students only)."""
    privileged_critic: bool = False
    """Baseline-RL with x_t given to the critic only."""

    def __post_init__(self) -> None:
        allowed = (*BASE_METHODS, *STUDENT_METHODS)
        if self.method not in allowed:
            raise ConfigError(f"TrainJob.method={self.method!r} is unknown; allowed: {list(allowed)}")
        if (self.method in STUDENT_METHODS) != (self.teacher is not None):
            raise ConfigError(f"TrainJob.teacher: {self.method} {'needs' if self.teacher is None else 'takes no'} "
                              "teacher job")
        if self.teacher is not None and self.teacher.method != self.method.replace("student", "teacher"):
            raise ConfigError(f"TrainJob.teacher: {self.method} distils from a "
                              f"{self.method.replace('student', 'teacher')}, not a {self.teacher.method}")

    @property
    def is_student(self) -> bool:
        """Whether this job distils a student."""
        return self.teacher is not None

    @property
    def label(self) -> str:
        """``<method>_<scenario>_seed<S>`` (human part of the run name)."""
        tag = "_privcritic" if self.privileged_critic else ""
        return f"{self.method}_{self.scenario}{tag}_seed{self.seed}"

    def config(self, root: Path, run_name: str | None = None) -> Any:
        """The TrainConfig (or StudentConfig) of this job, writing under ``root/runs``."""
        from asgard.methods import preset
        from asgard.methods.student import student_preset

        out = str(Path(root) / "runs")
        if self.teacher is not None:
            return student_preset(self.method, self.teacher.run_dir(root), seed=self.seed, timesteps=self.timesteps,
                                  out_dir=out, run_name=run_name, progress=False)
        return preset(self.method, self.scenario, seed=self.seed, timesteps=self.timesteps, out_dir=out,
                      privileged_critic=self.privileged_critic, run_name=run_name, progress=False)

    def key(self) -> str:
        """Hash of everything that changes this run's results (a student's teacher by its own key)."""
        return config_hash(self.key_record())

    def key_record(self) -> dict[str, Any]:
        """What :meth:`key` hashes: the resolved config less output names, volatile runner fields and the parts
        the method does not use."""
        if self.teacher is not None:
            cfg = self.config(Path("."), run_name="x")
            record = {k: v for k, v in cfg.to_dict().items() if k not in ("teacher", "env")}
            record.update(teacher=self.teacher.key(), scenario=self.scenario)
            if self.method != "asgard-student" or self.scenario == "nominal":  # no monitor / no attacks: unused
                record["distill"].pop("monitor_synthetic_weight", None)
        else:
            record = self.config(Path("."), run_name="x").resolved().to_dict()
            # only what the method uses: a field added later to the ASGARD parts must not rename other runs
            if self.method == "baseline-rl":
                record.pop("teacher", None)
            elif self.method == "armor-teacher":
                record["teacher"] = {"encoder": record["teacher"]["encoder"]}
        for section, fields in ADDED_LATER.items():
            part = record.get(section)
            for name, old in fields.items():
                if isinstance(part, dict) and part.get(name) == old:
                    del part[name]
        return _stable(record)

    def run_dir(self, root: Path) -> Path:
        """``root/runs/<label>_<hash8>``."""
        return Path(root) / "runs" / f"{self.label}_{self.key()[:8]}"

    def done(self, root: Path) -> bool:
        """Whether the run finished (``done.json`` written)."""
        return (self.run_dir(root) / "done.json").is_file()

    def run(self, root: Path) -> Path:
        """Train (or resume) the run unless it is done; returns its run directory."""
        from asgard.methods import train
        from asgard.methods.student import train_student

        run_dir = self.run_dir(root)
        if self.done(root):
            return run_dir
        if self.teacher is not None and not self.teacher.done(root):
            raise ConfigError(f"{self.label}: its teacher {self.teacher.label} has not finished training")
        cfg = self.config(root, run_name=run_dir.name)
        cfg = replace(cfg, run=replace(cfg.run, resume=run_dir.is_dir()))
        start = time.time()
        (train_student if self.is_student else train)(cfg)
        info = {"label": self.label, "method": self.method, "scenario": self.scenario, "seed": self.seed,
                "timesteps": self.timesteps, "wall_s": time.time() - start}
        (run_dir / "done.json").write_text(json.dumps(info, indent=2))
        return run_dir


class _CellJob:
    """What evaluation cells and flights share: the run they fly, their file under ``root/<folder>``, done-ness.
    A job only describes its cell; :func:`asgard.experiments.cells.run_cell` flies it."""

    run: TrainJob | None
    folder: ClassVar[str]

    @property
    def method(self) -> str:
        """The evaluated method (``scripted`` for the reference controller)."""
        return "scripted" if self.run is None else self.run.method

    @property
    def label(self) -> str:
        raise NotImplementedError

    @property
    def _who(self) -> str:
        return "scripted" if self.run is None else f"{self.run.label}_{self.run.key()[:8]}"

    def path(self, root: Path) -> Path:
        """``root/<folder>/<label>.csv`` (a JSON with its worker time beside it)."""
        return Path(root) / self.folder / f"{self.label}.csv"

    def done(self, root: Path) -> bool:
        """Whether the file exists (written last, so a cut job leaves none)."""
        return self.path(root).is_file()


@dataclass(frozen=True)
class EvalJob(_CellJob):
    """One evaluation cell: a trained run (or the scripted controller) under one attack preset."""

    run: TrainJob | None
    """The run to evaluate (its deployed pipeline: students run onboard); None: the scripted controller."""
    attack: str
    """Attack preset (``asgard.attacks.PRESETS``) or ``none``."""
    episodes: int
    """Missions in the batch."""
    seed: int = 12345
    """Seed of the missions and attack windows (the same for every method, so cells are paired)."""
    trace: bool = False
    """Also write the attitude error over time under attack (``<label>_attitude.csv``)."""

    folder = "evals"

    @property
    def label(self) -> str:
        """File stem of the cell's records."""
        return f"{self._who}__{self.attack}_n{self.episodes}_s{self.seed}{'_trace' if self.trace else ''}"

    def keys(self) -> dict[str, Any]:
        """The cell's columns in every record row."""
        r = self.run
        return {"method": self.method, "train_scenario": "none" if r is None else r.scenario,
                "train_seed": -1 if r is None else r.seed, "train_timesteps": 0 if r is None else r.timesteps,
                "attack": self.attack}


@dataclass(frozen=True)
class FlightJob(_CellJob):
    """One flight of a fixed mission (the paper's Fig. 4): positions and attack steps as CSV."""

    run: TrainJob | None
    """The run to fly (its deployed pipeline); None: the scripted controller."""
    mission: str
    """A fixed mission (``asgard.tasks.FIXED_MISSIONS``)."""
    attack: str
    """Attack preset or ``none``."""
    seed: int = 0
    """Seed of the attack window."""

    folder = "flights"

    @property
    def label(self) -> str:
        """File stem of the flight."""
        return f"{self._who}__{self.mission}_{self.attack}_s{self.seed}"
