"""The robustness experiment (issue 16): its plan, its jobs (searches, searched cells, threat-model students,
detection cells) through the sweep, the replay of a searched attack, and the report section from hand-made records.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from asgard.attacks import AttackWindow
from asgard.attacks.files import save_attack
from asgard.errors import ConfigError
from asgard.eval.detector import DetectionTrace, evaluate_cells_detection, evaluate_detection
from asgard.experiments.jobs import EvalJob, SearchJob, TrainJob
from asgard.experiments.presets import (
    ATTACKS,
    BASELINES,
    OPT_IN,
    STEALTHY,
    Plan,
    Scale,
    baseline_job,
    build_plan,
    get_scale,
)
from asgard.experiments.report import write_report
from asgard.experiments.robustness import ZOO_METHODS
from asgard.provenance import PROVENANCE_KEY, RESULTS_VERSION
from test_deploy import random_controller, small_env
from test_report import THIS_CODE, _write_cell

torch.set_num_threads(1)

TOY = Scale("toy", nominal_timesteps=4096, attack_timesteps=4096, student_timesteps=2048,
            nominal_student_timesteps=2048, seeds=2, episodes=4, flights=1, zoo_attacks=("all-flip", "thrust-noise"),
            search_rows=("thrust", "gain"), search_budget=2, search_missions=2,
            threat_models=("blind-monitor", "paper+echo"), robustness_seeds=1)
"""Two training seeds, the robustness experiment on the first only."""


def _runs(plan: Plan, method: str, seed: int = 0) -> list[TrainJob]:
    return [j for j in plan.train if j.method == method and j.seed == seed and j.scenario == "attack-mix"]


# ----------------------------------------------------------------------------- the plan
def test_the_plan_holds_the_searches_their_cross_application_the_threat_students_and_detection():
    plan = build_plan(TOY, ["robustness"])
    paper = {m: next(j for j in _runs(plan, m) if j.threat is None)
             for m in ("baseline-rl", "armor-student", "asgard-student", "asgard-teacher")}
    threat = {j.threat: j for j in plan.train if j.threat is not None}
    assert {(s.run, s.row) for s in plan.searches} == {(run, r) for run in [*(paper[m] for m in (
        "baseline-rl", "armor-student", "asgard-student")), *threat.values()] for r in ("thrust", "gain")}, \
        "each deployed method's and each threat-model student's seed-0 run is searched on each row, nothing else"
    assert all(s.seed != s.eval_seed == TOY.eval_seed and s.missions == 2 and s.budget == 2 for s in plan.searches)
    searched = [e for e in plan.evals if e.search is not None]
    for s in plan.searches:
        if s.run.threat is not None:  # a threat-model student's worst attack: flown against it, each defence
            flown = {(e.run, e.defence) for e in searched if e.search == s}
            blind = s.run.threat == "blind-monitor"
            assert flown == {(s.run, d) for d in (("own", "observer-received", "clip", "own+clip") if blind
                                                  else ("own",))}, f"{s.label}: against the student it was found on"
            continue
        flown = {(e.method, e.defence) for e in searched if e.search == s}
        assert flown == {(m, "own") for m in ("baseline-rl", "armor-student", "asgard-student")} | \
            {("asgard-student", "recompute"), ("asgard-student", "observer"), ("baseline-rl", "clip")}, \
            f"{s.label}: its attack is flown against its own method, every other and the references"
        assert all(e.seed == TOY.eval_seed and e.episodes == TOY.episodes for e in searched if e.search == s)
    assert all(e.run == e.search.run for e in searched if e.defence == "own" and e.method == e.search.method), \
        "the searched-against-itself cell flies the very run searched"
    for row in ("thrust", "gain"):
        draws = {(e.method, e.defence) for e in plan.evals if e.attack == row and e.search is None and not e.detect
                 and e.threat is None and e.run.threat is None}
        assert {("asgard-student", "observer"), ("baseline-rl", "own"), ("baseline-rl", "clip")} <= draws, \
            "the row's Table 1 draws stand beside the searched attacks"
    zoo = {(e.attack, e.method, e.defence) for e in plan.evals if e.attack in TOY.zoo_attacks}
    assert len(zoo) == 2 * len(ZOO_METHODS), "every zoo attack against every deployed method and reference"
    assert set(threat) == {"blind-monitor", "paper+echo"}
    assert all(j.teacher == paper["asgard-teacher"] and j.seed == 0 for j in threat.values()), \
        "the threat-model students distil from the attack-mix teacher of Table 2"
    assert len({j.key() for j in [*threat.values(), paper["asgard-student"]]}) == 3, "each its own run"
    for label, student in threat.items():
        attacks = {e.attack for e in plan.evals if e.run == student and e.defence == "own" and e.search is None}
        assert attacks == {"none", *ATTACKS}, f"{label}: under Table 2's attacks"
    observer = {e.attack for e in plan.evals if e.run == threat["blind-monitor"] and e.defence == "observer-received"
                and e.search is None}
    assert observer == {"none", *ATTACKS}, "the observer on the received command flies beside the blind monitor"
    clip = {e.attack for e in plan.evals
            if e.run == threat["blind-monitor"] and e.defence == "clip" and e.search is None}
    assert clip == {"none", *ATTACKS}, "and the box clip, the rule a learned blind monitor has to beat"
    clipped = {e.attack for e in plan.evals if e.run == threat["blind-monitor"] and e.defence == "own+clip"
               and e.search is None}
    assert clipped == {"none", *ATTACKS}, "and the blind monitor with its output cut to the box"
    echo = {e.attack for e in plan.evals if e.run == paper["asgard-student"] and e.threat == "paper+echo"}
    assert echo == {"none", *ATTACKS}, "the paper's student meets the echo attacker it was not trained for"
    detect = {(e.method, e.attack) for e in plan.evals if e.detect}
    assert detect == {(m, a) for m in ("armor-student", "asgard-student") for a in ("none", *ATTACKS)}
    assert not [j for j in plan.train if j.seed == 1], "robustness_seeds=1: seed 1 is not covered"
    assert len({e.path(Path("r")) for e in plan.evals}) == len(plan.evals), "no two cells share a file"
    both = build_plan(TOY, ["table2", "robustness"]).evals
    flights = {(e.run, e.attack, e.defence, e.threat, e.detect, e.search) for e in both}
    assert len(flights) == len(both), "a cell of Table 2 and of the robustness experiment is one cell, flown once"


def _threat_cells(plan: Plan) -> set[EvalJob]:
    """The threat-model part of a plan: the cells of the threat students (the attacks searched against them
    included), the paper student flown under another model, and the paper student's Table 2 cells of its own
    monitor and of recompute."""
    return {e for e in plan.evals if e.method == "asgard-student" and not e.detect
            and ((e.search is None and e.attack in ("none", *ATTACKS))
                 or (e.search is not None and e.search.run == e.run and e.run.threat is not None))
            and (e.run.threat is not None or e.threat is not None or e.defence in ("own", "recompute"))}


def test_the_threat_models_experiment_is_the_robustness_threat_part_on_every_seed():
    alone = build_plan(TOY, ["threat-models"])
    robust = build_plan(TOY, ["robustness"])
    assert not [e for e in alone.evals if e.detect or e.attack in TOY.zoo_attacks], "no zoo or detection cell"
    assert {(s.run.threat, s.run.seed, s.row) for s in alone.searches} == {
        (t, 0, r) for t in TOY.threat_models for r in TOY.search_rows}, \
        "searches against the threat-model students of the robustness_seeds seeds only"
    assert set(alone.evals) == _threat_cells(alone), "nothing but the threat-model cells"
    by_seed = {s: {e for e in alone.evals if e.run.seed == s} for s in (0, 1)}
    assert by_seed[0] == _threat_cells(robust), "seed 0: exactly the robustness experiment's threat-model cells"
    unsearched = {(e.run.threat, e.attack, e.defence, e.threat) for e in by_seed[0] if e.search is None}
    assert {(e.run.threat, e.attack, e.defence, e.threat) for e in by_seed[1]} == unsearched and \
        not [e for e in by_seed[1] if e.search is not None], \
        "seed 1 (beyond robustness_seeds=1): the same settings, no searched attack"
    assert {j.threat for j in alone.train if j.seed == 1} == {None, "blind-monitor", "paper+echo"}
    both = build_plan(TOY, ["robustness", "threat-models"])
    assert set(both.evals) == set(robust.evals) | set(alone.evals) and len(both.evals) == len(set(both.evals)), \
        "together: the union, each cell once"


def test_the_threat_students_take_their_own_schedule_and_nothing_else_moves():
    plain = build_plan(TOY, ["threat-models"])
    linear = build_plan(replace(TOY, threat_student_lr_schedule="linear"), ["threat-models"])
    same = replace(TOY, threat_student_lr_schedule=TOY.student_lr_schedule)
    assert build_plan(same, ["threat-models"]).train == plain.train, "the scale's own schedule: the same runs"
    moved = [j for j in linear.train if j not in plain.train]
    assert moved and all(j.threat is not None and j.lr_schedule == "linear" for j in moved), \
        "only the threat-model students change, each to the linear rate"
    assert {j for j in linear.train if j.threat is None} == {j for j in plain.train if j.threat is None}, \
        "the paper's student and the teacher keep their runs"
    with pytest.raises(ConfigError, match=r"Scale.threat_student_lr_schedule.*cosine"):
        replace(TOY, threat_student_lr_schedule="cosine")


def test_a_hardened_threat_student_distils_on_the_search_space_meets_both_searches_and_is_searched_again():
    scale = replace(TOY, hardened_threat_models=("blind-monitor",))
    plain, plan = build_plan(TOY, ["threat-models"]), build_plan(scale, ["threat-models"])
    both = [j for j in plan.train if j.distill_scenario is not None]
    assert sorted(j.seed for j in both) == [0, 1] and {j.threat for j in both} == {"blind-monitor"}, \
        "one per seed (Table 2's attacks on every seed), the hardened model only"
    assert {e.attack for e in plan.evals if e.run == both[1]} == {"none", *ATTACKS}, \
        "seed 1 (beyond robustness_seeds=1): Table 2's attacks, no search"
    hardened = next(j for j in both if j.seed == 0)
    student = next(j for j in plan.train if j.threat == "blind-monitor" and j.distill_scenario is None and j.seed == 0)
    assert (hardened.threat, hardened.seed, hardened.scenario, hardened.distill_scenario) == \
        ("blind-monitor", 0, "attack-mix", "attack-search")
    assert (hardened.teacher, hardened.timesteps, hardened.lr_schedule) == \
        (student.teacher, student.timesteps, student.lr_schedule), "the same teacher, budget and schedule"
    assert hardened.label == "asgard-student_attack-mix_blind-monitor_distill-attack-search_seed0"
    assert hardened.key() != student.key() and hardened.key_record()["scenario"] == "attack-search"
    assert hardened.config(Path("r")).scenario == "attack-search" and student.config(Path("r")).scenario is None
    assert set(plain.train) < set(plan.train) and set(plain.evals) < set(plan.evals), "nothing else moves"
    new = {e for e in set(plan.evals) - set(plain.evals) if e.run.seed == 0}
    assert all(e.run == hardened and e.defence == "own" and e.threat is None for e in new)
    assert {e.attack for e in new if e.search is None} == {"none", *ATTACKS}, "Table 2's attacks"
    assert {(e.search.run, e.search.row) for e in new if e.search is not None} == \
        {(run, row) for run in (student, hardened) for row in TOY.search_rows}, \
        "the attacks found against the attack-mix student (transfer) and those found against itself"
    mine = [s for s in plan.searches if s.run == hardened]
    theirs = {s.row: s for s in plan.searches if s.run == student}
    assert sorted(s.row for s in mine) == sorted(TOY.search_rows)
    assert all(replace(s, run=student) == theirs[s.row] for s in mine), "searched exactly as the student was"
    assert mine[0].target == "asgard-student_blind-monitor_distill-attack-search" != theirs[mine[0].row].target
    assert EvalJob(hardened, "none", 4).keys()["train_distill_scenario"] == "attack-search", "its records say so"
    student_columns = EvalJob(student, "none", 4).keys()
    assert "train_distill_scenario" not in student_columns
    assert len({e.path(Path("r")) for e in plan.evals}) == len(plan.evals), "no two cells share a file"
    with pytest.raises(ConfigError, match=r"hardened_threat_models.*allowed"):
        replace(TOY, hardened_threat_models=("blind-monitor+echo",))
    teacher = student.teacher
    with pytest.raises(ConfigError, match="only the students"):
        replace(teacher, distill_scenario="attack-search")
    for bad in ("attack-mix", "sideways"):
        with pytest.raises(ConfigError, match=r"distill_scenario.*allowed"):
            replace(student, distill_scenario=bad)


def test_with_the_baselines_experiment_the_robust_rl_baselines_meet_the_zoo_and_every_searched_attack():
    plan = build_plan(TOY, ["baselines", "robustness"])
    alone = build_plan(TOY, ["robustness"])
    baselines = {baseline_job(name, TOY, 0) for name in BASELINES}
    assert len(baselines) == len(BASELINES) and baselines <= set(plan.train)
    assert {s.run for s in plan.searches} == {s.run for s in alone.searches}, "no search against a baseline"
    for run in baselines:
        cells = [e for e in plan.evals if e.run == run]
        assert {e.attack for e in cells if e.search is None} == {"none", *ATTACKS, *STEALTHY, *TOY.zoo_attacks}, \
            f"{run.label}: Table 2, the stealthy table and every zoo attack, each once"
        paper_searches = {s for s in plan.searches if s.run.threat is None}
        assert {e.search for e in cells if e.search is not None} == paper_searches, \
            f"{run.label}: every attack searched against a paper pipeline (cross-application)"
        assert all(e.defence == "own" and e.threat is None and not e.detect for e in cells)
    assert not [e for e in plan.evals if e.run in baselines and e.run.seed == 1 and e.attack in TOY.zoo_attacks], \
        "robustness_seeds=1: the seed-1 baselines fly Table 2 only"
    assert set(alone.evals) <= set(plan.evals), "the robustness experiment's own cells unchanged"
    assert len({e.path(Path("r")) for e in plan.evals}) == len(plan.evals), "no two cells share a file"


def test_the_zoo_and_adaptive_tables_hold_the_baselines_each_from_its_own_scenario(tmp_path):
    scale = replace(TOY, seeds=1)
    plan = build_plan(scale, ["table2", "baselines", "robustness"])
    root = tmp_path / "root"
    for job in plan.evals:  # the baselines crash once in four under the zoo, nothing else crashes
        crashes = 1 if job.method in BASELINES and job.attack in scale.zoo_attacks else 0
        _write_cell(job, root, [{"crash_kind": "ground" if i < crashes else "none", "success_5m": i >= crashes,
                                 "success": i >= crashes, "attack_label": 0} for i in range(scale.episodes)],
                    THIS_CODE)
        if job.detect:
            _trace(job.attack != "none", alarm=False).save(job.detection_path(root))
    for s in plan.searches:
        _fake_search(s, root, 0.25)
    out = tmp_path / "out"
    write_report(plan, root, out)
    zoo = _read(out / "robustness_zoo.csv")
    got = {(r["attack"], r["method"], r["train_scenario"]): float(r["crash_mean"]) for r in zoo}
    for name, scenario in BASELINES.items():
        for attack in scale.zoo_attacks:
            assert got.pop((attack, name, scenario)) == 0.25, f"{name} under {attack}, trained {scenario}"
    assert set(got.values()) == {0.0} and {m for _, m, _ in got} == set(ZOO_METHODS), "the others as before"
    adaptive = _read(out / "robustness_adaptive.csv")
    for name in BASELINES:
        against = {(r["row"], r["against"]) for r in adaptive if r["method"] == name}
        assert against == {(row, a) for row in scale.search_rows
                           for a in ("table1", "baseline-rl", "armor-student", "asgard-student")}, name
        assert not any(r["own"] == "True" for r in adaptive if r["method"] == name), "not searched against"


def test_robustness_is_opt_in_and_adds_to_the_paper_plan_without_renaming_it():
    for name in ("quick", "paper"):
        assert "robustness" not in get_scale(name).experiments, \
            f"{name}: make run / the paper's reproduction do not run it by default"
    assert "robustness" not in TOY.experiments and "robustness" in OPT_IN
    paper = get_scale("paper")
    assert set(paper.zoo_attacks) > set(get_scale("quick").zoo_attacks) and paper.search_budget >= 500 \
        and paper.search_missions == 100 and {"thrust", "gain"} <= set(paper.search_rows), "the issue's targets"
    scale = get_scale("quick")
    alone = build_plan(scale, scale.experiments)
    both = build_plan(scale, (*scale.experiments, "robustness"))
    assert set(alone.evals) <= set(both.evals), "the paper's cells are all there, under their names"
    assert set(alone.train) <= set(both.train) and set(alone.flights) == set(both.flights)
    assert [j.key() for j in alone.train] == [j.key() for j in both.train if j in set(alone.train)]


def test_jobs_without_the_new_fields_keep_their_names_and_columns():
    teacher = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    student = TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=teacher)
    cell = EvalJob(None, "thrust", 4, 12345, trace=True)
    assert cell.label == "scripted__thrust_n4_s12345_trace", "a cell's file name, as before"
    assert cell.keys() == {"method": "scripted", "train_scenario": "none", "train_seed": -1, "train_timesteps": 0,
                           "attack": "thrust"}, "a cell's record columns, as before"
    assert student.label == "asgard-student_attack-mix_seed0"
    assert "threat" not in student.key_record(), "the paper's threat model stays out of the key"
    blind = replace(student, threat="blind-monitor")
    assert blind.label == "asgard-student_attack-mix_blind-monitor_seed0" and blind.key() != student.key()
    assert blind.key_record()["threat"] == {"name": "blind-monitor", "echo": False}
    assert EvalJob(blind, "none", 4).keys()["train_threat"] == "blind-monitor", "its records name the threat model"
    assert EvalJob(student, "none", 4, detect=True).label.endswith("_detect")


def test_bad_robustness_jobs_are_refused():
    teacher = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    with pytest.raises(ConfigError, match="None"):
        TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=teacher, threat="paper")
    with pytest.raises(ConfigError, match="only the students"):
        TrainJob("asgard-teacher", "attack-mix", 0, 1000, threat="blind-monitor")
    with pytest.raises(ConfigError, match="allowed"):
        TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=teacher, threat="sideways")
    with pytest.raises(ConfigError, match="row"):
        SearchJob(None, "yaw", 2, 2)
    with pytest.raises(ConfigError, match="disjoint"):
        SearchJob(None, "roll", 2, 2, seed=12345)
    search = SearchJob(None, "roll", 2, 2)
    with pytest.raises(ConfigError, match="its search's name"):
        EvalJob(None, "roll", 2, search=search)
    with pytest.raises(ConfigError, match="evaluation seed"):
        EvalJob(None, search.attack, 2, seed=7, search=search)
    with pytest.raises(ConfigError, match="search_seed"):
        replace(TOY, search_seed=TOY.eval_seed)
    with pytest.raises(ConfigError, match="zoo_attacks"):
        replace(TOY, zoo_attacks=("all-wobble",))


def test_a_search_runs_only_while_a_cell_that_flies_it_lacks_records(tmp_path):
    plan = build_plan(TOY, ["robustness"])
    search = plan.searches[0]
    todo = plan.todo(tmp_path)
    assert search in todo and all(todo.index(search) < todo.index(e) for e in plan.evals if e.search == search), \
        "a search before the cells that fly its attack"
    assert todo.index(search.run) < todo.index(search), "the run before the search against it"
    for cell in (e for e in plan.evals if e.search == search):
        _write_cell(cell, tmp_path, [{}], THIS_CODE)
    assert search not in plan.todo(tmp_path), "every cell flying it has records: the search is not rerun"


def test_a_searchs_cost_estimate_grows_with_its_budget_and_missions():
    from asgard.experiments.sweep import estimate_cost_s

    run = TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=TrainJob("asgard-teacher", "attack-mix", 0, 1000))
    base = estimate_cost_s(SearchJob(run, "thrust", 16, 16))
    assert 0 < base < estimate_cost_s(SearchJob(run, "thrust", 32, 16)) < estimate_cost_s(SearchJob(run, "thrust", 32,
                                                                                                   100))
    from asgard.experiments.jobs import BASE_METHODS

    runs = [TrainJob(m, "attack-mix", 0, 1000) for m in BASE_METHODS]
    for job in [*runs, TrainJob("baseline-rl", "attack-mix", 0, 1000, privileged_critic=True)]:
        assert estimate_cost_s(SearchJob(job, "gain", 2, 2)) > 0, job.name


# ----------------------------------------------------------------------------- running the jobs
@pytest.mark.slow
def test_a_search_job_replays_into_a_cell_equal_to_asgard_eval_of_its_file(tmp_path):
    from typer.testing import CliRunner

    from asgard.cli import app
    from asgard.experiments.cells import read_cells
    from asgard.experiments.sweep import run_jobs

    run = TrainJob("baseline-rl", "nominal", 0, 4096)
    search = SearchJob(run, "roll", budget=2, missions=2)
    cell = EvalJob.searched(run, search, 2)
    run_jobs([run, search, cell], tmp_path, workers=2)
    meta = json.loads(search.path(tmp_path).read_text())["meta"]
    assert meta[PROVENANCE_KEY]["results_version"] == RESULTS_VERSION and len(meta["candidates"]) == 2
    assert meta["search"]["eval_seeds"] == [12345] and meta["search"]["seed"] == 2024
    out = tmp_path / "eval"
    res = CliRunner().invoke(app, ["eval", str(run.run_dir(tmp_path)), "--missions", "2", "--seed", "12345",
                                   "--attack", str(search.path(tmp_path)), "--out", str(out)])
    assert res.exit_code == 0, res.output
    with open(out / "records.csv", newline="") as f:
        direct = list(csv.DictReader(f))
    with open(cell.path(tmp_path), newline="") as f:
        flown = [{k: v for k, v in r.items() if k in direct[0]} for r in csv.DictReader(f)]
    assert flown == direct, "the cell flies the searched attack exactly as `asgard eval --attack FILE` does"
    rows = read_cells([cell.path(tmp_path)])
    assert {r["searched_against"] for r in rows} == {"baseline-rl"} and {r["search_row"] for r in rows} == {"roll"}
    assert run_jobs([run, search, cell], tmp_path) == {j.label: 0.0 for j in (run, search, cell)}, "done: skipped"


@pytest.mark.slow
def test_a_tiny_robustness_reproduction_trains_its_threat_students_and_reports(tmp_path):
    from asgard.experiments.sweep import run_jobs
    from asgard.methods.student import load_student_config

    scale = Scale("tiny", nominal_timesteps=16384, attack_timesteps=16384, student_timesteps=2048,
                  nominal_student_timesteps=2048, seeds=1, episodes=2, flights=1, zoo_attacks=("all-flip",),
                  search_rows=(), threat_models=("blind-monitor+echo",))
    plan = build_plan(scale, ["robustness"])
    jobs = [*plan.train, *plan.searches, *plan.evals]
    run_jobs(jobs, tmp_path, workers=2)
    assert all(j.done(tmp_path) for j in jobs)
    student = next(j for j in plan.train if j.threat == "blind-monitor+echo")
    cfg = load_student_config(student.run_dir(tmp_path))
    assert (cfg.threat.name, cfg.threat.echo, cfg.env.threat.echo) == ("blind-monitor", True, True), \
        "the student distilled, and its cells fly, under its threat model"
    assert all(e.detection_path(tmp_path).is_file() for e in plan.evals if e.detect)
    text = write_report(plan, tmp_path, tmp_path / "out").read_text()
    assert "| none | blind-monitor+echo | blind-monitor+echo | its own (blind monitor) |" in text
    assert run_jobs(jobs, tmp_path, workers=2) == {j.label: 0.0 for j in jobs}, "a rerun skips every job"


def _detection_cells_match_alone(envs: list, max_steps: int) -> list[int]:
    """Fly ``envs`` as one detection batch and each alone; assert records and traces are equal; the trace lengths."""
    together = evaluate_cells_detection(random_controller("asgard-student").batched(), envs, episodes=2, seed=3,
                                        max_steps=max_steps)
    lengths = []
    for env, (records, trace) in zip(envs, together, strict=True):
        alone_records, alone = evaluate_detection(random_controller("asgard-student").batched(), env, 2, seed=3,
                                                  max_steps=max_steps)
        np.testing.assert_equal([asdict(r) for r in records], [asdict(r) for r in alone_records])
        for name in ("score", "predicted", "attack_active", "recorded", "attack_label"):
            np.testing.assert_array_equal(getattr(trace, name), getattr(alone, name), err_msg=name)
        assert trace.attack_active.any() == (env.attack_window is not None)
        lengths.append(trace.score.shape[1])
    return lengths


def test_a_detection_cell_flown_in_a_batch_gives_what_it_gives_alone():
    pitch = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.5, duration_s=2.0)
    _detection_cells_match_alone([small_env(None, n=2), small_env(pitch, n=2)], max_steps=120)


@pytest.mark.parametrize("crash_first", [True, False])
def test_detection_cells_that_end_at_different_steps_give_what_they_give_alone(crash_first):
    # one cell's episodes all end long before the other's (the case a reproduction's detection group meets):
    # the recorder still sees the whole batch at every step, and each cell's trace stops where it stops alone
    down = AttackWindow(channels=("thrust",), bias=(0.0, 0.0, -5.0, 0.0), start_s=0.0, duration_s=30.0)
    envs = [small_env(down, n=2), small_env(None, n=2)]
    lengths = _detection_cells_match_alone(envs if crash_first else envs[::-1], max_steps=240)
    assert len(set(lengths)) == 2, f"the cells should end at different steps, got trace lengths {lengths}"


# ----------------------------------------------------------------------------- the report
def _trace(attacked: bool, alarm: bool, n: int = 4, t: int = 60) -> DetectionTrace:
    """``n`` episodes of ``t`` steps at 30 Hz; attacked ones from step 30; the score 0.9 from step 35 if ``alarm``."""
    score = np.full((n, t), 0.1, np.float32)
    if alarm:
        score[:, 35:] = 0.9
    active = np.zeros((n, t), bool)
    if attacked:
        active[:, 30:] = True
    return DetectionTrace(score=score, predicted=np.zeros((n, t), np.int64), attack_active=active,
                          recorded=np.ones((n, t), bool), attack_label=np.full(n, 3 if attacked else 0), hz=30)


def _fake_search(job: SearchJob, root: Path, crash: float) -> None:
    window = AttackWindow.on_channels(job.row, 0.5, 1.0, 10.0)
    best = {"index": 1, "generation": 0, "objective": crash, "crash_rate": crash, "drift_attack_m": 1.0,
            "success_rate_5m": 0.0}
    null = {**best, "index": 0, "objective": 0.0, "crash_rate": 0.0}
    save_attack(job.path(root), window, {"best": best, "null_attack": null, "candidates": [null, best],
                                         "wall_s": 12.0, PROVENANCE_KEY: THIS_CODE})


def _read(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_report_section_has_the_right_rows_from_hand_made_records(tmp_path):
    scale = replace(TOY, seeds=1)
    plan = build_plan(scale, ["table2", "robustness"])
    root = tmp_path / "root"
    for job in plan.evals:  # two of four crash under the attacks searched against ASGARD, none elsewhere
        crashes = 2 if job.search is not None and job.search.method == "asgard-student" else 0
        _write_cell(job, root, [{"crash_kind": "ground" if i < crashes else "none", "success_5m": i >= crashes,
                                 "success": i >= crashes + 1, "attack_label": 0 if job.attack == "none" else 3}
                                for i in range(scale.episodes)], THIS_CODE)
        if job.detect:
            _trace(job.attack != "none", alarm=job.method == "asgard-student").save(job.detection_path(root))
    for s in plan.searches:
        _fake_search(s, root, 0.5 if s.method == "asgard-student" else 0.25)
    out = tmp_path / "out"
    text = write_report(plan, root, out).read_text()
    section = text[text.index("## Robustness beyond the paper"):]
    assert "### The attack zoo" in section and "### The adaptive attacker" in section
    assert "### Threat models" in section and "### Detection" in section
    assert "REDUCED SCALE" in section and "2 candidates" in section and "2 search missions" in section
    assert "Success ≤0.5 m" in section and "≤5 m" in section, "the strict radius beside the loose one"
    adaptive = _read(out / "robustness_adaptive.csv")
    vs_asgard = [r for r in adaptive if r["against"] == "asgard-student"]
    assert {r["method"] for r in vs_asgard} == set(ZOO_METHODS), "ASGARD's worst attack against every method"
    assert all(float(r["crash_mean"]) == 0.5 for r in vs_asgard), "two of four episodes crashed in each"
    assert {(r["method"], r["own"]) for r in vs_asgard if r["own"] == "True"} == {("asgard-student", "True")}
    assert all(float(r["crash_mean"]) == 0.0 for r in adaptive if r["against"] != "asgard-student")
    assert {r["against"] for r in adaptive} == {"table1", "baseline-rl", "armor-student", "asgard-student"}
    threat = _read(out / "robustness_threat.csv")
    settings = {(r["trained_under"], r["flown_under"], r["defence"]) for r in threat}
    assert settings == {("paper", "paper", "own"), ("paper", "paper", "recompute"),
                        ("blind-monitor", "blind-monitor", "own"),
                        ("blind-monitor", "blind-monitor", "observer-received"),
                        ("blind-monitor", "blind-monitor", "clip"),
                        ("blind-monitor", "blind-monitor", "own+clip"),
                        ("paper+echo", "paper+echo", "own"), ("paper", "paper+echo", "own")}
    assert all(int(r["episodes"]) == scale.episodes for r in threat), "one cell each, detection cells left out"
    worst = _read(out / "robustness_threat_adaptive.csv")
    assert {(r["threat"], r["row"], r["against"], r["defence"]) for r in worst} == {
        (t, row, against, d) for t, defences in (("blind-monitor", ("own", "observer-received", "clip", "own+clip")),
                                                 ("paper+echo", ("own",)))
        for row in ("thrust", "gain") for against in ("table1", "own") for d in defences}, \
        "each threat student under each row's Table 1 draws and its own worst attack, with each of its defences"
    assert all(float(r["crash_mean"]) == (0.5 if r["against"] == "own" else 0.0) for r in worst), \
        "the searched cells crash two of four, the Table 1 draws none"
    assert {r["label"] for r in _read(out / "robustness_threat_searches.csv")} == {
        "ASGARD (blind-monitor)", "ASGARD (paper+echo)"}
    assert len(_read(out / "robustness_searches.csv")) == 6, "the paper pipelines' searches, the threat ones apart"
    assert "#### The adaptive attacker under the threat models" in section and "**its worst found**" in section
    detection = {(r["method"], r["attack"]): r for r in _read(out / "robustness_detection.csv")}
    assert set(detection) == {(m, a) for m in ("armor-student", "asgard-student") for a in ATTACKS}
    asgard = detection[("asgard-student", "thrust")]
    assert float(asgard["tpr"]) == 1.0 and float(asgard["fpr_flight"]) == 1.0, \
        "alarms from step 35: every attacked flight is detected, every clean flight a false positive"
    assert abs(float(asgard["delay_mean_s"]) - 5 / 30) < 1e-9, "five steps at 30 Hz after the attack began"
    assert float(detection[("armor-student", "thrust")]["tpr"]) == 0.0
    assert (out / "robustness_roc.png").is_file() and (out / "robustness_zoo.csv").is_file()
    assert len(list((out / "records" / "attacks").glob("*.json"))) == len(plan.searches), "attack files kept"
    assert len(list((out / "records").glob("*_detection.npz"))) == 12, "detection traces kept"
    paper = [r for r in _read(out / "table2.csv") if r["method"] == "asgard-student"]
    assert paper and all(int(r["episodes"]) == scale.episodes for r in paper), \
        "Table 2's ASGARD rows rest on Table 2's cells only, not on the detection or threat-model cells"
    assert "goal for ASGARD" in section and "not met" in section, "ASGARD crashed under its own worst attack"


def test_the_hardened_table_sets_each_student_beside_the_other_and_leaves_the_other_tables_alone(tmp_path):
    scale = replace(TOY, hardened_threat_models=("blind-monitor",))
    plan = build_plan(scale, ["threat-models"])
    root = tmp_path / "root"
    for job in plan.evals:  # the hardened student crashes 1 of 4 under each searched attack, 3 of 4 under its own
        crashes = 0
        if job.run.distill_scenario is not None and job.search is not None:
            crashes = 3 if job.search.run == job.run else 1
        elif job.search is not None:
            crashes = 4 if job.search.run == job.run else 0
        _write_cell(job, root, [{"crash_kind": "ground" if i < crashes else "none", "success_5m": i >= crashes,
                                 "success": i >= crashes, "attack_label": 0} for i in range(TOY.episodes)],
                    THIS_CODE)
    for s in plan.searches:
        _fake_search(s, root, 0.5)
    out = tmp_path / "out"
    section = write_report(plan, root, out).read_text().split("## Robustness beyond the paper")[1]
    assert "#### Adversarial training under the threat models" in section and "**worst found vs itself**" in section
    hardened = _read(out / "robustness_threat_hardened.csv")
    got = {(r["attack"], r["against"], r["student"]): float(r["crash_mean"]) for r in hardened}
    want = {(a, "table1", d): 0.0 for a in ("none", *ATTACKS) for d in ("attack-mix", "attack-search")}
    for row in TOY.search_rows:
        want |= {(row, "attack-mix student", "attack-mix"): 1.0, (row, "attack-mix student", "attack-search"): 0.25,
                 (row, "hardened student", "attack-search"): 0.75}
    assert got == want, "each student under each attack, from its own cells; the other's search not flown by it"
    assert {r["threat"] for r in hardened} == {"blind-monitor"}
    assert all(r["seeds"] == ("2" if r["against"] == "table1" else "1") for r in hardened), \
        "Table 2's attacks on both seeds, the searched attacks on seed 0 (the one searched) only"
    threat = _read(out / "robustness_threat.csv")
    assert all(float(r["crash_mean"]) == 0.0 and int(r["episodes"]) == TOY.episodes * 2 for r in threat
               if r["trained_under"] == "blind-monitor"), "the threat table holds the attack-mix students only"
    worst = _read(out / "robustness_threat_adaptive.csv")
    assert {float(r["crash_mean"]) for r in worst if r["against"] == "own"} == {1.0}, \
        "the threat adaptive table: the attack-mix student under its own searches only"
    labels = {r["label"] for r in _read(out / "robustness_threat_searches.csv")}
    assert "ASGARD (blind-monitor, distilled on attack-search)" in labels and "ASGARD (blind-monitor)" in labels


def test_a_threat_models_report_holds_the_threat_table_at_every_seed_and_no_zoo(tmp_path):
    plan = build_plan(TOY, ["threat-models"])
    root = tmp_path / "root"
    for job in plan.evals:  # the blind student crashes once in four on seed 1, nothing else crashes
        crashes = 1 if job.run.seed == 1 and job.run.threat == "blind-monitor" and job.defence == "own" else 0
        _write_cell(job, root, [{"crash_kind": "ground" if i < crashes else "none", "success_5m": i >= crashes,
                                 "success": i >= crashes, "attack_label": 0} for i in range(TOY.episodes)],
                    THIS_CODE)
    out = tmp_path / "out"
    section = write_report(plan, root, out).read_text().split("## Robustness beyond the paper")[1]
    assert "### Threat models" in section and "threat models only" in section
    assert "### The attack zoo" not in section and "### Detection" not in section
    threat = _read(out / "robustness_threat.csv")
    assert threat and all(int(r["seeds"]) == 2 and int(r["episodes"]) == 2 * TOY.episodes for r in threat), \
        "both training seeds in every row"
    blind = [r for r in threat if (r["trained_under"], r["defence"]) == ("blind-monitor", "own")]
    assert blind and all(abs(float(r["crash_mean"]) - 0.125) < 1e-12 for r in blind), \
        "seed 0 no crash, seed 1 one in four: the mean over the two seeds"
    assert not (out / "robustness_zoo.csv").exists()
    assert "No records yet" not in section, "every threat student has its cells"
    for search in plan.searches:
        _fake_search(search, root, 0.5)
    write_report(plan, root, out)
    worst = _read(out / "robustness_threat_adaptive.csv")
    assert worst and all(int(r["seeds"]) == 1 for r in worst), \
        "the Table 1 draws beside a searched attack rest on the searched seed 0 only, not on both"
    assert {r["against"] for r in worst} == {"table1", "own"}


def test_a_threat_table_without_a_students_cells_names_the_missing_threat_models(tmp_path):
    plan = build_plan(TOY, ["threat-models"])
    root = tmp_path / "root"
    for job in plan.evals:
        if job.run.threat != "blind-monitor":  # the blind student's cells not flown (yet)
            _write_cell(job, root, [{"crash_kind": "none", "success_5m": True, "success": True, "attack_label": 0}],
                        THIS_CODE)
    section = write_report(plan, root, tmp_path / "out").read_text().split("### Threat models")[1]
    note = next(line for line in section.splitlines() if "No records yet" in line)
    assert "`blind-monitor`:" in note and "`paper+echo`" not in note
    threat = _read(tmp_path / "out" / "robustness_threat.csv")
    assert {r["trained_under"] for r in threat} == {"paper", *TOY.threat_models} - {"blind-monitor"}


def test_a_report_without_the_experiment_says_how_to_add_it(tmp_path):
    plan = build_plan(replace(TOY, seeds=1), ["table2"])
    text = write_report(plan, tmp_path / "root", tmp_path / "out").read_text()
    assert "--add robustness" in text[text.index("## Robustness beyond the paper"):]
    assert not (tmp_path / "out" / "robustness_zoo.csv").exists()


def test_cli_adds_the_experiment_to_the_presets_default_set(tmp_path):
    from typer.testing import CliRunner

    from asgard.cli import app

    def report(*args: str) -> str:
        out = tmp_path / str(len(args))
        res = CliRunner().invoke(app, ["reproduce", "--preset", "quick", "--report-only", "--root",
                                       str(tmp_path / "root"), "--out", str(out), *args])
        assert res.exit_code == 0, res.output
        return (out / "report.md").read_text()

    default = report()
    quick = get_scale("quick").experiments
    assert f"- Experiments: {', '.join(quick)}\n" in default and "robustness" not in quick, "make run's set"
    added = report("--add", "robustness")
    assert f"- Experiments: {', '.join((*quick, 'robustness'))}\n" in added
    assert "Not in this plan" in default and "Not in this plan" not in added
    assert "- Experiments: robustness\n" in report("--only", "robustness")
    assert not (tmp_path / "root" / "runs").exists(), "nothing was trained"


def test_reproduce_help_names_every_experiment():
    from typer.testing import CliRunner

    from asgard.cli import app
    from asgard.experiments.presets import EXPERIMENTS

    res = CliRunner().invoke(app, ["reproduce", "--help"], env={"COLUMNS": "400"})
    assert res.exit_code == 0, res.output
    only = " ".join(res.output.split("--only")[1].split("--add")[0].replace("│", " ").split())
    assert [e for e in EXPERIMENTS if f" {e}," not in f" {only}" and f" {e} " not in f" {only}"] == [], only


def test_attack_files_travel_with_the_records_into_a_fresh_root(tmp_path):
    from asgard.experiments.records import copy_records, import_records, imported

    search = SearchJob(None, "roll", 2, 2)
    _fake_search(search, tmp_path / "a", 0.5)
    copies = copy_records([], [], [], tmp_path / "a", tmp_path / "records", [search.path(tmp_path / "a")])
    assert copies == [tmp_path / "records" / "attacks" / search.path(tmp_path).name]
    got = import_records([], [], [], tmp_path / "b", tmp_path / "records", [search.path(tmp_path / "b")])
    assert got["attacks"] == 1 and search.done(tmp_path / "b"), "the search is done in the fresh root"
    assert search.path(tmp_path / "b").read_text() == search.path(tmp_path / "a").read_text()
    assert imported(tmp_path / "b")["attacks"] == [search.path(tmp_path).name]


def test_the_goal_is_never_read_as_met_while_a_search_against_asgard_has_no_cell():
    from asgard.experiments.robustness import _goal

    held = {"method": "asgard-student", "success_5m_mean": 1.0, "crash_mean": 0.0, "seeds": 1, "episodes": 100}
    zoo = [{**held, "attack": "sinusoid-thrust"}]
    own_thrust = {**held, "row": "thrust", "own": True}
    pending = _goal(zoo, [own_thrust], ("thrust", "gain"))
    assert "met under all 2 attacks" in pending and "row(s) gain" in pending and "thrust," not in pending
    assert "Not checked" not in _goal(zoo, [own_thrust, {**own_thrust, "row": "gain"}], ("thrust", "gain"))
    broken = _goal(zoo, [{**own_thrust, "crash_mean": 0.5, "success_5m_mean": 0.5}], ("thrust",))
    assert "**not met** under 1 of 2" in broken and "Not checked" not in broken
