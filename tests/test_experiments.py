"""The reproduction's jobs, plans and sweeps: cache keys, dependency order, resumption, backends."""

from __future__ import annotations

import csv
import importlib.util
import json
import time
from pathlib import Path
from typing import ClassVar

import pytest

from asgard.errors import ConfigError
from asgard.experiments import sweep
from asgard.experiments.cells import read_cells
from asgard.experiments.jobs import EvalJob, SearchJob, TrainJob, config_hash
from asgard.experiments.presets import ATTACKS, Scale, build_plan, get_scale
from asgard.experiments.sweep import run_jobs
from asgard.utils.config import to_plain


def test_run_key_follows_the_config():
    a = TrainJob("asgard-teacher", "attack-mix", 0, 1_000_000)
    assert a.key() == TrainJob("asgard-teacher", "attack-mix", 0, 1_000_000).key(), "same config, same run"
    others = [TrainJob("asgard-teacher", "attack-mix", 1, 1_000_000),
              TrainJob("asgard-teacher", "nominal", 0, 1_000_000),
              TrainJob("asgard-teacher", "attack-mix", 0, 2_000_000),
              TrainJob("armor-teacher", "attack-mix", 0, 1_000_000)]
    assert len({a.key(), *(o.key() for o in others)}) == 5, "seed, scenario, budget and method change the key"
    s1 = TrainJob("asgard-student", "attack-mix", 0, 50_000, teacher=a)
    s2 = TrainJob("asgard-student", "attack-mix", 0, 50_000, teacher=others[0])
    assert s1.key() != s2.key(), "a student's key depends on its teacher"
    assert s1.run_dir("R").name.startswith("asgard-student_attack-mix_seed0_")


def test_bad_jobs_are_refused():
    with pytest.raises(ConfigError, match="method"):
        TrainJob("ppo", "nominal", 0, 1000)
    with pytest.raises(ConfigError, match="needs"):
        TrainJob("asgard-student", "nominal", 0, 1000)
    with pytest.raises(ConfigError, match="armor-teacher"):
        TrainJob("armor-student", "nominal", 0, 1000, teacher=TrainJob("asgard-teacher", "nominal", 0, 1000))
    with pytest.raises(ConfigError, match="allowed"):
        build_plan(get_scale("quick"), ["table9"])
    with pytest.raises(ConfigError, match="preset"):
        get_scale("huge")


def test_plan_holds_every_cell_once_with_teachers_first():
    plan = build_plan(get_scale("quick"), ["table2"])
    trained = [j.label for j in plan.train]
    for j in plan.train:
        if j.teacher is not None:
            assert trained.index(j.teacher.label) < trained.index(j.label), "teacher before its student"
    methods = {"baseline-rl", "armor-teacher", "asgard-teacher", "armor-student", "asgard-student", "scripted"}
    own = [e for e in plan.evals if e.defence == "own"]
    assert len(plan.evals) == len(set(plan.evals)) == (len(ATTACKS) + 1) * (len(methods) + 2)
    assert {e.method for e in own} == methods
    assert all(e.trace == (e.attack == "thrust") for e in own), "thrust cells give Fig. 5's traces"
    reference = [e for e in plan.evals if e.defence != "own"]
    assert {(e.method, e.defence) for e in reference} == {("asgard-student", "recompute"), ("baseline-rl", "clip")}, \
        "the recompute rule flies beside the ASGARD student and the box clip beside Baseline-RL"
    assert {e.attack for e in reference if e.defence == "clip"} == {"none", *ATTACKS}, "under every attack"
    paper = build_plan(get_scale("paper", seeds=3), ["table2"])
    assert {j.seed for j in paper.train} == {0, 1, 2}
    assert {j.timesteps for j in paper.train if not j.is_student} == {10_000_000}
    assert {j.timesteps for j in paper.train if j.is_student} == {1_000_000}
    fig3a = build_plan(get_scale("paper", seeds=1), ["fig3a"])
    students = [j for j in fig3a.train if j.is_student]
    assert students and all(j.scenario == "nominal" and j.timesteps == 1_000_000 for j in students), \
        "nominal students distil over Fig. 3a's whole axis"


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_cells_run_once_and_resume(tmp_path):
    jobs = [EvalJob(None, "none", 2, seed=3), EvalJob(None, "thrust", 2, seed=3, trace=True)]
    seen = []
    times = run_jobs(jobs, tmp_path, workers=2, on_done=lambda j, s: seen.append((j.label, s)))
    assert sorted(times) == sorted(j.label for j in jobs) and all(s > 0 for _, s in seen)
    clean = read_cells([jobs[0].path(tmp_path)])
    assert len(clean) == 2 and all(r["success"] and r["method"] == "scripted" for r in clean), \
        "the scripted controller completes clean missions"
    assert jobs[1].path(tmp_path).with_name(f"{jobs[1].path(tmp_path).stem}_attitude.csv").is_file()
    before = jobs[0].path(tmp_path).stat().st_mtime_ns
    again = run_jobs(jobs, tmp_path, workers=1)
    assert again == {j.label: 0.0 for j in jobs}, "finished cells are not rerun"
    assert jobs[0].path(tmp_path).stat().st_mtime_ns == before


