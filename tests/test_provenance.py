"""Run keys that must not move, and the code version every run, cell and report carries."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from asgard.experiments.jobs import TrainJob
from asgard.experiments.presets import build_plan, get_scale
from asgard.provenance import RESULTS_VERSION
from asgard.utils.config import to_plain

REPO = Path(__file__).resolve().parents[1]

# full sha256 keys, computed at commit 8dc60f7 before the key code was rewritten; the committed records are
# named by their first 8 characters. The student keys moved on purpose with the stateful student (results version
# 3: StudentEncoderConfig.history_len removed, DistillConfig.n_steps 64 -> 80): a different model, so new runs; the
# windowed students' records went to results/archive/windowed_student. They moved again with the student's 8 epochs x
# 8 minibatches and 64 envs, and the quick teachers' with the quick preset's converged Table 2 budget (4.1e6 steps);
# the ASGARD teachers' and students' with the gated monitor (TeacherConfig.monitor, 2026-12-16): a different model;
# the quick zero-shot runs' with the quick preset's smaller zero-shot budgets for make run's time (4e5 / 1e5,
# 2026-12-16). All of these were made with the absolute x, y shown, the default until TaskConfig.observe_xy became
# False (2026-12-17): they are pinned as the observe_xy=True jobs, which must keep finding those runs. The quick
# attack-mix keys are those of the 4.1e6-step Table 2 budget they were trained with (TRAINED_WITH); the quick
# preset's budget became 2.46e6 afterwards, which moves its keys on purpose.
PINNED_KEYS: dict[tuple[str, str, str, int], str] = {
    ("paper", "baseline-rl", "attack-mix", 0): "2d546ca34094afcc32e08197bb8f0e27566ab15286180eb9e6c49b7a507862bc",
    ("paper", "baseline-rl", "nominal", 0): "c14721135e76301007796cdb1c4a23352effebcaa397a3c388d7059fe84519c0",
    ("paper", "armor-teacher", "attack-mix", 1): "16c19f01d7988b1413adec774d5a5ab8f5fbd845df151f87822605232b0ade85",
    ("paper", "asgard-teacher", "attack-mix", 2): "84bf690bfbecf6fc432c1d9e6ef027c3fa6743704d19d0b39713a5bc88645944",
    ("paper", "asgard-student", "attack-mix", 0): "b07d272826bbf67c079bda02b1851896ee143abc39a4a38d888c1d19343625e7",
    ("paper", "asgard-student", "nominal", 0): "1fb8123976023d1c43f84a58e3fa1dd174674b7b0bf1b0461489d4120dbc7c24",
    ("paper", "armor-student", "gain-only", 1): "298be4667f685417eb0cca08381189d805f20e3062ea34fdce74868fad0c57e3",
    ("quick", "asgard-teacher", "attack-mix", 0): "d347bc71207af84c9b1b99587d5249b804658c9ab982e911a71f9b38c1bbbf61",
    ("quick", "asgard-student", "pitch-only", 0): "be2447c2939c4519b55c561989ecdafd316bc91c45d2ed284e36a497d9b63d3f",
    ("quick", "asgard-student", "attack-mix", 0): "0e7e043775ed2b088d12b1975411c62968f97ac11b6f63b772a7c10a65cbcfbb",
}


# the default (x, y hidden) jobs: the paper-scale attack-mix seed-0 ASGARD and ARMOR keys are those of the
# xy-ablation runs trained on 2026-12-16 as TrainJob(observe_xy=False) beside the shown default (their run
# directories' 8-character names: asgard-teacher 94e1ed08, asgard-student f3872f56, armor-teacher 0d9c1f34,
# armor-student 03b31ab2)
PINNED_DEFAULT_PREFIXES: dict[tuple[str, str, str, int], str] = {
    ("paper", "asgard-teacher", "attack-mix", 0): "94e1ed08",
    ("paper", "asgard-student", "attack-mix", 0): "f3872f56",
    ("paper", "armor-teacher", "attack-mix", 0): "0d9c1f34",
    ("paper", "armor-student", "attack-mix", 0): "03b31ab2",
}


TRAINED_WITH: dict[str, dict[str, Any]] = {"quick": {"attack_timesteps": 4_096_000, "student_lr_schedule": "constant"}}
"""The budgets (and the students' schedule) the pinned runs of a preset were trained with, where the preset's own
changed since (the quick students' learning rate falls linearly since 2026-12-25, which moves their keys on
purpose)."""


def _job(preset: str, method: str, scenario: str, seed: int, shown: bool = False) -> TrainJob:
    """The preset's job, or with ``shown`` the same job with the absolute x, y shown (a student: its teacher's), at
    the budgets the pinned runs were trained with."""
    plan = build_plan(replace(get_scale(preset), **(TRAINED_WITH.get(preset, {}) if shown else {})))
    job = next(j for j in plan.train if (j.method, j.scenario, j.seed) == (method, scenario, seed))
    if not shown:
        return job
    return replace(job, observe_xy=True) if job.teacher is None else \
        replace(job, teacher=replace(job.teacher, observe_xy=True))


@pytest.mark.parametrize("what", list(PINNED_KEYS), ids=lambda w: "-".join(map(str, w)))
def test_run_keys_of_the_presets_stay_put(what):
    assert _job(*what, shown=True).key() == PINNED_KEYS[what], \
        "a run key moved: every run and record of that job would be orphaned (declare the field in jobs' tables)"


@pytest.mark.parametrize("what", list(PINNED_DEFAULT_PREFIXES), ids=lambda w: "-".join(map(str, w)))
def test_the_default_jobs_find_the_hidden_xy_runs_made_before_the_default_changed(what):
    job = _job(*what)
    assert job.key()[:8] == PINNED_DEFAULT_PREFIXES[what] and not job.observes_xy
    assert job.key() != _job(*what, shown=True).key()


@pytest.mark.parametrize(("folder", "preset", "experiments"), [("paper", "paper", None), ("quick", "quick", None),
                                                              ("threat-models", "paper", ["threat-models"])])
def test_every_committed_record_is_named_by_a_job_of_its_preset(folder, preset, experiments):
    records = REPO / "results" / "reproduce" / folder / "records"
    if not records.is_dir():
        pytest.skip(f"no committed records under {records}")
    plan = build_plan(get_scale(preset), *([experiments] if experiments else []))
    names = {j.path(Path("r")).name for j in [*plan.evals, *plan.flights]}
    have = {p.name for p in records.rglob("*.csv")
            if not p.name.endswith("_attitude.csv") and "runs" not in p.relative_to(records).parts  # runs/: curves
            and _version(p) == RESULTS_VERSION}  # records of another version are refused anyway (versions.py)
    if not have:
        pytest.skip(f"the {preset} records are of another results version (legacy until rebuilt)")
    assert not have - names, f"records no job of the {preset} preset would reuse: {sorted(have - names)[:5]}"


def _version(csv_path: Path) -> int:
    """The results version a committed cell or flight records beside its CSV (legacy where it records none)."""
    import json

    from asgard.provenance import read_provenance

    meta = csv_path.with_suffix(".json")
    data = json.loads(meta.read_text()) if meta.is_file() else {}
    return read_provenance(data if isinstance(data, dict) else {}, str(meta)).results_version


def _raw(job: TrainJob) -> dict:
    cfg = job.config(Path("."), run_name="x")
    if job.teacher is None:
        return to_plain(cfg.resolved())
    return {**to_plain(cfg), "teacher": job.teacher.key(), "scenario": job.scenario}


def test_a_key_leaves_out_exactly_the_declared_fields(monkeypatch):
    from asgard.errors import ConfigError
    from asgard.experiments import jobs

    teacher = TrainJob("asgard-teacher", "attack-mix", 0, 1000)
    armor = TrainJob("armor-teacher", "attack-mix", 0, 1000)
    for job, changes_key in ((teacher, True), (armor, False)):
        raw = _raw(job)
        raw["teacher"]["monitor_loss"] = "l1"  # away from the old behaviour's value
        moved = jobs.config_hash(jobs.key_of(raw, job.method, job.scenario)) != job.key()
        assert moved == changes_key, f"{job.method}: monitor_loss is {'used' if changes_key else 'unused'}"
    student = TrainJob("asgard-student", "nominal", 0, 1000, teacher=TrainJob("asgard-teacher", "nominal", 0, 1000))
    raw = _raw(student)
    raw["distill"]["monitor_synthetic_weight"] = 5.0
    assert jobs.config_hash(jobs.key_of(raw, student.method, "nominal")) == student.key(), \
        "no attacks to synthesise in nominal: the weight is not in the key"
    assert jobs.config_hash(jobs.key_of(raw, student.method, "attack-mix")) != \
        jobs.config_hash(jobs.key_of(_raw(student), student.method, "attack-mix")), "under attacks it is"
    monkeypatch.setattr(jobs, "UNUSED", (*jobs.UNUSED, jobs.Unused("teacher.no_such_field", ("asgard-teacher",), "x")))
    monkeypatch.setattr(jobs, "_TRAIN_KEYS", {})  # keys are memoised per process; this test changes what they hash
    with pytest.raises(ConfigError, match="no_such_field"):
        teacher.key()


def test_the_key_tables_name_real_fields():
    from asgard.experiments import jobs

    raws = {m: _raw(j) for m, j in {
        "baseline-rl": TrainJob("baseline-rl", "nominal", 0, 1000),
        "asgard-teacher": TrainJob("asgard-teacher", "nominal", 0, 1000),
        "armor-student": TrainJob("armor-student", "nominal", 0, 1000,
                                  teacher=TrainJob("armor-teacher", "nominal", 0, 1000))}.items()}
    for path in jobs.ADDED_LATER:
        assert any((p := jobs._parent(r, path))[0] is not None and p[1] in p[0] for r in raws.values()), path


def _plan():
    return build_plan(get_scale("quick"), ["table2"])


def _stamp(version: int, commit: str) -> dict:
    from asgard.provenance import PROVENANCE_KEY

    return {PROVENANCE_KEY: {"results_version": version, "commit": commit, "dirty": False}}


def _root_with_two_versions(root: Path):
    """A root holding a cell made by this code's results version N and a finished run made by N + 1."""
    import json

    from asgard.provenance import RESULTS_VERSION
    from test_report import _eps, _write_cell

    plan = _plan()
    scripted = next(j for j in plan.evals if j.run is None and j.attack == "pitch")
    _write_cell(scripted, root, _eps([1, 0], [1, 1], ["none", "ground"], [0.1, 0.2], 0.5))
    base = next(j for j in plan.train if j.method == "baseline-rl")
    run = base.run_dir(root)
    run.mkdir(parents=True)
    (run / "done.json").write_text(json.dumps({"wall_s": 1.0, **_stamp(RESULTS_VERSION + 1, "b" * 40)}))
    cell = next(j for j in plan.evals if j.run is base and j.attack == "roll")
    _write_cell(cell, root, _eps([1, 1], [1, 1], ["none", "none"], [0.3, 0.4], 0.1))  # this code, from that run
    return plan, base, cell


