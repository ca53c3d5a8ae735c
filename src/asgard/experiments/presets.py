"""The paper's experiments as data: which runs each table and figure needs, and at what scale.

A :class:`Scale` fixes budgets, seeds and episodes; :func:`build_plan` turns a scale and a choice of experiments
into the training jobs (teachers before their students), evaluation cells and flights, with shared runs
appearing once. ``quick`` covers every table and figure at reduced scale; ``paper`` is the paper's scale.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from asgard.attacks import ZOO_PRESET_NAMES
from asgard.errors import ConfigError
from asgard.experiments.jobs import EvalJob, FlightJob, SearchJob, TrainJob

__all__ = ["ATTACKS", "BASELINES", "EXPERIMENTS", "OPT_IN", "SCALES", "Plan", "Scale", "baseline_job", "build_plan",
           "get_scale"]

ATTACKS: tuple[str, ...] = ("pitch", "roll", "thrust", "gain", "all")
"""Table 2's attacks (Table 1 presets)."""
ZERO_SHOT: dict[str, tuple[str, tuple[str, ...]]] = {
    "zeroshot-pitch": ("pitch-only", ("roll", "thrust", "gain")),
    "zeroshot-gain": ("gain-only", ("pitch", "roll", "thrust")),
}
"""Zero-shot experiments: training scenario and the unseen attacks evaluated."""
STEALTHY: tuple[str, ...] = ("roll-ramp", "roll-step")
"""The stealthy table's attacks."""
BASELINES: dict[str, str] = {"baseline-rl-privcritic": "attack-mix", "recurrent-ppo": "attack-mix",
                             "nr-ppo": "nominal", "pr-ppo": "nominal", "rarl": "nominal"}
"""The robust-RL baselines beyond the paper's two (docs/baselines.md) → their training scenario (the preset's:
the adversarial methods train against their learned adversary instead of the scripted attacks)."""
EXPERIMENTS: tuple[str, ...] = ("table2", "zeroshot-pitch", "zeroshot-gain", "stealthy", "fig3a", "fig3b", "fig4",
                                "fig5", "baselines", "robustness", "threat-models", "monitor-ablation", "xy-ablation")
"""Every table and figure of the paper's evaluation; ``baselines``: the :data:`BASELINES` in Table 2 and the
stealthy table, with their training curves; ``robustness`` (beyond the paper: the attack zoo, the adaptive attacker
and its cross-application, the threat models, detection; :func:`_robustness`, on ``Scale.robustness_seeds``);
``threat-models``: the robustness experiment's threat-model part alone, on every seed (:func:`_threat_models`: the
cheap part of it, so that its students can be reported at every seed); ``monitor-ablation``: the ASGARD
student with each monitor form (``asgard.methods.teacher.MONITOR_FORMS``) under Table 2's attacks and, trained on
one channel, under the unseen ones (:func:`_monitor_ablation`); ``xy-ablation``: Baseline-RL and the ASGARD and
ARMOR teachers and students trained with the absolute x, y shown in the observation
(``TaskConfig.observe_xy=True``), under none and Table 2's attacks (:func:`_xy_ablation`)."""
OPT_IN: tuple[str, ...] = ("robustness", "threat-models", "monitor-ablation", "xy-ablation")
"""Experiments no preset runs by default (``Scale.experiments``): ``asgard reproduce --add robustness`` adds one."""
ROBUSTNESS_METHODS: tuple[str, ...] = ("baseline-rl", "armor-student", "asgard-student")
"""The deployed methods of the robustness experiment (trained on attack-mix); each is also searched against."""
REFERENCE_DEFENCES: tuple[str, ...] = ("recompute", "observer")
"""The reference defences flown on the ASGARD student in the robustness experiment (asgard.defences.registry)."""
RULE_REFERENCES: tuple[tuple[str, str], ...] = (("baseline-rl", "clip"),)
"""(method, defence) references flown beside them in the robustness experiment: Baseline-RL with the ``clip`` rule,
the trivial defence on the plain policy (would a one-line rule do as well as ASGARD on the zoo and the searched
attacks?)."""
QUICK_ZOO: tuple[str, ...] = ("all-sinusoid", "all-pulse", "all-walk", "all-flip", "all-scale", "all-freeze",
                              "all-replay", "all-noise", "all-levels", "all-flip-noise", "all-freeze-sinusoid",
                              "all-walk-pulse")