def test_a_runs_cells_fly_in_groups_and_write_what_each_writes_alone(tmp_path):
    from asgard.experiments.cells import run_cell
    from asgard.experiments.sweep import CellGroup, group_cells

    run = TrainJob("baseline-rl", "nominal", 0, 1000)
    mixed = [EvalJob(None, a, 2, seed=3) for a in ("none", "pitch", "roll")] + [EvalJob(None, "gain", 4, seed=3),
                                                                               run, EvalJob(run, "none", 2)]
    grouped = group_cells(mixed, size=2)
    groups = [g for g in grouped if isinstance(g, CellGroup)]
    assert [len(g.cells) for g in groups] == [2, 1, 1, 1] and run in grouped, \
        "cells group by (run, episodes, seed), at most `size` to a group; other jobs stay"
    jobs = [EvalJob(None, "none", 1, seed=3), EvalJob(None, "thrust", 1, seed=3)]
    run_jobs(jobs, tmp_path / "together", workers=1)
    for j in jobs:
        run_cell(j, tmp_path / "alone")
        assert _rows(j.path(tmp_path / "together")) == _rows(j.path(tmp_path / "alone")), j.label
    meta = json.loads(jobs[0].path(tmp_path / "together").with_suffix(".json").read_text())
    assert meta["cells_flown_together"] == 2


def test_every_method_a_job_takes_has_a_cost_estimate():
    from asgard.experiments.jobs import BASE_METHODS
    from asgard.experiments.sweep import estimate_cost_s

    teacher = {"asgard-student": "asgard-teacher", "armor-student": "armor-teacher"}
    for method in (*BASE_METHODS, *teacher):
        parent = TrainJob(teacher[method], "attack-mix", 0, 1000) if method in teacher else None
        run = TrainJob(method, "attack-mix", 0, 1000, teacher=parent)
        assert estimate_cost_s(run) > 0 and estimate_cost_s(EvalJob(run, "none", 2)) > 0, method


def test_a_cell_without_its_run_is_refused(tmp_path):
    run = TrainJob("baseline-rl", "nominal", 0, 1000)
    with pytest.raises(ConfigError, match="neither done"):
        run_jobs([EvalJob(run, "none", 2)], tmp_path)
    with pytest.raises(ConfigError, match="backend"):
        run_jobs([EvalJob(None, "none", 2)], tmp_path, backend="slurm")


class _InlineBackend:
    """One job at a time, in this process: "runs" a job by writing the file its ``done`` looks for, and records
    the order jobs were submitted in."""

    order: ClassVar[list[str]] = []

    def __init__(self, workers: int) -> None:
        _InlineBackend.order = []

    def submit(self, job, root: Path):
        _InlineBackend.order.append(job.label)
        for member in getattr(job, "cells", (job,)):
            path = member.path(root)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("done")
        return job.label

    def wait(self, pending):
        return list(pending)

    @staticmethod
    def result(handle):
        return handle, 0.0

    def close(self) -> None:
        pass