def test_a_root_mixing_results_versions_is_refused_naming_both(tmp_path):
    from asgard.experiments.reproduce import reproduce
    from asgard.experiments.versions import StaleResultsError
    from asgard.provenance import RESULTS_VERSION

    _, base, _ = _root_with_two_versions(tmp_path / "root")
    with pytest.raises(StaleResultsError) as err:
        reproduce("quick", root=tmp_path / "root", out=tmp_path / "out", experiments=("table2",), report_only=True,
                  echo=lambda *_: None)
    msg = str(err.value)
    assert f"this code makes results version {RESULTS_VERSION} " in msg, msg
    assert f"results version {RESULTS_VERSION + 1} (not in this code's" in msg and "commit(s) bbbbbbb" in msg, msg
    assert f"1 runs ({base.run_dir(tmp_path / 'root').name})" in msg and "--allow-stale" in msg, msg
    assert not (tmp_path / "out").exists(), "refused before any report is written"


def test_allow_stale_reuses_them_and_the_report_marks_them(tmp_path):
    import json

    from asgard.experiments.reproduce import reproduce
    from asgard.provenance import RESULTS_VERSION

    plan, base, cell = _root_with_two_versions(tmp_path / "root")
    said = []
    md = reproduce("quick", root=tmp_path / "root", out=tmp_path / "out", experiments=("table2",), report_only=True,
                   allow_stale=True, echo=said.append).read_text()
    assert any("--allow-stale" in s and base.run_dir(tmp_path / "root").name in s for s in said), said
    assert f"## ⚠ STALE RESULTS: not made by this code's results version {RESULTS_VERSION}" in md, md[:1500]
    assert f"- run `{base.run_dir(tmp_path / 'root').name}`: results version {RESULTS_VERSION + 1}" in md
    assert f"- `{cell.path(tmp_path / 'root').name}`: flies a stale run" in md, "a current cell of a stale run"
    assert f"| roll | Baseline-RL ⚠ STALE: results version {RESULTS_VERSION + 1} |" in md, \
        "the row resting on the stale run is marked"
    assert "| pitch | scripted (reference) |" in md, "the row made wholly by this code is not"
    assert f"results version {RESULTS_VERSION}, commit(s) c0ffeec: 0 runs, 2 cells" in md, "header: both versions"
    assert f"results version {RESULTS_VERSION + 1} (not in" in md.split("## ")[1], "in the header"
    prov = json.loads((tmp_path / "out" / "provenance.json").read_text())
    assert prov["stale"] == sorted([base.run_dir(tmp_path / "root").name, cell.path(tmp_path / "root").name])
    assert prov["report"]["provenance"]["results_version"] == RESULTS_VERSION


