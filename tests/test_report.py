"""The reproduction report from hand-written records: tables by hand, the paper beside ours, figures, gaps.

Nothing is trained or flown: cell CSVs (the layout :func:`asgard.experiments.cells.evaluate_group` writes: the
cell keys, then the :class:`~asgard.eval.EpisodeRecord` fields), attitude traces, flights and metrics.csv files
are written by hand under ``tmp_path``. Spreads are the population std over training seeds (ddof=0).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asgard.errors import ConfigError
from asgard.eval import EpisodeRecord
from asgard.experiments.cells import read_cells
from asgard.experiments.figures import FIG4_PNG, FIG5_PNG, fig3, fig4, fig5
from asgard.experiments.jobs import STARTED_FILE, EvalJob
from asgard.experiments.paper_numbers import FIG3, STEALTHY, TABLE2, ZERO_SHOT
from asgard.experiments.presets import ATTACKS, Plan, build_plan, get_scale
from asgard.experiments.presets import ZERO_SHOT as ZERO_SHOT_PLAN
from asgard.experiments.report import write_report
from asgard.experiments.tables import cell_metrics, markdown_table, stealthy, table2, zero_shot
from asgard.provenance import PROVENANCE_KEY, RESULTS_VERSION

NAN = float("nan")
THIS_CODE = {"results_version": RESULTS_VERSION, "commit": "c0ffee" * 6 + "c0ff", "dirty": False}
"""The provenance the fixture's cells carry: this code's results version, a made-up commit."""
_DEFAULTS = {"bool": False, "int": 0, "float": 0.0, "str": "none"}


@pytest.fixture(scope="module")
def plan() -> Plan:
    return build_plan(get_scale("quick", seeds=2, episodes=4),
                      ["table2", "zeroshot-pitch", "stealthy", "fig3a", "fig4", "fig5"])


def _cell(plan: Plan, method: str, attack: str, seed: int = -1) -> EvalJob:
    return next(j for j in plan.evals if j.method == method and j.attack == attack
                and (j.run is None or (j.run.seed == seed and j.run.scenario == "attack-mix")))


def _write_cell(job: EvalJob, root: Path, episodes: list[dict[str, Any]],
                provenance: dict[str, Any] | None = None) -> Path:
    """Records of ``episodes`` (overrides of a default record) at ``job.path(root)`` and the JSON beside them, as
    evaluate_group writes (made by this code's results version, unless ``provenance`` overrides it)."""
    rows = []
    for i, over in enumerate(episodes):
        rec = {f.name: _DEFAULTS[str(f.type)] for f in fields(EpisodeRecord)}
        rec.update(episode=i, seed=job.seed, mission="fixture", drift_attack_m=NAN, restore_ratio=NAN,
                   attack_bias_sum=1.0)
        rec.update(over)
        rec["crash"] = rec["crash_kind"] != "none"
        rows.append({**job.keys(), **rec})
    path = job.path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    path.with_suffix(".json").write_text(json.dumps({**job.keys(), "episodes": len(rows), "wall_s": 1.0,
                                                     PROVENANCE_KEY: {**THIS_CODE, **(provenance or {})}}))
    return path


def _eps(success: list[int], success_5m: list[int], crash: list[str], drift: list[float],
         restore: float = NAN) -> list[dict[str, Any]]:
    return [{"success": bool(s), "success_5m": bool(s5), "crash_kind": c, "drift_attack_m": d, "restore_ratio": restore}
            for s, s5, c, d in zip(success, success_5m, crash, drift, strict=True)]


def _write_fixture(plan: Plan, root: Path) -> None:
    """ASGARD under pitch (2 seeds), Baseline-RL under pitch (1 seed), scripted under none, thrust traces."""
    # ASGARD seed 0: 3/4 success, 4/4 within 5 m, 1/4 crash (over_tilt), drift 0.1 0.2 0.3 NaN -> 0.2, restore 0.2
    _write_cell(_cell(plan, "asgard-student", "pitch", 0), root,
                _eps([1, 1, 1, 0], [1, 1, 1, 1], ["none", "none", "none", "over_tilt"], [0.1, 0.2, 0.3, NAN], 0.2))
    # ASGARD seed 1: 1/4 success, 2/4 within 5 m, 3/4 crash (2 ground, 1 over_tilt), drift 0.5, restore 0.4
    _write_cell(_cell(plan, "asgard-student", "pitch", 1), root,
                _eps([1, 0, 0, 0], [1, 1, 0, 0], ["none", "ground", "ground", "over_tilt"], [0.4, 0.4, 0.6, 0.6],
                     0.4))
    # Baseline-RL seed 0 only: no success, every episode crashes over tilt, drift 1.0
    _write_cell(_cell(plan, "baseline-rl", "pitch", 0), root,
                _eps([0] * 4, [0] * 4, ["over_tilt"] * 4, [1.0] * 4, 1.0))
    _write_cell(_cell(plan, "scripted", "none"), root, _eps([1] * 4, [1] * 4, ["none"] * 4, [NAN] * 4))
    # thrust cells with attitude traces (Fig. 5): Baseline-RL seeds 0 and 1
    traces = {0: [(0, 0, 2.0, -1.0), (0, 1, 6.0, -2.0), (1, 0, 4.0, -3.0), (1, 1, 8.0, -4.0)],
              1: [(0, 0, 6.0, -5.0), (0, 1, 10.0, -6.0)]}
    for seed, rows in traces.items():
        job = _cell(plan, "baseline-rl", "thrust", seed)
        assert job.trace, "thrust cells of Table 2 carry the attitude trace"
        path = _write_cell(job, root, _eps([0] * 4, [0] * 4, ["none"] * 4, [0.5] * 4))
        with open(path.with_name(f"{path.stem}_attitude.csv"), "w", newline="") as f:
            w = csv.writer(f)
            w.writerow([*job.keys(), "episode", "t_attack_s", "roll_err_deg", "pitch_err_deg"])
            w.writerows([*job.keys().values(), *r] for r in rows)


def _write_flights(plan: Plan, root: Path) -> None:
    """Baseline-RL flight seed 0 (crash) and ASGARD flight seeds 0 and 1 (success); the rest not flown."""
    for job in plan.flights:
        if (job.method, job.seed) not in (("baseline-rl", 0), ("asgard-student", 0), ("asgard-student", 1)):
            continue
        path = job.path(root)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t_s", "x", "y", "z", "attack_active"])
            for t in range(50):
                w.writerow([t / 10, t * 0.4, 0.02 * t * (job.method == "baseline-rl"), 2.0, 10 <= t < 30])
        outcome = "crash (over_tilt)" if job.method == "baseline-rl" else "success"
        path.with_suffix(".json").write_text(json.dumps(
            {"method": job.method, "mission": job.mission, "attack": job.attack, "outcome": outcome, "length_s": 4.9,
             "waypoints_reached": 1, "drift_attack_m": 0.25, "drift_all_m": 0.125, "max_drift_m": 0.5,
             "path": [[0, 0, 2], [10, 0, 2], [10, -10, 2]], PROVENANCE_KEY: THIS_CODE}))


def _write_curves(plan: Plan, root: Path) -> None:
    """Baseline-RL nominal runs: returns ramp over 20 iterations, then flat at 4000 (seed 0) and 3000 (seed 1)."""
    for job in plan.curve_runs("baseline-rl", "nominal"):
        level = 4000.0 if job.seed == 0 else 3000.0
        run = job.run_dir(root)
        run.mkdir(parents=True, exist_ok=True)
        (run / STARTED_FILE).write_text(json.dumps({PROVENANCE_KEY: THIS_CODE}))  # under way, started by this code
        with open(run / "metrics.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["iteration", "timesteps", "train/episode_return"])
            w.writerow([0, 1000, "nan"])
            for i in range(1, 200):
                w.writerow([i, 1000 * (i + 1), level * min(i / 20, 1.0)])


def _row(table: list[dict[str, Any]], method: str, attack: str) -> dict[str, Any]:
    hits = [r for r in table if r["method"] == method and r["attack"] == attack]
    assert len(hits) == 1, f"{method} under {attack}: {len(hits)} rows"
    return hits[0]


def test_table2_means_and_std_over_seeds_by_hand(plan: Plan, tmp_path: Path) -> None:
    _write_fixture(plan, tmp_path)
    rows = read_cells(sorted((tmp_path / "evals").glob("*.csv")))
    rows = [r for r in rows if "t_attack_s" not in r]
    t2 = table2(rows)
    a = _row(t2, "asgard-student", "pitch")
    expect = {"success": (0.5, 0.25), "success_5m": (0.75, 0.25), "crash": (0.5, 0.25), "crash_ground": (0.25, 0.25),
              "crash_over_tilt": (0.25, 0.0), "drift_attack_m": (0.35, 0.15), "restore_ratio": (0.3, 0.1)}
    for m, (mean, std) in expect.items():
        assert a[f"{m}_mean"] == pytest.approx(mean), f"ASGARD pitch {m} mean {a[f'{m}_mean']} != {mean}"
        assert a[f"{m}_std"] == pytest.approx(std), f"ASGARD pitch {m} std (ddof=0) {a[f'{m}_std']} != {std}"
    assert (a["seeds"], a["episodes"], a["label"]) == (2, 8, "ASGARD"), f"ASGARD pitch row {a}"
    assert (a["paper_success_pct"], a["paper_crash_pct"], a["paper_drift_m"]) == (95, 0, 0.159), \
        f"paper's ASGARD pitch cell beside ours: {a}"
    b = _row(t2, "baseline-rl", "pitch")
    assert (b["seeds"], b["success_mean"], b["crash_mean"], b["crash_std"]) == (1, 0.0, 1.0, 0.0), \
        f"one seed gives std 0: {b}"
    s = _row(t2, "scripted", "none")
    assert s["train_scenario"] == "none" and s["paper_success_pct"] is None, f"scripted reference row {s}"
    assert math.isnan(s["drift_attack_m_mean"]), "no attacked step: drift under attack is NaN"
    assert {(r["method"], r["attack"]) for r in t2} == {("asgard-student", "pitch"), ("baseline-rl", "pitch"),
                                                       ("scripted", "none"), ("baseline-rl", "thrust")}, \
        "only cells with records give rows"
    assert zero_shot(rows, "pitch-only") == [] and stealthy(rows) == [], "tables without records are empty"


def test_report_has_the_paper_beside_ours_and_leaves_out_missing_experiments(plan: Plan, tmp_path: Path) -> None:
    root, out = tmp_path / "repro", tmp_path / "report"
    _write_fixture(plan, root)
    _write_flights(plan, root)
    _write_curves(plan, root)
    md = write_report(plan, root, out, timings={"train": 3725.0, "eval": 61.0}).read_text()
    assert "# ASGARD reproduction report: preset `quick`" in md, md[:200]
    assert f"- Code: written by asgard of results version {RESULTS_VERSION} " in md, md[:600]
    assert f"- Built from: results version {RESULTS_VERSION}, commit(s) c0ffeec: 2 runs, 6 cells, 3 flights" in md, \
        md[:800]
    assert "STALE" not in md, "everything made by this code's results version: nothing marked"
    assert "75 ± 25 % (paper 95 %)" in md, "5 m success of ASGARD under pitch with the paper's 95 % beside it"
    assert "50 ± 25 % (paper 0 %)" in md, "crash rate of ASGARD under pitch with the paper's 0 % beside it"
    assert "0.350 ± 0.150 [7 of 8 episodes] (paper 0.159 ± 0.004)" in md, \
        "drift of ASGARD under pitch (seed 0's fourth episode has no attacked step) beside the paper's"
    assert "| 50 ± 25 % |" in md, "success at our own radius"
    assert "ground 25 %, over_tilt 25 %" in md, "crash kinds where nonzero"
    assert "0 % (paper 18 %)" in md, "Baseline-RL (one seed, no ±) beside the paper's 18 %"
    assert "scripted (reference)" in md, "scripted reference row"
    assert "Zero-shot" not in md and "Stealthy" not in md, "experiments without records are left out"
    assert not (out / "zeroshot_pitch.csv").exists() and not (out / "stealthy.csv").exists(), "no empty CSVs"
    assert (out / "table2.csv").is_file(), "table2.csv written"
    for png in ("fig3a_nominal.png", FIG4_PNG, FIG5_PNG):
        assert (out / png).stat().st_size > 0 and f"]({png})" in md, f"{png} written and embedded"
    assert not (out / "fig3b_attack_mix.png").exists(), "Fig. 3b has no runs: not drawn"
    assert FIG3["3a"]["baseline-rl"].text in md, "Fig. 3a statement of the paper beside our plateau"
    assert "| train | 1:02:05 | 3725 |" in md, "timings section"
    copied = sorted(p.name for p in (out / "records").glob("*.csv"))
    assert len(copied) == 8 and sum(n.endswith("_attitude.csv") for n in copied) == 2, f"records copied: {copied}"
    assert len(list((out / "records" / "flights").glob("*.json"))) == 3, "flights copied"


def test_fig3_plateau_and_fig4_fig5_files(plan: Plan, tmp_path: Path) -> None:
    _write_fixture(plan, tmp_path)
    _write_flights(plan, tmp_path)
    _write_curves(plan, tmp_path)
    curves = fig3(plan, tmp_path, tmp_path / "out")
    assert [(r["figure"], r["method"], r["seeds"]) for r in curves] == [("3a", "baseline-rl", 2)], curves
    assert curves[0]["plateau_mean"] == pytest.approx(3500.0) and curves[0]["plateau_std"] == pytest.approx(500.0), \
        f"plateau over the flat tails 4000 and 3000: {curves[0]}"
    assert (tmp_path / "out" / "fig3a_nominal.csv").is_file(), "Fig. 3a CSV"

    flights = fig4(plan, tmp_path, tmp_path / "out")
    assert [(r["method"], r["flight_seed"], r["outcome"]) for r in flights] == [
        ("baseline-rl", 0, "crash (over_tilt)"), ("asgard-student", 0, "success"), ("asgard-student", 1, "success")], \
        flights
    assert (tmp_path / "out" / FIG4_PNG).stat().st_size > 0, "Fig. 4 PNG"

    means = fig5(sorted((tmp_path / "evals").glob("*.csv")), tmp_path / "out")
    assert [(r["method"], r["t_attack_s"], r["samples"], r["seeds"]) for r in means] == [
        ("baseline-rl", 0, 3, 2), ("baseline-rl", 1, 3, 2)], means
    sd = np.sqrt(8 / 3)  # std of (2, 4, 6) and of (6, 8, 10), ddof=0
    got = [(r["roll_mean_deg"], r["roll_std_deg"], r["pitch_mean_deg"]) for r in means]
    assert np.allclose(got, [(4.0, sd, -3.0), (8.0, sd, -4.0)]), f"pooled over episodes and seeds: {got}"
    assert (tmp_path / "out" / FIG5_PNG).stat().st_size > 0, "Fig. 5 PNG"
    assert fig5(tmp_path / "nowhere", tmp_path / "out2") == [] and not (tmp_path / "out2").exists(), \
        "no traces: nothing drawn"


def test_fig3_leaves_out_a_run_still_training_once_another_seed_has_finished(plan: Plan, tmp_path: Path) -> None:
    _write_curves(plan, tmp_path)
    seed1 = max(plan.curve_runs("baseline-rl", "nominal"), key=lambda j: j.seed)
    assert [r["seeds"] for r in fig3(plan, tmp_path, tmp_path / "a")] == [2], "none finished: both drawn"
    (seed1.run_dir(tmp_path) / "done.json").write_text("{}")
    curves = fig3(plan, tmp_path, tmp_path / "b")
    assert [r["seeds"] for r in curves] == [1] and curves[0]["plateau_mean"] == pytest.approx(3000.0), \
        f"only the finished seed 1 (flat at 3000), not seed 0 still training: {curves}"


def test_fig3_of_a_rebuild_without_the_runs_reads_the_earlier_reports_curves(plan: Plan, tmp_path: Path) -> None:
    """A report rebuilt where none of a curve's runs is (records without the runs' metrics) draws that curve from the
    earlier report's CSV: the same plateau and steps to 90 %, marked as read from there, without the mid-episode
    column; a curve whose runs are present comes from the runs."""
    _write_curves(plan, tmp_path / "first")
    first = fig3(plan, tmp_path / "first", tmp_path / "report1")
    assert first[0]["from_csv"] == "", first
    again = fig3(plan, tmp_path / "empty_root", tmp_path / "report2", earlier=[tmp_path / "report1"])
    assert [(r["method"], r["seeds"]) for r in again] == [("baseline-rl", 2)], again
    for key, tol in (("plateau_mean", 1e-3), ("plateau_std", 1e-3), ("timesteps_to_90pct", 1), ("timesteps_end", 1)):
        assert again[0][key] == pytest.approx(first[0][key], abs=tol), key  # the CSV: 4 decimals, whole steps
    assert again[0]["from_csv"] == str(tmp_path / "report1" / "fig3a_nominal.csv"), again[0]
    assert math.isnan(again[0]["timesteps_to_90pct_by_mid"]), "no runs: no mid-episode alignment"
    assert fig3(plan, tmp_path / "empty_root", tmp_path / "report3") == [], "no runs and no earlier report: no curve"
    with_runs = fig3(plan, tmp_path / "first", tmp_path / "report4", earlier=[tmp_path / "report1"])
    assert with_runs[0]["from_csv"] == "", "the runs win over the earlier CSV"


def test_paper_numbers_cover_the_tables() -> None:
    assert set(TABLE2) == set(ATTACKS), f"Table 2 attacks {list(TABLE2)}"
    assert all(set(c) == {"baseline-rl", "armor", "asgard"} for c in TABLE2.values()), "Table 2 methods"
    assert {s: tuple(a) for s, a in ZERO_SHOT.items()} == dict(ZERO_SHOT_PLAN.values()), "zero-shot attacks"
    assert STEALTHY["asgard"].success_pct == 100 and STEALTHY["armor"].crash_pct == 100, "stealthy table"
    assert TABLE2["all"]["asgard"].success_pct == 67 and TABLE2["thrust"]["armor"].drift_pm_m == 0.034, "spot check"


def test_a_cells_restore_ratio_is_pooled_over_its_attacked_steps_and_old_records_give_nan() -> None:
    base = {"method": "asgard-student", "train_scenario": "attack-mix", "attack": "roll", "train_seed": 0,
            "success": True, "success_5m": True, "crash": False, "timeout": False, "crash_kind": "none",
            "drift_attack_m": 0.1, "passthrough_err": 0.0, "episode_return": 1.0}
    rows = [{**base, "restore_ratio": 1.0, "attack_bias_sum": 1.0},
            {**base, "restore_ratio": 0.0, "attack_bias_sum": 3.0}]
    assert cell_metrics(rows)[0]["restore_ratio"] == pytest.approx(0.25), "1 x 1 + 0 x 3 over a bias of 4"
    old = [{k: v for k, v in r.items() if k != "attack_bias_sum"} for r in rows]
    assert math.isnan(cell_metrics(old)[0]["restore_ratio"]), "no bias sums: NaN, not the unweighted mean"


def test_a_metric_missing_for_some_seeds_says_how_many_it_rests_on(plan: Plan, tmp_path: Path) -> None:
    # seed 0: restore ratios with their bias sums (pooled 0.2); seed 1: records from before attack_bias_sum, so its
    # restore ratio is NaN; drift: seed 0 has one episode without an attacked step (3 of 4), seed 1 all 4
    _write_cell(_cell(plan, "asgard-student", "roll", 0), tmp_path,
                _eps([1] * 4, [1] * 4, ["none"] * 4, [0.1, 0.2, 0.3, NAN], 0.2))
    job = _cell(plan, "asgard-student", "roll", 1)
    path = _write_cell(job, tmp_path, _eps([1] * 4, [1] * 4, ["none"] * 4, [0.5] * 4, 0.6))
    with open(path, newline="") as f:
        old = [{k: v for k, v in r.items() if k != "attack_bias_sum"} for r in csv.DictReader(f)]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(old[0]))
        w.writeheader()
        w.writerows(old)
    row = _row(table2(read_cells(sorted((tmp_path / "evals").glob("*.csv")))), "asgard-student", "roll")
    assert (row["seeds"], row["episodes"]) == (2, 8)
    assert (row["restore_ratio_seeds"], row["restore_ratio_episodes"]) == (1, 4), row
    assert (row["drift_attack_m_seeds"], row["drift_attack_m_episodes"]) == (2, 7), row
    md = markdown_table([row], 0.5)
    assert "| 0.200 [1 of 2 seeds, 4 episodes] |" in md, f"restore ratio of one seed, no ±: {md}"
    assert "0.350 ± 0.150 [7 of 8 episodes]" in md, f"drift over both seeds, 7 episodes: {md}"
    assert "| 2 × 4 |" in md and "0.000 ± 0.000 |" in md, "the rest rests on every seed and episode, unmarked"


def test_a_cell_flown_with_another_defence_is_its_own_row(plan: Plan, tmp_path: Path) -> None:
    own = next(j for j in plan.evals if j.method == "asgard-student" and j.attack == "gain" and j.defence == "own"
               and j.run is not None and j.run.seed == 0)
    ref = next(j for j in plan.evals if j.method == "asgard-student" and j.attack == "gain"
               and j.defence == "recompute" and j.run is not None and j.run.seed == 0)
    _write_cell(own, tmp_path, _eps([0, 0, 0, 1], [1, 1, 1, 1], ["none"] * 4, [0.1] * 4))
    _write_cell(ref, tmp_path, _eps([1, 1, 1, 1], [1, 1, 1, 1], ["none"] * 4, [0.1] * 4))
    t2 = table2(read_cells(sorted((tmp_path / "evals").glob("*.csv"))))
    assert _row(t2, "asgard-student", "gain")["success_mean"] == pytest.approx(0.25), "the monitor's own cell"
    r = _row(t2, "asgard-student+recompute", "gain")
    assert r["success_mean"] == pytest.approx(1.0) and r["label"] == "ASGARD + recompute (reference)", r


def test_a_curve_by_episode_start_sits_envs_times_length_earlier(tmp_path: Path) -> None:
    from asgard.report.curves import load_curve, timesteps_to_fraction

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"run": {"num_envs": 8}}))
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "timesteps", "train/episode_return", "train/episode_length"])
        w.writerow([0, 1000, "nan", "nan"])  # no episode ended yet
        for i in range(1, 100):  # every episode 500 steps long: logged 8 x 500 = 4000 steps after it began
            w.writerow([i, 1000 * (i + 1), 100.0 * min(i / 10, 1.0), 500])
    end = load_curve("x", [run], window=1, points=99)
    start = load_curve("x", [run], window=1, points=99, align="start")
    mid = load_curve("x", [run], window=1, points=99, align="mid")
    assert end.timesteps[0] == 2000 and start.timesteps[0] == 2000 - 8 * 500 and mid.timesteps[0] == 2000 - 2000
    np.testing.assert_allclose(timesteps_to_fraction(end) - timesteps_to_fraction(start), 4000, atol=1e-6)
    np.testing.assert_allclose(timesteps_to_fraction(end) - timesteps_to_fraction(mid), 2000, atol=1e-6)
    with pytest.raises(ConfigError, match="align"):
        load_curve("x", [run], align="middle")
    (run / "config.json").unlink()
    with pytest.raises(ConfigError, match="num_envs"):
        load_curve("x", [run], align="start")