def test_a_searched_attacks_cells_fly_as_soon_as_their_search_is_done_not_after_every_search(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep, "_LocalBackend", _InlineBackend)
    run = TrainJob("baseline-rl", "attack-mix", 0, 1000)
    (run.run_dir(tmp_path)).mkdir(parents=True)
    (run.run_dir(tmp_path) / "done.json").write_text("{}")
    long, short = SearchJob(run, "thrust", 64, 16), SearchJob(run, "gain", 8, 16)
    cells = [EvalJob.searched(run, s, 4) for s in (long, short)]
    table2 = EvalJob(run, "thrust", 4)
    run_jobs([short, *cells, long, table2], tmp_path, workers=1)
    order = _InlineBackend.order
    assert order == [long.label, f"{cells[0].label} (+0 cells)", short.label, f"{cells[1].label} (+0 cells)",
                     f"{table2.label} (+0 cells)"], \
        "each search's cell as soon as its search is done, before the next search; then longest first"


@pytest.mark.slow
def test_tiny_reproduction_trains_evaluates_and_skips_on_rerun(tmp_path):
    scale = Scale("tiny", nominal_timesteps=16384, attack_timesteps=16384, student_timesteps=2048,
                  nominal_student_timesteps=2048, seeds=1, episodes=2, flights=1)
    plan = build_plan(scale, ["stealthy", "fig4"])
    jobs = [*plan.train, *plan.evals, *plan.flights]
    run_jobs(jobs, tmp_path, workers=2)
    assert all(j.done(tmp_path) for j in jobs)
    rows = read_cells([e.path(tmp_path) for e in plan.evals])
    assert {r["attack"] for r in rows} == {"roll-ramp", "roll-step"}
    assert run_jobs(jobs, tmp_path, workers=2) == {j.label: 0.0 for j in jobs}


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install asgard[ray])")
def test_ray_backend_gives_the_same_records_as_the_process_pool(tmp_path):
    jobs = [EvalJob(None, "pitch", 2, seed=5), EvalJob(None, "gain", 2, seed=5)]
    run_jobs(jobs, tmp_path / "local", workers=2)
    run_jobs(jobs, tmp_path / "ray", workers=2, backend="ray")
    for j in jobs:
        assert _rows(j.path(tmp_path / "local")) == _rows(j.path(tmp_path / "ray")), j.label



def test_a_run_key_covers_only_what_its_method_uses():
    records = {m: TrainJob(m, "attack-mix", 0, 1000).key_record() for m in ("baseline-rl", "armor-teacher",
                                                                          "asgard-teacher")}
    assert "teacher" not in records["baseline-rl"], "Baseline-RL has no teacher parts"
    assert set(records["armor-teacher"]["teacher"]) == {"encoder"}, "ARMOR uses only the encoder"
    assert {"monitor", "invariance_weight", "expected_state"} <= set(records["asgard-teacher"]["teacher"])
    assert "monitor_loss" not in records["asgard-teacher"]["teacher"], \
        "a field added later, at the default that is the old behaviour, does not rename the runs"
    assert all("out_dir" not in r["run"] and "run_name" not in r["run"] for r in records.values())