def test_legacy_records_are_refused_without_the_flag(tmp_path):
    from typer.testing import CliRunner

    from asgard.cli import app

    records = REPO / "results" / "archive" / "paper_legacy_v0" / "records"  # made before versions were recorded
    if not records.is_dir():
        pytest.skip(f"no committed records under {records}")
    args = ["reproduce", "--preset", "paper", "--only", "table2", "--report-only", "--root", str(tmp_path / "root"),
            "--out", str(tmp_path / "out"), "--records", str(records)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2, res.output
    assert "results version 0 (legacy" in res.output and "--allow-stale" in res.output, res.output
    assert not (tmp_path / "root" / "evals").exists(), "nothing imported"
    res = CliRunner().invoke(app, [*args, "--allow-stale"])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "out" / "report.md").read_text()
    assert "results version 0 (legacy: made before asgard recorded versions, commit unknown)" in md
    assert "⚠ STALE: results version 0" in md and "## ⚠ STALE RESULTS" in md


def test_a_run_and_a_cell_record_the_code_that_made_them(tmp_path, monkeypatch):
    import json

    import asgard.methods
    from asgard.experiments.cells import run_cell
    from asgard.experiments.jobs import STARTED_FILE, EvalJob
    from asgard.provenance import RESULTS_VERSION

    trained = []
    monkeypatch.setattr(asgard.methods, "train", lambda cfg: trained.append(cfg.run.resume))  # no training here
    fresh, resumed = TrainJob("baseline-rl", "nominal", 0, 1000), TrainJob("baseline-rl", "nominal", 1, 1000)
    resumed.run_dir(tmp_path).mkdir(parents=True)  # begun before versions were recorded
    for job in (fresh, resumed):
        job.run(tmp_path)
    assert trained == [False, True]
    done = json.loads((fresh.run_dir(tmp_path) / "done.json").read_text())
    assert done["provenance"]["results_version"] == RESULTS_VERSION == done["finished_under"]["results_version"]
    assert (fresh.run_dir(tmp_path) / STARTED_FILE).is_file()
    done = json.loads((resumed.run_dir(tmp_path) / "done.json").read_text())
    assert (done["provenance"]["results_version"], done["finished_under"]["results_version"]) == \
        (0, RESULTS_VERSION), "a run resumed by this code descends from the legacy one that began it"
    cell = EvalJob(None, "none", 1, seed=3)
    meta = json.loads(run_cell(cell, tmp_path).with_suffix(".json").read_text())
    assert meta["provenance"]["results_version"] == RESULTS_VERSION and "commit" in meta["provenance"]
    import torch

    from asgard.provenance import _cpu_model

    for stamp in (meta["provenance"], json.loads((fresh.run_dir(tmp_path) / "done.json").read_text())["provenance"]):
        assert stamp["machine"] == f"{_cpu_model()}, torch {torch.__version__}", "the CPU and torch that made it"
    assert _cpu_model() and _cpu_model() != "unknown CPU"


