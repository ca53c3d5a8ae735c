"""Training and evaluation jobs of a reproduction, each cached on disk by the hash of its config.

A :class:`TrainJob` is one run (a teacher, a baseline or a student with its teacher job); its directory is
``<root>/runs/<method>_<scenario>_seed<S>_<hash8>``, where the hash covers the resolved config less the fields its
method never reads (:data:`UNUSED`: the output folder, the run name, the runner's volatile fields, the parts of
other methods) and the fields added later at their old-behaviour value (:data:`ADDED_LATER`); a student's teacher
enters as the teacher job's hash. A finished run holds ``done.json`` (wall time, timesteps, the code version that
made it: :mod:`asgard.provenance`); an unfinished one is resumed from its latest checkpoint. An :class:`EvalJob`
describes one cell (a controller under one attack, one batch of missions) whose records are
``<root>/evals/<label>.csv``, one per episode with the cell's keys as columns; :mod:`asgard.experiments.cells`
flies it (that module imports this one, never the other way round).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

from asgard.errors import ConfigError
from asgard.provenance import PROVENANCE_KEY, Provenance, current, read_provenance
from asgard.runner.config import VOLATILE_RUN_FIELDS
from asgard.tasks.waypoint import TaskConfig
from asgard.threat import ThreatModel
from asgard.utils.config import absent_value, to_plain

__all__ = ["ADDED_LATER", "DETECTION_SUFFIX", "UNUSED", "EvalJob", "FlightJob", "SearchJob", "TrainJob", "Unused",
           "config_hash", "key_of", "search_target"]

ADVERSARIAL_METHODS = ("rarl", "nr-ppo", "pr-ppo")
BASE_METHODS = ("baseline-rl", "asgard-teacher", "armor-teacher", *ADVERSARIAL_METHODS, "recurrent-ppo")
STUDENT_METHODS = ("asgard-student", "armor-student")


ALL_METHODS = (*BASE_METHODS, *STUDENT_METHODS)
DETECTION_SUFFIX = "_detection.npz"
"""A detection cell's trace (:class:`~asgard.eval.detector.DetectionTrace`) is ``<label>_detection.npz`` beside
its CSV (:attr:`EvalJob.detect`)."""
STARTED_FILE = "provenance.json"
"""File a run directory gets when :meth:`TrainJob.run` starts it: the :class:`~asgard.provenance.Provenance` of
the code that started it (a run resumed by other code descends from it, so its ``done.json`` records this one,
and the code that finished it as ``finished_under``)."""


@dataclass(frozen=True)
class Unused:
    """A config field left out of the run keys of some methods, because they never read it."""

    path: str
    """Dotted path in the config's JSON form (``teacher.monitor``; ``teacher``: the whole section)."""
    methods: tuple[str, ...]
    """The methods that do not use it."""
    why: str
    """Why they do not."""
    scenarios: tuple[str, ...] | None = None
    """Only in these training scenarios (None: in every one)."""

    def applies(self, method: str, scenario: str) -> bool:
        """Whether a run of ``method`` in ``scenario`` leaves this field out of its key."""
        return method in self.methods and (self.scenarios is None or scenario in self.scenarios)


_ARMOR_TEACHER_UNUSED = ("expected_state", "invariance_weight", "monitor", "monitor_loss", "monitor_weight",
                         "state_weight", "synthetic_attacks")

UNUSED: tuple[Unused, ...] = (
    *(Unused(f"run.{name}", ALL_METHODS, "where and how often a run writes, not what it computes")
      for name in sorted({*VOLATILE_RUN_FIELDS, "run_name", "out_dir", "experiment"})),
    Unused("teacher", ("baseline-rl", *ADVERSARIAL_METHODS), "Baseline-RL and the adversarial methods have no "
           "teacher parts"),
    Unused("adversary", ("baseline-rl", "asgard-teacher", "armor-teacher"), "only rarl, nr-ppo and pr-ppo train an "
           "adversary"),
    *(Unused(f"teacher.{name}", ("armor-teacher",), "ARMOR's teacher is its encoder alone: no monitor, no expected "
             "state, no synthetic attacks") for name in _ARMOR_TEACHER_UNUSED),
    Unused("env", STUDENT_METHODS, "a student flies its teacher's env (the teacher's key is in its key) with its own "
           "scenario, p_attack and run.num_envs, which are in its key"),
    Unused("distill.monitor_synthetic_weight", ("armor-student",), "ARMOR's student has no monitor"),
    Unused("distill.monitor_loss", ("armor-student",), "ARMOR's student has no monitor"),
    Unused("distill.monitor_synthetic_weight", ("asgard-student",), "no attacks to synthesise",
           scenarios=("nominal",)),
)
"""Every config field a method's run key leaves out, with the reason; everything else in the resolved config is
in the key (a student's ``teacher`` run directory enters as the teacher job's key, its ``scenario`` as the job's).
A path here must be a field of the method's config: a renamed field fails loudly instead of entering the key."""