"""The zoo attacks of a small robustness experiment: every zoo profile once, on Table 1's row ``all``."""
THREAT_MODELS: tuple[str, ...] = ("blind-monitor", "paper+echo", "blind-monitor+echo")
"""The threat models (besides the paper's) the robustness experiment trains ASGARD students under."""
FIG4_MISSION = "straight-then-right"
"""The fixed mission of Fig. 4."""


@dataclass(frozen=True)
class Scale:
    """Budgets of one reproduction preset."""

    name: str
    """Preset name."""
    nominal_timesteps: int
    """Training budget of Baseline-RL and the teacher under no attack (Fig. 3a), env steps."""
    attack_timesteps: int
    """Training budget of Baseline-RL and the teachers under attacks, env steps."""
    student_timesteps: int
    """Distillation budget of every student trained under attacks, env steps."""
    nominal_student_timesteps: int
    """Distillation budget of the students of nominal teachers (Fig. 3a), env steps. A student's training curve
    is made of the episodes it finishes, and a nominal student that hovers short of its last waypoint finishes
    an episode only at the time limit (4 800 - 9 000 control steps per env): at 3e5 steps over 64 envs (4 700
    per env) two of three paper-scale nominal ASGARD students finished 0 and 3 episodes, so their curves were
    empty or nearly so."""
    zeroshot_timesteps: int | None = None
    """Training budget of the zero-shot teachers (pitch-only, gain-only), env steps; None: ``attack_timesteps``.
    The quick preset trains them smaller, to fit in ``make run``'s time, and its report says so."""
    zeroshot_student_timesteps: int | None = None
    """Distillation budget of the zero-shot students, env steps; None: ``student_timesteps``."""
    student_lr_schedule: str = "constant"
    """Every student's ``DistillConfig.lr_schedule`` (``constant`` or ``linear``; :meth:`student_job`)."""
    seeds: int = 1
    """Training seeds per method (0 .. seeds - 1)."""
    episodes: int = 100
    """Missions per evaluation cell."""
    flights: int = 4
    """Attack draws per method in Fig. 4."""
    eval_seed: int = 12345
    """Seed of the evaluation missions (the same for every method)."""
    experiments: tuple[str, ...] = tuple(e for e in EXPERIMENTS if e not in OPT_IN)
    """What ``asgard reproduce`` runs without ``--only`` (a subset of :data:`EXPERIMENTS`; ``--add`` adds to it):
    never the :data:`OPT_IN` ones by default."""
    zoo_attacks: tuple[str, ...] = QUICK_ZOO
    """The robustness experiment's zoo attacks (``asgard.attacks.ZOO_PRESET_NAMES``)."""
    search_rows: tuple[str, ...] = ("thrust",)
    """Table 1 rows the adaptive attacker searches (``asgard.attacks.TABLE1``), against each deployed method."""
    search_budget: int = 16
    """Candidate attacks per search (each flown on every search mission)."""
    search_missions: int = 16
    """Search missions per candidate (drawn from ``search_seed``, disjoint from the evaluation missions)."""
    search_population: int = 8
    """Candidates per generation of the search's cross-entropy method."""
    search_seed: int = 2024
    """Seed of the search missions (must differ from ``eval_seed``)."""
    threat_models: tuple[str, ...] = THREAT_MODELS
    """Threat models (``asgard.threat.ThreatModel`` labels other than ``paper``) the robustness experiment trains
    and evaluates ASGARD students under, beside the paper's."""
    robustness_seeds: int | None = None
    """Training seeds the robustness experiment covers (0 .. n - 1; None: all ``seeds``), and whose threat-model
    students the adaptive attacker searches against (both experiments, :func:`_threat_models`)."""
    hardened_threat_models: tuple[str, ...] = ()
    """Threat models of ``threat_models`` whose student is also trained adversarially (:func:`_threat_models`): a
    second student distilled under the ``attack-search`` scenario (Table 1's five and the adaptive attacker's search
    space of every row, drawn at random), flown with its own defence under no attack and Table 2's attacks on every
    seed, and on the seeds the searches cover under the attacks found against the attack-mix student (do they
    transfer?) and under the attacks a search finds against it."""
    threat_student_lr_schedule: str | None = None
    """``DistillConfig.lr_schedule`` of the threat-model students (:func:`_threat_models`); None:
    ``student_lr_schedule``. Measured at paper scale (docs/robustness.md, 2026-12-25): distilled at the constant
    rate, the blind-monitor students failed clean flights on 2 of 3 seeds, and with ``linear`` all three flew
    them; the paper preset sets ``linear`` (since 2026-12-25; the constant-rate threat records are in
    results/archive/threat_students_constant_lr/)."""

    def __post_init__(self) -> None:
        for name in ("nominal_timesteps", "attack_timesteps", "student_timesteps", "nominal_student_timesteps",
                     "seeds", "episodes", "flights"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ConfigError(f"Scale.{name}={v!r} must be a positive integer")
        for name in ("zeroshot_timesteps", "zeroshot_student_timesteps", "robustness_seeds"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v <= 0):
                raise ConfigError(f"Scale.{name}={v!r} must be a positive integer or None")
        from asgard.algos.ppo import LrSchedule

        LrSchedule.checked("Scale.student_lr_schedule", self.student_lr_schedule)
        if self.threat_student_lr_schedule is not None:
            LrSchedule.checked("Scale.threat_student_lr_schedule", self.threat_student_lr_schedule)
        unknown = [e for e in self.experiments if e not in EXPERIMENTS]
        if unknown or not self.experiments:
            raise ConfigError(f"Scale.experiments={list(self.experiments)!r}: unknown {unknown}; allowed: "
                              f"{list(EXPERIMENTS)}")
        self._check_robustness()

    def _check_robustness(self) -> None:
        """The robustness fields name known zoo attacks, rows and threat models."""
        from asgard.attacks import TABLE1
        from asgard.threat import ThreatModel

        for name, allowed in (("zoo_attacks", ZOO_PRESET_NAMES), ("search_rows", tuple(TABLE1))):
            bad = [v for v in getattr(self, name) if v not in allowed]
            if bad:
                raise ConfigError(f"Scale.{name}: {bad} unknown; allowed: {list(allowed)}")
        for name in ("search_budget", "search_missions", "search_population"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ConfigError(f"Scale.{name}={v!r} must be a positive integer")
        if self.search_seed == self.eval_seed:
            raise ConfigError(f"Scale.search_seed={self.search_seed} equals eval_seed: the search missions must be "
                              "disjoint from the evaluation missions")
        for label in self.threat_models:
            if ThreatModel.from_label(label).label == "paper":
                raise ConfigError("Scale.threat_models: 'paper' is Table 2's student already; list the others")
        bad = [label for label in self.hardened_threat_models if label not in self.threat_models]
        if bad:
            raise ConfigError(f"Scale.hardened_threat_models: {bad} not in threat_models; allowed: "
                              f"{list(self.threat_models)}")

    @property
    def robustness_covered(self) -> int:
        """How many training seeds (0 .. n - 1) the robustness experiment and the threat-model searches cover."""
        return min(self.robustness_seeds or self.seeds, self.seeds)

    def budgets(self, scenario: str) -> tuple[int, int]:
        """``(training, distillation)`` budgets of a scenario's runs, env steps."""
        if scenario == "nominal":
            return self.nominal_timesteps, self.nominal_student_timesteps
        if scenario in {s for s, _ in ZERO_SHOT.values()}:
            return (self.zeroshot_timesteps or self.attack_timesteps,
                    self.zeroshot_student_timesteps or self.student_timesteps)
        return self.attack_timesteps, self.student_timesteps

    def student_job(self, teacher: TrainJob, schedule: str | None = None, **fields: Any) -> TrainJob:
        """The student of ``teacher`` at this scale: its method, scenario and seed, the scenario's distillation
        budget and ``schedule`` (None: :attr:`student_lr_schedule`; ``fields``: other :class:`TrainJob` fields,
        e.g. ``threat``)."""
        schedule = schedule or self.student_lr_schedule
        schedule = None if schedule == "constant" else schedule
        return TrainJob(teacher.method.replace("teacher", "student"), teacher.scenario, teacher.seed,
                        self.budgets(teacher.scenario)[1], teacher=teacher, lr_schedule=schedule, **fields)


SCALES: dict[str, Scale] = {
    # quick: Table 2 (and the stealthy table and Fig. 4-5, which fly the same runs) at budgets measured to
    # converge. Teachers and Baseline-RL 2.46e6 steps (150 PPO iterations): with the absolute x, y hidden (the
    # default since 2026-12-17) the ASGARD teacher's checkpoint at 2.46e6 steps of the 4.1e6 quick run flew 100 %
    # at 0.5 m with no crash on clean missions and under every Table 1 attack (seed 0, 32 missions per attack; the
    # learning rate is constant, so a 2.46e6 run is that checkpoint); with x, y shown it needed 4.1e6 (2026-12-16:
    # at 3e6 28 % crashes under thrust). Students 1e6: at 5.12e5 one
    # teacher's student flew 100 % at 0.5 m under every attack (a checkpoint of its 1e6 run), but the same preset
    # retrained by today's code (same key; its teacher differs at float rounding since commit 6a6a213, see
    # docs/paper-mapping.md) gave a 5.12e5 student 66-78 % at 0.5 m and a 1e6 one 88-97 % (all 100 % within 5 m,
    # no crash; 2026-12-16, 32 missions); the zero-shot and nominal (Fig. 3a) runs
    # smaller, to fit make run's time (the report says which are not converged). The students' learning rate
    # falls linearly (DistillConfig.lr_schedule). At a constant one the loss does not settle and where the run
    # stops decides the student's precision: make run's 1e6 ASGARD student flew 100 % at 0.5 m on the Intel Xeon
    # that made the report of 119fe94 and 69-72 % (all within 5 m, no crash; 28-31 % time-outs) on an AMD EPYC,
    # a float-rounding apart, while its own 5.1e5 and 7.7e5 checkpoints flew 100 %. Measured 2026-12-25 on the
    # AMD EPYC, one quick teacher, 32 missions per Table 2 attack: constant, seeds 0 / 1: 69-72 % / 100 % at 0.5 m;
    # linear, seeds 0 / 1 at 1e6 and seed 0 at 5e5: 100 % at 0.5 m under every attack, no crash
    "quick": Scale("quick", nominal_timesteps=400_000, attack_timesteps=2_457_600, student_timesteps=1_000_000,
                   nominal_student_timesteps=200_000, zeroshot_timesteps=400_000, zeroshot_student_timesteps=100_000,
                   student_lr_schedule="linear", seeds=1, episodes=32, flights=2,
                   # make run's time: the robust-RL baselines (five more trainings) only with --only baselines;
                   # robustness (opt-in: 0.6 h of worker time) at a smoke scale: every zoo profile once on row all,
                   # a 16-candidate search of the thrust row over 16 missions per method (the target is
                   # >= 500 candidates over 100 missions), the three other threat models
                   experiments=tuple(e for e in EXPERIMENTS if e not in ("baselines", *OPT_IN)),
                   zoo_attacks=QUICK_ZOO, search_rows=("thrust",), search_budget=16, search_missions=16),
    # the paper: 10e5 nominal steps (Fig. 3a), 100e5 under attack (Fig. 3b's axis), five seeds (its students at a
    # constant learning rate, as its committed runs were distilled; the linear schedule came later); it gives no
    # student budget, only that its student reaches the plateau within 3e5 steps (Fig. 3a); the stateful student
    # needs 1e6 (measured: at 3e5 steps it had not left the start of its curve; see DistillConfig.n_epochs), so
    # 1e6 for every student, Fig. 3a's whole axis; 100 episodes per cell (ours)
    "paper": Scale("paper", nominal_timesteps=1_000_000, attack_timesteps=10_000_000, student_timesteps=1_000_000,
                   nominal_student_timesteps=1_000_000, seeds=5, episodes=100, flights=4,
                   # robustness (opt-in): every zoo preset; the adaptive target, >= 500 candidates over 100
                   # search missions, on the thrust and gain rows; seed 0 first (the order)
                   zoo_attacks=ZOO_PRESET_NAMES, search_rows=("thrust", "gain"), search_budget=512,
                   search_missions=100, search_population=16, robustness_seeds=1,
                   # the threat-model students at the linear rate: at the constant one the blind-monitor students
                   # failed clean flights on 2 of 3 seeds (docs/robustness.md, 2026-12-25)
                   threat_student_lr_schedule="linear",
                   # adversarial training where a searched attack broke the student (docs/robustness.md,
                   # 2026-12-25: every blind defence crashed under its searched thrust attack)
                   hardened_threat_models=("blind-monitor", "blind-monitor+echo")),
}
"""The reproduction presets."""


def get_scale(name: str, seeds: int | None = None, episodes: int | None = None) -> Scale:
    """A preset scale, optionally with fewer/more seeds or episodes."""
    if name not in SCALES:
        raise ConfigError(f"preset={name!r} is unknown; allowed: {list(SCALES)}")
    s = SCALES[name]
    return replace(s, seeds=s.seeds if seeds is None else seeds, episodes=s.episodes if episodes is None else episodes)


@dataclass
class Plan:
    """Everything one reproduction trains, evaluates and flies."""

    scale: Scale
    experiments: tuple[str, ...]
    train: list[TrainJob] = field(default_factory=list)
    """Training jobs, every teacher before its students."""
    evals: list[EvalJob] = field(default_factory=list)
    """Evaluation cells."""
    flights: list[FlightJob] = field(default_factory=list)
    """Fig. 4 flights."""
    searches: list[SearchJob] = field(default_factory=list)
    """Adaptive-attacker searches (the robustness experiment), each before the cells that fly its attack."""
    curves: list[TrainJob] = field(default_factory=list)
    """Runs whose training curves are reported (Fig. 3)."""

    def add_train(self, job: TrainJob) -> TrainJob:
        if job.teacher is not None:
            self.add_train(job.teacher)
        if job not in self.train:
            self.train.append(job)
        return job

    def add_eval(self, job: EvalJob) -> None:
        if job.run is not None:
            self.add_train(job.run)
        if job.search is not None:
            self.add_search(job.search)
        if job not in self.evals:
            self.evals.append(job)

    def add_search(self, job: SearchJob) -> SearchJob:
        if job.run is not None:
            self.add_train(job.run)
        if job not in self.searches:
            self.searches.append(job)
        return job

    def add_flight(self, job: FlightJob) -> None:
        if job.run is not None:
            self.add_train(job.run)
        if job not in self.flights:
            self.flights.append(job)

    def add_curve(self, job: TrainJob) -> None:
        self.add_train(job)
        if job not in self.curves:
            self.curves.append(job)

    def todo(self, root: Path) -> list[TrainJob | SearchJob | EvalJob | FlightJob]:
        """The unfinished jobs that something needs: every unfinished cell and flight, every unfinished search such
        a cell flies, every unfinished run whose curve is reported or that such a job (a cell, a flight, a search,
        a student) needs. A run whose every cell has records (e.g. imported, :mod:`asgard.experiments.records`) is
        not retrained, a search whose every cell has records is not rerun."""
        cells = [j for j in [*self.evals, *self.flights] if not j.done(root)]
        wanted = {j.search for j in cells if isinstance(j, EvalJob) and j.search is not None}
        searches = [j for j in self.searches if j in wanted and not j.done(root)]
        needed: set[TrainJob] = set()
        stack = [*(j.run for j in [*cells, *searches] if j.run is not None), *self.curves]
        while stack:
            job = stack.pop()
            if job in needed or job.done(root):
                continue
            needed.add(job)
            if job.teacher is not None:
                stack.append(job.teacher)
        return [*[j for j in self.train if j in needed], *searches, *cells]

    def curve_runs(self, method: str, scenario: str) -> list[TrainJob]:
        """The runs of one method (:attr:`TrainJob.name`) and scenario whose training curves are reported (one per
        seed)."""
        return [j for j in self.curves if j.name == method and j.scenario == scenario]


def _methods(scale: Scale, scenario: str, seed: int) -> dict[str, TrainJob]:
    ts = scale.budgets(scenario)[0]
    at = TrainJob("asgard-teacher", scenario, seed, ts)
    rt = TrainJob("armor-teacher", scenario, seed, ts)
    return {
        "baseline-rl": TrainJob("baseline-rl", scenario, seed, ts),
        "asgard-teacher": at,
        "armor-teacher": rt,
        "asgard-student": scale.student_job(at),
        "armor-student": scale.student_job(rt),
    }


def baseline_job(name: str, scale: Scale, seed: int) -> TrainJob:
    """The training job of one of the :data:`BASELINES` at ``scale``'s budget under attack (its own scenario)."""
    if name not in BASELINES:
        raise ConfigError(f"baseline={name!r} is unknown; allowed: {list(BASELINES)}")
    scenario = BASELINES[name]
    if name == "baseline-rl-privcritic":
        return TrainJob("baseline-rl", scenario, seed, scale.attack_timesteps, privileged_critic=True)
    return TrainJob(name, scenario, seed, scale.attack_timesteps)


def _monitor_ablation(plan: Plan, scale: Scale, seed: int) -> None:
    """Per monitor form: the ASGARD teacher and student trained on attack-mix (cells: none and Table 2's attacks)
    and on pitch-only and gain-only (cells: their unseen attacks); the default form's are the paper experiments'
    own runs and cells."""
    from asgard.methods.teacher import MONITOR_FORMS

    n, s0 = scale.episodes, scale.eval_seed
    for form in MONITOR_FORMS:
        monitor = None if form == "gated" else form
        for scenario, attacks in (("attack-mix", ("none", *ATTACKS)), *ZERO_SHOT.values()):
            teacher = TrainJob("asgard-teacher", scenario, seed, scale.budgets(scenario)[0], monitor=monitor)
            student = scale.student_job(teacher)
            for attack in attacks:
                plan.add_eval(EvalJob(student, attack, n, s0, trace=scenario == "attack-mix" and attack == "thrust"))


def _xy_ablation(plan: Plan, scale: Scale, seed: int) -> None:
    """Baseline-RL and the ASGARD and ARMOR teachers (and their students) trained on attack-mix with
    ``observe_xy=True`` (the absolute x, y shown, the default before it changed), each under none and Table 2's
    attacks on Table 2's missions, the same cells as Table 2's (thrust traced), so the runs and records made while
    x, y were shown by default fill them; the default's rows are Table 2's own cells."""
    n, s0 = scale.episodes, scale.eval_seed
    ts = scale.budgets("attack-mix")[0]
    runs = [TrainJob("baseline-rl", "attack-mix", seed, ts, observe_xy=True)]
    for method in ("asgard", "armor"):
        teacher = TrainJob(f"{method}-teacher", "attack-mix", seed, ts, observe_xy=True)
        runs += [teacher, scale.student_job(teacher)]
    for attack in ("none", *ATTACKS):
        for run in runs:
            plan.add_eval(EvalJob(run, attack, n, s0, trace=attack == "thrust"))


def _robustness(plan: Plan, scale: Scale, seed: int, mix: dict[str, TrainJob],
                baselines: tuple[TrainJob, ...] = ()) -> None:
    """The robustness experiment of one training seed (beyond the paper; docs/robustness.md), every cell on Table
    2's missions (``scale.eval_seed``) through Table 2's evaluator:

    * the zoo: the deployed methods (:data:`ROBUSTNESS_METHODS`), the ASGARD student with each reference
      defence (:data:`REFERENCE_DEFENCES`), Baseline-RL with the clip rule (:data:`RULE_REFERENCES`) and the
      ``baselines`` runs (the robust-RL baselines, where the plan has
      the ``baselines`` experiment too) under every ``scale.zoo_attacks``;
    * the adaptive attacker: a search (:class:`SearchJob`) of every ``scale.search_rows`` row against each
      deployed method, its attack flown against every method and reference and every ``baselines`` run
      (cross-application; the baselines are not searched against themselves), beside the row's Table 1 draws;
    * the threat models (:func:`_threat_models`);
    * detection: a detection cell (:attr:`EvalJob.detect`) of each student under no attack and Table 2's.
    """
    n, s0 = scale.episodes, scale.eval_seed
    asgard = mix["asgard-student"]
    flown = [*((mix[m], "own") for m in ROBUSTNESS_METHODS), *((asgard, d) for d in REFERENCE_DEFENCES),
             *((mix[m], d) for m, d in RULE_REFERENCES)]
    for attack in scale.zoo_attacks:
        for run, defence in [*flown, *((b, "own") for b in baselines)]:
            plan.add_eval(EvalJob(run, attack, n, s0, defence=defence))
    for row in scale.search_rows:
        searches = [SearchJob(mix[m], row, scale.search_budget, scale.search_missions, scale.search_seed,
                              scale.search_population, s0) for m in ROBUSTNESS_METHODS]
        for run, defence in flown:
            plan.add_eval(_table2_cell(scale, run, row, defence))
            for search in searches:
                plan.add_eval(EvalJob.searched(run, search, n, defence=defence))
        for run in baselines:  # the row's Table 1 draws: the baselines experiment's own cell
            plan.add_eval(EvalJob(run, row, n, s0))
            for search in searches:
                plan.add_eval(EvalJob.searched(run, search, n))
    _threat_models(plan, scale, mix)
    for attack in ("none", *ATTACKS):
        for m in ("armor-student", "asgard-student"):
            plan.add_eval(EvalJob(mix[m], attack, n, s0, detect=True))


def _table2_cell(scale: Scale, run: TrainJob, attack: str, defence: str = "own") -> EvalJob:
    """The cell Table 2 flies (its thrust cells of the own defence also trace Fig. 5), so that it is one cell."""
    return EvalJob(run, attack, scale.episodes, scale.eval_seed, trace=attack == "thrust" and defence == "own",
                   defence=defence)


def _threat_models(plan: Plan, scale: Scale, mix: dict[str, TrainJob]) -> None:
    """The threat models of one training seed (the robustness experiment's part, and the ``threat-models``
    experiment), on Table 2's missions: an ASGARD student distilled under each ``scale.threat_models`` from the
    attack-mix teacher, under no attack and Table 2's attacks, beside the paper's student and its recompute rule
    (Table 2's cells); a blind one also with the disturbance observer on the received command, the classical
    reference under ``blind-monitor``, and with the ``clip`` rule (the policy's box), the trivial one, and its own
    blind monitor followed by that clip (``own+clip``); the paper's student under each ``paper+echo`` model it was
    not trained for. On the first ``scale.robustness_seeds`` seeds the adaptive attacker also searches every
    ``scale.search_rows`` row against each threat-model student (under its own threat model, echo included), and
    its attack is flown against that student with each of its defences: under these models, unlike ``paper``, a
    monitor can be beaten, so the worst case there is the question a security reader asks. For each model of
    ``scale.hardened_threat_models`` a second student, distilled on :data:`HARDENED_SCENARIO` (adversarial training
    on the search space), flies Table 2's attacks on every seed and, on the searched seeds, the attacks found
    against the first student and its own searches."""
    from asgard.threat import ThreatModel

    n, s0 = scale.episodes, scale.eval_seed
    asgard = mix["asgard-student"]
    students = {label: scale.student_job(mix["asgard-teacher"], scale.threat_student_lr_schedule, threat=label)
                for label in scale.threat_models}
    for attack in ("none", *ATTACKS):
        for defence in ("own", "recompute"):
            plan.add_eval(_table2_cell(scale, asgard, attack, defence))
        for label, student in students.items():
            for defence in threat_defences(label):
                plan.add_eval(EvalJob(student, attack, n, s0, defence=defence))
            if not ThreatModel.from_label(label).blind:
                plan.add_eval(EvalJob(asgard, attack, n, s0, threat=label))
    hardened = {label: scale.student_job(mix["asgard-teacher"], scale.threat_student_lr_schedule, threat=label,
                                         distill_scenario=HARDENED_SCENARIO) for label in scale.hardened_threat_models}
    for job in hardened.values():
        for attack in ("none", *ATTACKS):
            plan.add_eval(EvalJob(job, attack, n, s0))
    if asgard.seed >= scale.robustness_covered:
        return
    for label, student in students.items():
        for row in scale.search_rows:
            search = SearchJob(student, row, scale.search_budget, scale.search_missions, scale.search_seed,
                               scale.search_population, s0)
            for defence in threat_defences(label):
                plan.add_eval(EvalJob.searched(student, search, n, defence=defence))
            if label in hardened:  # the attack found against the attack-mix student, and its own search
                plan.add_eval(EvalJob.searched(hardened[label], search, n))
                plan.add_eval(EvalJob.searched(hardened[label], replace(search, run=hardened[label]), n))


HARDENED_SCENARIO = "attack-search"
"""The distillation scenario of the adversarially trained threat-model students (``Scale.hardened_threat_models``)."""


def threat_defences(label: str) -> tuple[str, ...]:
    """The defences a threat-model student flies with: its own; a blind one also the classical reference and the
    trivial rule, both on the received command only, and its blind monitor with its output cut to the box (the
    prior it did not learn on gain)."""
    from asgard.threat import ThreatModel

    return ("own", "observer-received", "clip", "own+clip") if ThreatModel.from_label(label).blind else ("own",)


def build_plan(scale: Scale, experiments: tuple[str, ...] | list[str] = EXPERIMENTS) -> Plan:
    """The jobs of ``experiments`` at ``scale`` (Table 2's cells also give Fig. 5's attitude traces)."""
    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown or not experiments:
        raise ConfigError(f"experiments={list(experiments)!r}: unknown {unknown}; allowed: {list(EXPERIMENTS)}")
    plan = Plan(scale, tuple(experiments))
    n, s0 = scale.episodes, scale.eval_seed
    for seed in range(scale.seeds):
        mix = _methods(scale, "attack-mix", seed)
        if "table2" in experiments or "fig5" in experiments:
            attacks = ("none", *ATTACKS) if "table2" in experiments else ("thrust",)
            for attack in attacks:
                for m in ("baseline-rl", "armor-teacher", "asgard-teacher", "armor-student", "asgard-student"):
                    plan.add_eval(EvalJob(mix[m], attack, n, s0, trace=attack == "thrust"))
                if "table2" in experiments:  # the trivial rules: beside the learned monitor (asgard.defences.recompute)
                    plan.add_eval(EvalJob(mix["asgard-student"], attack, n, s0, defence="recompute"))
                    # and the policy's box on the plain policy (asgard.defences.clip)
                    plan.add_eval(EvalJob(mix["baseline-rl"], attack, n, s0, defence="clip"))
        if "fig3b" in experiments:
            for m in ("asgard-teacher", "armor-teacher", "asgard-student", "armor-student"):
                plan.add_curve(mix[m])
        for name, (scenario, attacks) in ZERO_SHOT.items():
            if name in experiments:
                runs = _methods(scale, scenario, seed)
                for attack in attacks:
                    for m in ("armor-student", "asgard-student"):
                        plan.add_eval(EvalJob(runs[m], attack, n, s0))
        if "stealthy" in experiments:
            for attack in STEALTHY:
                for m in ("armor-student", "asgard-student"):
                    plan.add_eval(EvalJob(mix[m], attack, n, s0))
        if "fig3a" in experiments:
            nom = _methods(scale, "nominal", seed)
            for m in ("baseline-rl", "asgard-teacher", "asgard-student"):
                plan.add_eval(EvalJob(nom[m], "none", n, s0))
                plan.add_curve(nom[m])
        baselines = tuple(baseline_job(name, scale, seed) for name in BASELINES) if "baselines" in experiments else ()
        for job in baselines:  # the budget under attack for each: the adversary is their attack
            for attack in ("none", *ATTACKS, *STEALTHY):
                plan.add_eval(EvalJob(job, attack, n, s0))
            plan.add_curve(job)
        if "robustness" in experiments and seed < scale.robustness_covered:
            _robustness(plan, scale, seed, mix, baselines)
        if "threat-models" in experiments:
            _threat_models(plan, scale, mix)
        if "monitor-ablation" in experiments:
            _monitor_ablation(plan, scale, seed)
        if "xy-ablation" in experiments:
            _xy_ablation(plan, scale, seed)
        if "fig4" in experiments and seed == 0:
            for m in ("baseline-rl", "armor-student", "asgard-student"):
                for k in range(scale.flights):
                    plan.add_flight(FlightJob(mix[m], FIG4_MISSION, "all", seed=k))
    if "table2" in experiments:
        for attack in ("none", *ATTACKS):
            plan.add_eval(EvalJob(None, attack, n, s0, trace=attack == "thrust"))
    return plan