def test_the_report_says_which_machines_made_what_it_rests_on(tmp_path):
    import json

    from asgard.experiments.reproduce import reproduce
    from asgard.provenance import RESULTS_VERSION, read_provenance
    from test_report import _eps, _write_cell

    plan = _plan()
    cells = [j for j in plan.evals if j.run is None][:3]
    hosts = ["CPU A, torch 1", "CPU B, torch 1", None]
    for job, host in zip(cells, hosts, strict=True):
        stamp = {"results_version": RESULTS_VERSION, "commit": "c" * 40, "dirty": False}
        _write_cell(job, tmp_path / "root", _eps([1], [1], ["none"], [0.1]), stamp if host is None else
                    {**stamp, "machine": host})
    meta = json.loads(cells[0].path(tmp_path / "root").with_suffix(".json").read_text())
    assert read_provenance(meta, "x").machine == "CPU A, torch 1"
    md = reproduce("quick", root=tmp_path / "root", out=tmp_path / "out", experiments=("table2",), report_only=True,
                   echo=lambda *_: None).read_text()
    line = next(x for x in md.splitlines() if x.startswith("- Machines"))
    assert "CPU A, torch 1: 1 cells; CPU B, torch 1: 1 cells; not recorded" in line and line.endswith(": 1 cells"), \
        line


def test_malformed_provenance_is_an_error_naming_the_field():
    from asgard.errors import ConfigError
    from asgard.provenance import read_provenance

    assert read_provenance({}, "x.json").legacy, "none recorded: legacy"
    with pytest.raises(ConfigError, match="results_version"):
        read_provenance({"provenance": {"results_version": "1", "commit": None, "dirty": None}}, "x.json")
    with pytest.raises(ConfigError, match="dirty"):
        read_provenance({"provenance": {"results_version": 1, "commit": None, "dirty": "no"}}, "x.json")
    with pytest.raises(ConfigError, match="machine"):
        read_provenance({"provenance": {"results_version": 1, "commit": None, "dirty": None, "machine": 3}}, "x.json")
    assert read_provenance({"provenance": {"results_version": 1, "commit": None, "dirty": None}}, "x").machine is None