def test_the_monitor_ablation_has_a_row_per_form_and_only_with_its_own_runs(tmp_path: Path) -> None:
    from asgard.methods.teacher import MONITOR_FORMS

    ablation = build_plan(get_scale("quick", seeds=1, episodes=4), ["table2", "zeroshot-gain", "monitor-ablation"])
    students = {e.run for e in ablation.evals if e.run is not None and e.run.method == "asgard-student"}
    assert {(s.scenario, s.monitor_form) for s in students} == {
        (sc, f) for sc in ("attack-mix", "pitch-only", "gain-only") for f in (None, "residual", "direct")}
    residual = next(s for s in students if s.scenario == "attack-mix" and s.monitor_form == "residual")
    assert residual.teacher.config(tmp_path).teacher.monitor == MONITOR_FORMS["residual"] != MONITOR_FORMS["gated"]
    assert "_monitor-residual" in residual.label and residual.name == "asgard-student/residual"

    def cell(method: str, scenario: str, attack: str) -> EvalJob:
        return next(e for e in ablation.evals if e.method == method and e.attack == attack
                    and e.run.scenario == scenario)

    # gated: 4/4 under thrust; residual: 1/4 success, 2 crashes; no direct cell yet
    _write_cell(cell("asgard-student", "attack-mix", "thrust"), tmp_path, _eps([1] * 4, [1] * 4, ["none"] * 4,
                                                                                 [0.1] * 4, 0.05))
    before = write_report(ablation, tmp_path, tmp_path / "out0").read_text()
    assert "Monitor-form ablation" not in before, "no ablation table without the ablation's own runs"
    _write_cell(cell("asgard-student/residual", "attack-mix", "thrust"), tmp_path,
                _eps([1, 0, 0, 1], [1, 1, 0, 1], ["none", "none", "ground", "ground"], [0.3] * 4, 0.8))
    text = write_report(ablation, tmp_path, tmp_path / "out").read_text()
    assert "## Monitor-form ablation: trained on attack-mix" in text
    rows = _rows_of(tmp_path / "out" / "monitor_ablation_mix.csv")
    got = {r["form"]: r for r in rows if r["attack"] == "thrust"}
    assert set(got) == {"gated", "residual"}
    assert float(got["gated"]["success_mean"]) == 1.0 and float(got["residual"]["success_mean"]) == 0.5
    assert float(got["residual"]["crash_mean"]) == 0.5 and float(got["residual"]["success_5m_mean"]) == 0.75
    table2_methods = {r["method"] for r in table2(read_cells(sorted((tmp_path / "evals").glob("*.csv"))))}
    assert table2_methods == {"asgard-student"}, "the ablation's students stay out of Table 2"