ADDED_LATER: dict[str, Any] = {
    "teacher.monitor_loss": "mse",
    "distill.monitor_loss": "mse",
    "distill.lr_schedule": "constant",
    "teacher.monitor.gated": False,
    "teacher.monitor.gate_hidden": [16],
    "teacher.monitor.gate_scale": 0.1,
    "recurrent": None,
    "env.threat": {"name": "paper", "echo": False},  # asgard.threat: the paper's threat model
    "threat": {"name": "paper", "echo": False},  # a student's threat model (StudentConfig.threat)
    "blind_monitor.base": "received",  # before "blind_monitor": the first form's section, once it is left out
    # the blind-monitor ASGARD student's blind monitor (StudentConfig.blind_monitor), at its first architecture
    "blind_monitor": {"history_steps": 20, "hidden": [256, 256], "activation": "elu"},
    "env.sim.reference_force_timing": False,
    "env.task.observe_xy": absent_value(TaskConfig, "observe_xy"),  # True: what runs before the field saw
}
"""Config fields (dotted paths) added after runs were made, with the value that gives the behaviour from before
the field: at that value a run key leaves the field out, so the earlier runs keep their names. A field added to a
config enters every key that includes its section (the pinned keys in tests/test_provenance.py then fail):
declare it here when its default is the old behaviour, or in :data:`UNUSED` for the methods that never read it."""


def started_provenance(run_dir: Path) -> Provenance:
    """Who started the run in ``run_dir`` (:data:`STARTED_FILE`; legacy where the run predates it)."""
    path = Path(run_dir) / STARTED_FILE
    return read_provenance(json.loads(path.read_text()) if path.is_file() else {}, str(path))


def config_hash(record: dict[str, Any]) -> str:
    """sha256 (hex) of a JSON-ready config, keys sorted."""
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()


def _parent(record: dict[str, Any], path: str) -> tuple[dict[str, Any] | None, str]:
    *parents, name = path.split(".")
    part: Any = record
    for p in parents:
        part = part.get(p) if isinstance(part, dict) else None
    return (part if isinstance(part, dict) else None), name


def key_of(record: dict[str, Any], method: str, scenario: str) -> dict[str, Any]:
    """What a run key hashes, from a run's config dict: the config less the :data:`UNUSED` fields of ``method``
    in ``scenario`` and the :data:`ADDED_LATER` fields at their old-behaviour value.

    Raises:
        ConfigError: an :data:`UNUSED` entry names a field the config does not have.
    """
    out = json.loads(json.dumps(record, default=str))
    for entry in UNUSED:
        if entry.applies(method, scenario):
            part, name = _parent(out, entry.path)
            if part is None or name not in part:
                raise ConfigError(f"jobs.UNUSED: {entry.path!r}, declared unused by {method}, is not a field of "
                                  f"its config (fields there: {sorted(part or out)}); mend the table")
            del part[name]
    for path, old in ADDED_LATER.items():
        part, name = _parent(out, path)
        if part is not None and name in part and part[name] == old:
            del part[name]
    return out


def search_target(method: str, threat: str | None = None, distill_scenario: str | None = None) -> str:
    """What a search against a run of ``method`` (with the run's threat model and distillation scenario where it has
    them) is called in the records' ``searched_against``: ``asgard-student_blind-monitor_distill-attack-search``."""
    return method + ("" if threat is None else f"_{threat}") + (
        "" if distill_scenario is None else f"_distill-{distill_scenario}")