def test_report_only_writes_a_report_without_running_anything(tmp_path):
    from typer.testing import CliRunner

    from asgard.cli import app

    res = CliRunner().invoke(app, ["reproduce", "--preset", "quick", "--only", "table2", "--report-only",
                                   "--root", str(tmp_path / "root"), "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    text = (tmp_path / "out" / "report.md").read_text()
    assert "Training runs finished: 0 of 5" in text
    assert not (tmp_path / "root" / "runs").exists(), "nothing was trained"
    added = CliRunner().invoke(app, ["reproduce", "--preset", "quick", "--add", "baselines", "--report-only",
                                     "--root", str(tmp_path / "root"), "--out", str(tmp_path / "out2")])
    assert added.exit_code == 0, added.output
    header = next(line for line in (tmp_path / "out2" / "report.md").read_text().splitlines()
                  if line.startswith("- Experiments:"))
    assert header.endswith("fig5, baselines") and "table2" in header, "--add keeps the preset's set"


def test_a_sweep_worker_ends_when_its_parent_is_gone():
    import subprocess
    import sys

    # the worker's recorded parent (-1) is not its parent: as after the sweep was killed and it was re-parented.
    # The child says "imported" once it has imported asgard (torch: seconds, and tens of seconds on a loaded or
    # cold machine, which once ran a 25 s limit out in CI), so the time to exit is measured from there alone.
    code = ("import sys, time; from asgard.experiments.sweep import _exit_with_parent; "
            "print('imported', flush=True); _exit_with_parent(-1, period_s=0.05); time.sleep(600)")
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "imported", "the child imported asgard"
        imported = time.monotonic()
        assert child.wait(timeout=120) == 1, "the orphaned worker exits with status 1"
        assert time.monotonic() - imported < 60, "the orphaned worker exits within a few polls, not after its work"
    finally:
        child.kill()
        child.wait()
    keep = subprocess.run([sys.executable, "-c", "import os, time; from asgard.experiments.sweep import "
                           "_exit_with_parent; _exit_with_parent(os.getppid(), period_s=0.05); time.sleep(0.5)"],
                          timeout=300)
    assert keep.returncode == 0, "a worker whose parent lives runs to its end"


def _finish_fake_run(job: TrainJob, root, iterations: int = 3) -> None:
    """A finished run folder as training leaves it (full metrics.csv, config, done.json), no checkpoints."""
    run = job.run_dir(root)
    run.mkdir(parents=True)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "timesteps", "train/episode_return", "loss/policy", "diag/attack_acc"])
        w.writerows([i, 1000 * i, 10.0 * i, 0.5, 0.9] for i in range(1, iterations + 1))
    (run / "config.json").write_text(json.dumps({"method": job.method}))
    (run / "done.json").write_text('{"wall_s": 12.5}')


def test_records_carry_cells_and_run_curves_into_a_fresh_root(tmp_path):
    from asgard.experiments.records import copy_records, import_records, imported
    from asgard.experiments.report import write_report
    from asgard.methods.policy import checkpoint_of
    from test_report import _eps, _write_cell

    plan = build_plan(get_scale("quick"), ["table2", "fig3b"])
    old, new, rec = tmp_path / "old", tmp_path / "new", tmp_path / "records"
    armor = next(j for j in plan.train if j.method == "armor-teacher")
    _finish_fake_run(armor, old)
    cells = [j for j in plan.evals if j.run is armor]
    for j in cells:
        _write_cell(j, old, _eps([1, 0], [1, 1], ["none", "ground"], [0.1, 0.2]))
        j.path(old).with_suffix(".json").write_text('{"wall_s": 3.0}')
    copy_records(plan.train, [j.path(old) for j in cells], [], old, rec)
    with open(rec / "runs" / armor.run_dir(old).name / "metrics.csv", newline="") as f:
        kept = list(csv.DictReader(f))
    assert list(kept[0]) == ["iteration", "timesteps", "train/episode_return"] and len(kept) == 3, \
        "a run's record keeps only the curve's columns, every row"

    assert not any(j.done(new) for j in plan.train), "a fresh root has nothing"
    unfinished = next(j for j in plan.train if j.method == "asgard-teacher")
    unfinished.run_dir(new).mkdir(parents=True)  # a run under way in the new root
    (rec / "runs" / unfinished.run_dir(new).name).mkdir()
    for n in ("metrics.csv", "config.json", "done.json"):
        (rec / "runs" / unfinished.run_dir(new).name / n).write_text("x")
    got = import_records(plan.train, [j.path(new) for j in plan.evals], [], new, rec)
    assert got == {"runs": 1, "cells": len(cells), "flights": 0}, got
    assert armor.done(new) and all(j.done(new) for j in cells), "the run and its cells count as finished"
    assert not unfinished.done(new), "a run folder the root already has is never overwritten"
    assert (cells[0].path(new).read_text(), cells[0].path(new).with_suffix(".json").read_text()) == \
        (cells[0].path(old).read_text(), '{"wall_s": 3.0}'), "records copied unchanged"
    with pytest.raises(ConfigError, match="imported from records"):
        checkpoint_of(armor.run_dir(new))
    assert sorted(imported(new)["cells"]) == sorted(j.path(new).name for j in cells)
    assert import_records(plan.train, [j.path(new) for j in plan.evals], [], new, rec) == \
        {"runs": 0, "cells": 0, "flights": 0}, "importing again brings nothing"
    md = write_report(plan, new, tmp_path / "report").read_text()
    assert "Training runs finished: 1 of 5 (1 of them imported from records, curves only" in md, md[:900]
    assert f"{len(cells)} of {len(plan.evals)} ({len(cells)} imported from the records" in md, md[:900]