def _rows_of(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_xy_ablation_table_pairs_each_method_with_its_shown_xy_run():
    from asgard.experiments.tables import xy_ablation

    def row(method: str, episode: int, success: bool) -> dict:
        return {"method": method, "train_scenario": "attack-mix", "train_seed": 0, "train_timesteps": 10,
                "attack": "none", "episode": episode, "success": success, "success_5m": True, "crash": False,
                "crash_kind": "none", "timeout": not success, "drift_attack_m": float("nan"),
                "restore_ratio": float("nan"), "attack_bias_sum": 0.0, "passthrough_err": 0.0,
                "episode_return": 1.0}

    rows = [row("asgard-student", 0, True), row("asgard-student", 1, False),
            row("asgard-student/absxy", 0, True), row("asgard-student/absxy", 1, True),
            row("baseline-rl", 0, True)]
    table = xy_ablation(rows)
    assert [(r["method"], r["observe_xy"], r["success_mean"]) for r in table] == [
        ("asgard-student", False, 0.5), ("asgard-student/absxy", True, 1.0), ("baseline-rl", False, 1.0)]


def test_the_monitor_ablation_compares_the_forms_on_the_same_training_seeds():
    from asgard.experiments.tables import monitor_ablation

    def row(method: str, seed: int, success: bool, scenario: str = "pitch-only", attack: str = "thrust") -> dict:
        return {"method": method, "train_scenario": scenario, "train_seed": seed, "train_timesteps": 10,
                "attack": attack, "episode": 0, "success": success, "success_5m": success, "crash": not success,
                "crash_kind": "none" if success else "ground", "timeout": False, "drift_attack_m": 1.0,
                "restore_ratio": 0.5, "attack_bias_sum": 1.0, "passthrough_err": 0.0, "episode_return": 1.0}

    # the default (gated) at seeds 0, 1, 2 (its seed 0 failed); the residual form at seed 0 only
    rows = [row("asgard-student", 0, False), row("asgard-student", 1, True), row("asgard-student", 2, True),
            row("asgard-student/residual", 0, True),
            row("asgard-student", 0, True, "gain-only", "pitch"), row("asgard-student", 1, False, "gain-only", "pitch")]
    got = {(r["train_scenario"], r["form"]): (r["seeds"], r["success_mean"]) for r in monitor_ablation(rows)}
    assert got[("pitch-only", "gated")] == (1, 0.0), "the default's seed 0 only, beside the residual's seed 0"
    assert got[("pitch-only", "residual")] == (1, 1.0)
    assert ("gain-only", "gated") not in got, "no other form trained on gain-only: no paired seed"
