"""Run keys that must not move, and the code version every run, cell and report carries."""

from __future__ import annotations

from pathlib import Path

import pytest

from asgard.experiments.jobs import TrainJob
from asgard.experiments.presets import build_plan, get_scale

REPO = Path(__file__).resolve().parents[1]

# full sha256 keys, computed at commit 8dc60f7 before the key code was rewritten; the committed records are
# named by their first 8 characters
PINNED_KEYS: dict[tuple[str, str, str, int], str] = {
    ("paper", "baseline-rl", "attack-mix", 0): "2d546ca34094afcc32e08197bb8f0e27566ab15286180eb9e6c49b7a507862bc",
    ("paper", "baseline-rl", "nominal", 0): "c14721135e76301007796cdb1c4a23352effebcaa397a3c388d7059fe84519c0",
    ("paper", "armor-teacher", "attack-mix", 1): "16c19f01d7988b1413adec774d5a5ab8f5fbd845df151f87822605232b0ade85",
    ("paper", "asgard-teacher", "attack-mix", 2): "effea50893c1bb57920fcefe3a5885eddcec6bd7d20abfa07a14006c1a218e06",
    ("paper", "asgard-student", "attack-mix", 0): "2f4f5a2b1d9274e25289cd204ee76c944cdba6648cdee57e3b8ce3615339ed6a",
    ("paper", "asgard-student", "nominal", 0): "0cb16432b8f39755403972d549923653193057f3a5369506afc9d3713233d699",
    ("paper", "armor-student", "gain-only", 1): "4f032691228c6d0f558a91681472cc03aab7e306850e654ead9c08b1c7178f03",
    ("quick", "asgard-teacher", "attack-mix", 0): "ffb73e2a218626dbf6a37be9a0906f93979f71305c7b93bfd9bf77f646ba5d9f",
    ("quick", "asgard-student", "pitch-only", 0): "b20ff613b95ac1a81e5e30d6951e05503d3583546292aaf1bff8a46d95f04b07",
}


def _job(preset: str, method: str, scenario: str, seed: int) -> TrainJob:
    plan = build_plan(get_scale(preset))
    return next(j for j in plan.train if (j.method, j.scenario, j.seed) == (method, scenario, seed))


@pytest.mark.parametrize("what", list(PINNED_KEYS), ids=lambda w: "-".join(map(str, w)))
def test_run_keys_of_the_presets_stay_put(what):
    assert _job(*what).key() == PINNED_KEYS[what], \
        "a run key moved: every run and record of that job would be orphaned (declare the field in jobs' tables)"


@pytest.mark.parametrize("preset", ["paper", "quick"])
def test_every_committed_record_is_named_by_a_job_of_its_preset(preset):
    records = REPO / "results" / "reproduce" / preset / "records"
    if not records.is_dir():
        pytest.skip(f"no committed records under {records}")
    plan = build_plan(get_scale(preset))
    names = {j.path(Path("r")).name for j in [*plan.evals, *plan.flights]}
    have = {p.name for p in records.rglob("*.csv") if not p.name.endswith("_attitude.csv")}
    assert have and not have - names, f"records no job of the {preset} preset would reuse: {sorted(have - names)[:5]}"


def _raw(job: TrainJob) -> dict:
    cfg = job.config(Path("."), run_name="x")
    if job.teacher is None:
        return cfg.resolved().to_dict()
    return {**cfg.to_dict(), "teacher": job.teacher.key(), "scenario": job.scenario}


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