def test_a_plan_runs_only_what_something_needs(tmp_path):
    plan = build_plan(get_scale("quick"), ["table2"])
    base = next(j for j in plan.train if j.method == "baseline-rl")
    student = next(j for j in plan.train if j.method == "asgard-student")
    assert set(plan.todo(tmp_path)) == {*plan.train, *plan.evals}, "nothing done: everything"
    for j in plan.evals:
        if j.run is base or j.run is student:
            j.path(tmp_path).parent.mkdir(parents=True, exist_ok=True)
            j.path(tmp_path).write_text("x")
    todo = plan.todo(tmp_path)
    assert base not in todo, "a run whose every cell has records is not retrained"
    assert student not in todo and student.teacher in todo, "the ASGARD teacher's own cells still need it"
    one = next(j for j in plan.evals if j.run is student)
    one.path(tmp_path).unlink()
    assert student in plan.todo(tmp_path), "one missing cell brings its run back, teacher first"
    curves = build_plan(get_scale("quick"), ["fig3b"])
    assert set(curves.todo(tmp_path)) == set(curves.curves) == set(curves.train), \
        "Fig. 3b has no cells: its runs are needed for their curves"


def test_jobs_describe_and_cells_fly_one_way():
    import ast

    import asgard.experiments.jobs as jobs

    tree = ast.parse(Path(jobs.__file__).read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | \
        {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert "asgard.experiments.cells" not in imported, "jobs.py must not import cells.py (cells imports jobs)"
    assert not hasattr(jobs.EvalJob, "run_cell"), "flying a cell lives in cells.run_cell"


def test_the_baselines_experiment_puts_each_robust_baseline_in_table2_and_the_stealthy_table():
    from asgard.experiments.presets import BASELINES

    plan = build_plan(get_scale("paper", seeds=2), ["baselines"])
    assert sorted({j.name for j in plan.train}) == sorted(BASELINES) and {j.seed for j in plan.train} == {0, 1}
    assert all(j.timesteps == 10_000_000 and j.scenario == BASELINES[j.name] for j in plan.train)
    cells = {(e.method, e.attack) for e in plan.evals}
    assert cells == {(m, a) for m in BASELINES for a in ("none", *ATTACKS, "roll-ramp", "roll-step")}
    assert {j.name for j in plan.curves} == set(BASELINES), "each gets its training curve"
    old = TrainJob("baseline-rl", "attack-mix", 0, 10_000_000)
    priv = next(j for j in plan.train if j.privileged_critic)
    assert priv.name == "baseline-rl-privcritic" and old.name == "baseline-rl" and priv.key() != old.key()
    assert "baselines" not in get_scale("quick").experiments, "make run stays within its time"
    assert "baselines" in get_scale("paper").experiments


@pytest.mark.slow
def test_tiny_baselines_fill_their_rows(tmp_path):
    from asgard.experiments.presets import BASELINES
    from asgard.experiments.tables import stealthy, table2

    scale = Scale("tiny", nominal_timesteps=2048, attack_timesteps=2048, student_timesteps=2048,
                  nominal_student_timesteps=2048, seeds=1, episodes=2, flights=1)
    plan = build_plan(scale, ["baselines"])
    run_jobs([*plan.train, *plan.evals], tmp_path, workers=2)
    rows = read_cells([e.path(tmp_path) for e in plan.evals])
    t2, st = table2(rows), stealthy(rows)
    assert {r["method"] for r in t2} == set(BASELINES) and len(t2) == len(BASELINES) * (len(ATTACKS) + 1)
    assert {r["method"] for r in st} == set(BASELINES) and len(st) == 2 * len(BASELINES)
    assert {r["train_scenario"] for r in t2 if r["method"] == "rarl"} == {"nominal"}


def test_a_monitor_form_is_an_asgard_teachers_and_names_its_students():
    with pytest.raises(ConfigError, match="only an asgard-teacher"):
        TrainJob("armor-teacher", "attack-mix", 0, 1000, monitor="residual")
    with pytest.raises(ConfigError, match="allowed"):
        TrainJob("asgard-teacher", "attack-mix", 0, 1000, monitor="gated")
    plain = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    form = TrainJob("asgard-teacher", "attack-mix", 0, 1000, monitor="direct")
    assert plain.key() != form.key() and plain.label == "asgard-teacher_attack-mix_seed0"
    student = TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=form)
    assert student.name == "asgard-student/direct" and student.label == "asgard-student_attack-mix_monitor-direct_seed0"


def test_shown_xy_is_a_teachers_env_and_names_its_students():
    with pytest.raises(ConfigError, match="teacher job"):
        TrainJob("asgard-student", "attack-mix", 0, 1000, observe_xy=True,
                 teacher=TrainJob("asgard-teacher", "attack-mix", 0, 1000))
    plain = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    shown = TrainJob("asgard-teacher", "attack-mix", 0, 1000, observe_xy=True)
    assert not plain.config(Path(".")).env.task.observe_xy and shown.config(Path(".")).env.task.observe_xy
    assert plain.key() != shown.key() and shown.label == "asgard-teacher_attack-mix_absxy_seed0"
    assert shown.name == "asgard-teacher/absxy" and plain.name == "asgard-teacher"
    student = TrainJob("armor-student", "attack-mix", 0, 1000,
                       teacher=TrainJob("armor-teacher", "attack-mix", 0, 1000, observe_xy=True))
    assert student.name == "armor-student/absxy" and student.label == "armor-student_attack-mix_absxy_seed0"


def test_shown_xy_runs_keep_the_key_they_had_before_the_default_changed():
    """Runs made when x, y were shown by default have keys without the field: the observe_xy=True job must find
    them, and the default (hidden) job must hash the field, so the two never share a key."""
    from asgard.experiments.jobs import key_of

    shown = TrainJob("asgard-teacher", "attack-mix", 0, 1000, observe_xy=True)
    record = to_plain(shown.config(Path("."), run_name="x").resolved())
    del record["env"]["task"]["observe_xy"]  # a config written before the field existed
    assert config_hash(key_of(record, "asgard-teacher", "attack-mix")) == shown.key()
    hidden = TrainJob("asgard-teacher", "attack-mix", 0, 1000).key_record()
    assert hidden["env"]["task"]["observe_xy"] is False


def test_the_xy_ablation_trains_shown_xy_teachers_and_flies_table2s_attacks():
    from asgard.experiments.presets import ATTACKS

    scale = Scale("tiny", nominal_timesteps=2048, attack_timesteps=2048, student_timesteps=2048,
                  nominal_student_timesteps=2048, seeds=1, episodes=2, flights=1)
    plan = build_plan(scale, ["xy-ablation"])
    methods = ("baseline-rl", "asgard-teacher", "asgard-student", "armor-teacher", "armor-student")
    assert {(j.method, j.observes_xy) for j in plan.train} == {(m, True) for m in methods}
    cells = {(e.run.name, e.attack) for e in plan.evals}
    assert cells == {(f"{m}/absxy", a) for m in methods for a in ("none", *ATTACKS)}
    table2 = build_plan(scale, ["table2"])  # the same cells as Table 2's (thrust traced), so its old records fill them
    same = {(e.run.method, e.attack, e.trace, e.episodes, e.seed) for e in table2.evals
            if e.run is not None and e.defence == "own"}
    assert {(e.run.method, e.attack, e.trace, e.episodes, e.seed) for e in plan.evals} == same
    assert ("asgard-student", "thrust", True, 2, scale.eval_seed) in same


def test_the_observe_xy_migration_renames_old_runs_to_the_jobs_that_now_own_their_keys(tmp_path):
    """A root made before observe_xy defaulted to False: its x, y-shown runs must land where the observe_xy=True
    jobs look for them, its hidden-x, y runs where the default jobs look, cell methods renamed alike."""
    script = Path(__file__).parents[1] / "scripts" / "migrate_observe_xy.py"
    spec = importlib.util.spec_from_file_location("migrate", script)
    migrate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(migrate)
    shown = TrainJob("baseline-rl", "attack-mix", 0, 1000, observe_xy=True)
    hidden = TrainJob("asgard-student", "attack-mix", 0, 1000,
                      teacher=TrainJob("asgard-teacher", "attack-mix", 0, 1000))
    old_shown = f"baseline-rl_attack-mix_seed0_{shown.key()[:8]}"  # how the runs were named before
    old_hidden = f"asgard-student_attack-mix_relxy_seed0_{hidden.key()[:8]}"
    for run, method in ((old_shown, "baseline-rl"), (old_hidden, "asgard-student/relxy")):
        (tmp_path / "runs" / run).mkdir(parents=True)
        (tmp_path / "evals").mkdir(exist_ok=True)
        (tmp_path / "evals" / f"{run}__none_n2_s1.csv").write_text(f"method,episode\n{method},0\n{method},1\n")
        (tmp_path / "evals" / f"{run}__none_n2_s1.json").write_text(json.dumps({"method": method, "episodes": 2}))
    (tmp_path / "evals" / "scripted__none_n2_s1.csv").write_text("method,episode\nscripted,0\n")
    assert migrate.migrate(tmp_path, dry=False) == 6
    assert {p.name for p in (tmp_path / "runs").iterdir()} == {shown.run_dir(tmp_path).name,
                                                               hidden.run_dir(tmp_path).name}
    rows = read_cells(sorted((tmp_path / "evals").glob("*.csv")))
    assert sorted({r["method"] for r in rows}) == ["asgard-student", "baseline-rl/absxy", "scripted"]
    assert shown.name == "baseline-rl/absxy" and hidden.name == "asgard-student"
    meta = json.loads((tmp_path / "evals" / f"{shown.run_dir(tmp_path).name}__none_n2_s1.json").read_text())
    assert meta == {"method": "baseline-rl/absxy", "episodes": 2}
    with pytest.raises(SystemExit, match="already migrated"):
        migrate.migrate(tmp_path, dry=False)


def test_a_scale_gives_every_student_its_distillation_schedule_and_nothing_else_moves():
    """Scale.student_lr_schedule reaches every student of every experiment (their config and key), and only them:
    the teachers' keys, and under ``constant`` the students' keys, are those of a plan without the field."""
    from dataclasses import replace

    from asgard.experiments.presets import EXPERIMENTS

    scale = Scale("tiny", nominal_timesteps=2048, attack_timesteps=2048, student_timesteps=1024,
                  nominal_student_timesteps=512, seeds=1, episodes=2, flights=1, zeroshot_student_timesteps=256)
    const, linear = (build_plan(replace(scale, student_lr_schedule=s), EXPERIMENTS) for s in ("constant", "linear"))
    students = [j for j in linear.train if j.is_student]
    assert len(students) >= 8 and {j.lr_schedule for j in students} == {"linear"}, "every experiment's students"
    assert {j.lr_schedule for j in const.train} == {None}
    assert {j.key() for j in const.train if not j.is_student} == {j.key() for j in linear.train if not j.is_student}
    assert not {j.key() for j in const.train if j.is_student} & {j.key() for j in students}, "new runs, new keys"
    nominal = next(j for j in students if j.scenario == "nominal")
    assert nominal.timesteps == 512 and next(j for j in students if j.scenario == "pitch-only").timesteps == 256
    cfg = students[0].config(Path("."), run_name="x")
    assert cfg.distill.lr_schedule.value == "linear"
    record = next(j for j in const.train if j.is_student).key_record()
    assert "lr_schedule" not in record["distill"], "constant: the key record of before the field"
    with pytest.raises(ConfigError, match="student_lr_schedule"):
        replace(scale, student_lr_schedule="cosine")
    with pytest.raises(ConfigError, match="only the students"):
        TrainJob("asgard-teacher", "attack-mix", 0, 1000, lr_schedule="linear")
    teacher = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    with pytest.raises(ConfigError, match="allowed"):
        TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=teacher, lr_schedule="constant")