_TRAIN_KEYS: dict[Any, str] = {}
""":meth:`TrainJob.key` by job (jobs are frozen and hashable; the code and its presets cannot change within a process,
so neither can a key; a test that patches what a key hashes clears it)."""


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
    threat: str | None = None
    """A student's threat model (a :attr:`asgard.threat.ThreatModel.label` other than ``paper``: ``paper+echo``,
    ``blind-monitor``, ``blind-monitor+echo``; :attr:`StudentConfig.threat <asgard.methods.student.StudentConfig>`);
    None: the paper's, and the job's label and key are what they were before threat models existed."""
    monitor: str | None = None
    """An ASGARD teacher's monitor form other than the default (``asgard.methods.teacher.MONITOR_FORMS``:
    ``residual``, ``direct``); its students take it. None: the preset's (gated), and label and key as before."""
    lr_schedule: str | None = None
    """A student's ``DistillConfig.lr_schedule`` where it is not the default ``constant``: ``linear``. None: constant,
    and the key is the one such runs had before the field existed (:data:`ADDED_LATER`)."""
    distill_scenario: str | None = None
    """A student's distillation scenario where it is not its teacher's (``StudentConfig.scenario``;
    ``asgard.methods.SCENARIOS``), e.g. ``attack-search``: adversarial training against the adaptive attacker's
    search space. It adds ``_distill-<scenario>`` to the label. None: the teacher's, and label and key as before."""
    observe_xy: bool = False
    """A teacher's or baseline's ``TaskConfig.observe_xy`` (its students fly its env, so they take it). False: the
    default (x, y hidden). True: the absolute x, y shown, as before the default changed; it adds ``_absxy`` to the
    label and ``/absxy`` to the method name, and the key is the one such runs had before the field existed
    (:data:`ADDED_LATER`), so those runs are found under their key."""

    def __post_init__(self) -> None:
        from asgard.methods.teacher import MONITOR_FORMS

        allowed = (*BASE_METHODS, *STUDENT_METHODS)
        if self.method not in allowed:
            raise ConfigError(f"TrainJob.method={self.method!r} is unknown; allowed: {list(allowed)}")
        if self.monitor is not None:
            forms = [f for f in MONITOR_FORMS if f != "gated"]
            if self.method != "asgard-teacher":
                raise ConfigError(f"TrainJob.monitor={self.monitor!r}: only an asgard-teacher job takes a monitor "
                                  f"form (its students inherit it), not {self.method}")
            if self.monitor not in forms:
                raise ConfigError(f"TrainJob.monitor={self.monitor!r} is unknown; allowed: {forms} (None: the "
                                  "default, gated)")
        if not isinstance(self.observe_xy, bool):
            raise ConfigError(f"TrainJob.observe_xy={self.observe_xy!r} must be True or False")
        if self.lr_schedule is not None:
            from asgard.algos.ppo import LrSchedule

            if self.method not in STUDENT_METHODS:
                raise ConfigError(f"TrainJob.lr_schedule={self.lr_schedule!r}: only the students "
                                  f"{list(STUDENT_METHODS)} take a distillation schedule here, not {self.method}")
            allowed = [m.value for m in LrSchedule if m is not LrSchedule.CONSTANT]
            if self.lr_schedule not in allowed:
                raise ConfigError(f"TrainJob.lr_schedule={self.lr_schedule!r}: allowed {allowed} (None: constant, "
                                  "the default, so the job keeps its key)")
        if self.distill_scenario is not None:
            from asgard.methods import SCENARIOS

            if self.method not in STUDENT_METHODS:
                raise ConfigError(f"TrainJob.distill_scenario={self.distill_scenario!r}: only the students "
                                  f"{list(STUDENT_METHODS)} distil, not {self.method}")
            if self.distill_scenario not in SCENARIOS or self.distill_scenario == self.scenario:
                raise ConfigError(f"TrainJob.distill_scenario={self.distill_scenario!r}: allowed "
                                  f"{[s for s in SCENARIOS if s != self.scenario]} (None: the teacher's "
                                  f"{self.scenario!r}, so the job keeps its key)")
        if self.observe_xy and self.method in STUDENT_METHODS:
            raise ConfigError("TrainJob.observe_xy: a student flies its teacher's env; set it on the teacher job")
        if self.threat is not None:
            if self.method not in STUDENT_METHODS:
                raise ConfigError(f"TrainJob.threat={self.threat!r}: only the students {list(STUDENT_METHODS)} take "
                                  f"a threat model here, not {self.method}")
            if ThreatModel.from_label(self.threat).label == "paper":
                raise ConfigError("TrainJob.threat='paper' is the default: give None, so the job keeps its name")
        if (self.method in STUDENT_METHODS) != (self.teacher is not None):
            raise ConfigError(f"TrainJob.teacher: {self.method} {'needs' if self.teacher is None else 'takes no'} "
                              "teacher job")
        if self.teacher is not None and self.teacher.method != self.method.replace("student", "teacher"):
            raise ConfigError(f"TrainJob.teacher: {self.method} distils from a "
                              f"{self.method.replace('student', 'teacher')}, not a {self.teacher.method}")

    @property
    def name(self) -> str:
        """The method as records and tables name it: ``method``, or ``baseline-rl-privcritic`` for Baseline-RL
        with the privileged critic (the paper's second setting, a row of its own)."""
        form = self.monitor_form
        return (f"{self.method}-privcritic" if self.privileged_critic else self.method) + (
            "" if form is None else f"/{form}") + ("/absxy" if self.observes_xy else "")

    @property
    def monitor_form(self) -> str | None:
        """The monitor form of this run or, for a student, of its teacher (None: the default)."""
        return self.monitor if self.teacher is None else self.teacher.monitor

    @property
    def observes_xy(self) -> bool:
        """``TaskConfig.observe_xy`` of this run's env (a student's: its teacher's)."""
        return self.observe_xy if self.teacher is None else self.teacher.observe_xy

    @property
    def is_student(self) -> bool:
        """Whether this job distils a student."""
        return self.teacher is not None

    @property
    def label(self) -> str:
        """``<method>_<scenario>_seed<S>`` (human part of the run name)."""
        tag = ("_privcritic" if self.privileged_critic else "") + ("" if self.threat is None else f"_{self.threat}")
        tag += "" if self.monitor_form is None else f"_monitor-{self.monitor_form}"
        tag += "_absxy" if self.observes_xy else ""
        tag += "" if self.distill_scenario is None else f"_distill-{self.distill_scenario}"
        return f"{self.method}_{self.scenario}{tag}_seed{self.seed}"

    def config(self, root: Path, run_name: str | None = None) -> Any:
        """The TrainConfig (or StudentConfig) of this job, writing under ``root/runs``."""
        from asgard.methods import preset
        from asgard.methods.student import student_preset

        out = str(Path(root) / "runs")
        if self.teacher is not None:
            cfg = student_preset(self.method, self.teacher.run_dir(root), seed=self.seed, timesteps=self.timesteps,
                                 out_dir=out, run_name=run_name, progress=False)
            if self.lr_schedule is not None:
                cfg = replace(cfg, distill=replace(cfg.distill, lr_schedule=self.lr_schedule))
            if self.distill_scenario is not None:
                cfg = replace(cfg, scenario=self.distill_scenario)
            return cfg if self.threat is None else replace(cfg, threat=ThreatModel.from_label(self.threat))
        cfg = preset(self.method, self.scenario, seed=self.seed, timesteps=self.timesteps, out_dir=out,
                     privileged_critic=self.privileged_critic, run_name=run_name, progress=False)
        if self.observe_xy:
            cfg = replace(cfg, env=replace(cfg.env, task=replace(cfg.env.task, observe_xy=True)))
        if self.monitor is None:
            return cfg
        from asgard.methods.teacher import MONITOR_FORMS

        return replace(cfg, teacher=replace(cfg.teacher, monitor=MONITOR_FORMS[self.monitor]))

    def key(self) -> str:
        """Hash of everything that changes this run's results (a student's teacher by its own key); computed once
        per job and process (:data:`_TRAIN_KEYS`: building the config is most of a report's time otherwise)."""
        key = _TRAIN_KEYS.get(self)
        if key is None:
            key = _TRAIN_KEYS[self] = config_hash(self.key_record())
        return key

    def key_record(self) -> dict[str, Any]:
        """What :meth:`key` hashes: the resolved config (a student's teacher by its key) through :func:`key_of`."""
        cfg = self.config(Path("."), run_name="x")
        if self.teacher is None:
            record = to_plain(cfg.resolved())
        else:  # resolving would read the teacher's run: its key stands for it; the scenario is the config's own
            # (a distill_scenario) or else the teacher's, the job's
            record = {**to_plain(cfg), "teacher": self.teacher.key(), "scenario": cfg.scenario or self.scenario}
        return key_of(record, self.method, self.scenario)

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
        resume = run_dir.is_dir()
        if not resume:  # the code that starts a run is the one its checkpoints descend from
            run_dir.mkdir(parents=True)
            (run_dir / STARTED_FILE).write_text(json.dumps({PROVENANCE_KEY: to_plain(current())}, indent=2))
        cfg = self.config(root, run_name=run_dir.name)
        cfg = replace(cfg, run=replace(cfg.run, resume=resume))
        start = time.time()
        (train_student if self.is_student else train)(cfg)
        info = {"label": self.label, "method": self.method, "scenario": self.scenario, "seed": self.seed,
                "timesteps": self.timesteps, "wall_s": time.time() - start,
                PROVENANCE_KEY: to_plain(started_provenance(run_dir)), "finished_under": to_plain(current())}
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
        return "scripted" if self.run is None else self.run.name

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
class SearchJob(_CellJob):
    """The adaptive attacker against one run: a black-box search (:func:`asgard.eval.search.search_attack`) for the
    worst attack inside one Table 1 row's bound and window, on search missions disjoint from the evaluation
    missions of ``eval_seed``. It writes the best attack as an attack file ``root/attacks/<label>.json``
    (:mod:`asgard.attacks.files`, its provenance and wall time in its ``meta``) that evaluation cells replay
    (:attr:`EvalJob.search`); :func:`asgard.experiments.cells.run_search` runs it."""

    run: TrainJob | None
    """The run searched against (its deployed pipeline with its own defence and threat model); None: the
    scripted controller."""
    row: str
    """The Table 1 row whose bound and window the attack keeps (``asgard.attacks.TABLE1``)."""
    budget: int
    """Candidate attacks evaluated (each on every search mission)."""
    missions: int
    """Search missions."""
    seed: int = 2024
    """Seed of the search missions and of the search's own draws."""
    population: int = 8
    """Candidates per generation of the cross-entropy method."""
    eval_seed: int = 12345
    """Seed of the evaluation missions the search missions must be disjoint from (Table 2's); the cells that fly
    the attack use it."""

    folder = "attacks"

    def __post_init__(self) -> None:
        from asgard.attacks import TABLE1

        if self.row not in TABLE1:
            raise ConfigError(f"SearchJob.row={self.row!r} is unknown; allowed: {list(TABLE1)}")
        self.config()  # its checks: budget, missions, population, a search seed apart from the evaluation seed

    def config(self) -> Any:
        """The :class:`~asgard.eval.search.SearchConfig` of this search (the other settings at their defaults)."""
        from asgard.eval.search import SearchConfig

        return SearchConfig(budget=self.budget, population=self.population, missions=self.missions, seed=self.seed,
                            eval_seeds=(self.eval_seed,))

    @property
    def target(self) -> str:
        """What was searched against: the method, with the run's threat model and distillation scenario where it
        has them (``asgard-student_blind-monitor_distill-attack-search``)."""
        r = self.run
        return self.method if r is None else search_target(self.method, r.threat, r.distill_scenario)

    @property
    def attack(self) -> str:
        """The name the cells flying this attack give it: ``adaptive-<row>-vs-<target>``."""
        return f"adaptive-{self.row}-vs-{self.target}"

    def key(self) -> str:
        """Hash of the run searched (its key) and the search's settings."""
        return config_hash({"run": "scripted" if self.run is None else self.run.key(), "row": self.row,
                            "search": to_plain(self.config())})

    @property
    def label(self) -> str:
        """File stem of the attack file."""
        return f"{self._who}__search-{self.row}_b{self.budget}_m{self.missions}_s{self.seed}_{self.key()[:8]}"

    def path(self, root: Path) -> Path:
        """``root/attacks/<label>.json``."""
        return Path(root) / self.folder / f"{self.label}.json"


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
    defence: str = "own"
    """The defence it flies with (``asgard.defences.registry.DEFENCE_NAMES``; ``own``: the run's own)."""
    threat: str | None = None
    """The threat model it flies under (a ``asgard.threat.ThreatModel.label``; None: the run's own)."""
    detect: bool = False
    """Also score every step with the run's attack-class head (:mod:`asgard.eval.detector`, the same flight) and
    write the trace beside the records, ``<label>_detection.npz``; such a cell is named ``..._detect``."""
    search: SearchJob | None = None
    """Fly the attack this search found (its attack file) instead of a preset: ``attack`` is then the search's
    :attr:`SearchJob.attack` and ``seed`` its ``eval_seed`` (:meth:`searched` builds such a cell)."""

    def __post_init__(self) -> None:
        if self.search is None:
            return
        if self.attack != self.search.attack:
            raise ConfigError(f"EvalJob.attack={self.attack!r} must be its search's name {self.search.attack!r}")
        if self.seed != self.search.eval_seed:
            raise ConfigError(f"EvalJob.seed={self.seed}: the search {self.search.label} kept its missions apart "
                              f"from evaluation seed {self.search.eval_seed} only; fly its attack on that seed")

    @classmethod
    def searched(cls, run: TrainJob | None, search: SearchJob, episodes: int, defence: str = "own",
                 threat: str | None = None) -> EvalJob:
        """The cell of ``run`` under the attack ``search`` found, on the search's evaluation missions."""
        return cls(run, search.attack, episodes, search.eval_seed, defence=defence, threat=threat, search=search)

    def detection_path(self, root: Path) -> Path:
        """Where a detection cell's trace is: ``<label>_detection.npz`` beside its CSV."""
        path = self.path(root)
        return path.with_name(f"{path.stem}{DETECTION_SUFFIX}")

    def attack_source(self, root: Path) -> str:
        """What the cell's env is attacked by: the preset name, or the search's attack file under ``root``."""
        return self.attack if self.search is None else str(self.search.path(root))

    @property
    def group_key(self) -> tuple[Any, ...]:
        """Cells with the same key can fly as one batch (:class:`asgard.experiments.sweep.CellGroup`): one run,
        missions, seed, defence, threat model and detection; only their attacks differ."""
        return (self.run, self.episodes, self.seed, self.defence, self.threat, self.detect)

    folder = "evals"

    @property
    def label(self) -> str:
        """File stem of the cell's records (a defence or threat model other than the run's own is named in it)."""
        extra = ("" if self.defence == "own" else f"_{self.defence}") + ("" if self.threat is None else
                                                                          f"_{self.threat}")
        searched = "" if self.search is None else f"_{self.search.key()[:8]}"
        tail = ("_trace" if self.trace else "") + ("_detect" if self.detect else "")
        return f"{self._who}__{self.attack}{searched}_n{self.episodes}_s{self.seed}{extra}{tail}"

    def keys(self) -> dict[str, Any]:
        """The cell's columns in every record row (``defence`` and ``threat`` where not the run's own; the run's
        ``train_threat`` and ``train_distill_scenario`` where it has them; ``detect`` on a detection cell; the
        search's on a searched attack)."""
        r = self.run
        out: dict[str, Any] = {"method": self.method, "train_scenario": "none" if r is None else r.scenario,
                               "train_seed": -1 if r is None else r.seed,
                               "train_timesteps": 0 if r is None else r.timesteps, "attack": self.attack}
        if self.defence != "own":
            out["defence"] = self.defence
        if self.threat is not None:
            out["threat"] = self.threat
        if r is not None and r.threat is not None:
            out["train_threat"] = r.threat
        if r is not None and r.distill_scenario is not None:
            out["train_distill_scenario"] = r.distill_scenario
        if self.detect:
            out["detect"] = True
        if self.search is not None:
            out.update({"searched_against": self.search.target, "search_row": self.search.row,
                        "search_budget": self.search.budget, "search_missions": self.search.missions,
                        "search_seed": self.search.seed})
        return out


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
