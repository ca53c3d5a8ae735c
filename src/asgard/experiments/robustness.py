"""The robustness tables beyond the paper (issue 16), rebuilt from the records of the plan's robustness experiment.

Every table rests on cells flown by Table 2's evaluator (:mod:`asgard.experiments.cells`) on Table 2's missions, so
its numbers compare with Table 2's (:func:`asgard.experiments.presets._robustness` lists the cells):

* :func:`zoo_table`: the deployed methods and the reference defences (and the robust-RL baselines, where the plan
  has them) under the zoo's attacks;
* :func:`adaptive_table`: per Table 1 row searched, each method under the row's Table 1 draws, under the worst attack
  the adaptive attacker found against it and under the worst found against each other method (cross-application);
  :func:`search_table`: the searches themselves (their objective on their own search missions);
* :func:`threat_table`: the ASGARD student under each threat model it was trained and flown under, beside the
  paper's student and its reference defences; :func:`threat_adaptive_table`: the threat-model students under the
  attack the adaptive attacker found against each, beside the row's Table 1 draws;
* :func:`detection_tables`: the students' attack-class heads as detectors (:mod:`asgard.experiments.detection`,
  from the detection cells' traces, seeds pooled as episodes).

:func:`robustness_section` writes them into the report (markdown, and CSV beside it). Metrics per cell and their
mean ± std over training seeds are :mod:`asgard.experiments.tables`'.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from asgard.experiments.jobs import search_target
from asgard.experiments.presets import (
    ATTACKS,
    BASELINES,
    HARDENED_SCENARIO,
    REFERENCE_DEFENCES,
    ROBUSTNESS_METHODS,
    RULE_REFERENCES,
    Plan,
    threat_defences,
)
from asgard.experiments.tables import (
    attack_table,
    cell_metrics,
    markdown_table,
    method_label,
    summarize_cells,
    with_defence,
    write_table_csv,
)

__all__ = ["GOAL_CRASH", "GOAL_SUCCESS_5M", "HARDENED_AGAINST", "SEARCH_TARGET", "TABLE_SCENARIOS", "ZOO_METHODS",
           "adaptive_table", "detection_tables", "hardened_table", "robustness_section", "search_table",
           "threat_adaptive_table", "threat_table", "zoo_table"]

Row = dict[str, Any]

ZOO_METHODS: tuple[str, ...] = (*ROBUSTNESS_METHODS, *(f"asgard-student+{d}" for d in REFERENCE_DEFENCES),
                                *(f"{m}+{d}" for m, d in RULE_REFERENCES))
"""The methods of the zoo and adaptive tables: the deployed ones, the ASGARD student with each reference defence and
Baseline-RL with the clip rule; the robust-RL baselines follow them where the plan has them
(:data:`TABLE_SCENARIOS`)."""
TABLE_SCENARIOS: dict[str, str] = {**dict.fromkeys(ZOO_METHODS, "attack-mix"), **BASELINES}
"""Every method the zoo and adaptive tables can hold, in their order -> the training scenario of its runs (the
robust-RL baselines' own, :data:`asgard.experiments.presets.BASELINES`)."""
TABLE1_DRAWS = "table1"
"""The ``against`` of a row's Table 1 draws in :func:`adaptive_table` (the other values name a searched method)."""
SEARCH_TARGET: tuple[int, int] = (500, 100)
"""The issue's adaptive attacker: at least this many candidates, over this many search missions."""
GOAL_SUCCESS_5M = 0.95
"""The issue's goal for ASGARD under ``paper``: at least this success within 5 m under every attack..."""
GOAL_CRASH = 0.05
"""...and at most this crash rate."""
STUDENTS: tuple[str, ...] = ("armor-student", "asgard-student")
"""The methods of the detection table."""


def _metric_columns(summary: Row) -> Row:
    return {k: v for k, v in summary.items() if k.endswith(("_mean", "_std", "_seeds", "_episodes"))}


def zoo_table(rows: Sequence[Row], attacks: Sequence[str]) -> list[Row]:
    """:data:`ZOO_METHODS` (trained on attack-mix) and the robust-RL baselines with records (each from its own
    training scenario) under ``attacks``, one row per (attack, method), as Table 2's."""
    return attack_table(rows, "zoo", attacks, list(TABLE_SCENARIOS), TABLE_SCENARIOS)


def _paper_setting(row: Row) -> bool:
    """A row of a cell flown under the paper's threat model by a paper run, not a detection cell."""
    return not any(row.get(k) for k in ("threat", "train_threat", "detect"))


def adaptive_table(rows: Sequence[Row], search_rows: Sequence[str]) -> list[Row]:
    """Per row of ``search_rows`` and method of :data:`TABLE_SCENARIOS` with records: the method under the row's
    Table 1 draws (``against`` = :data:`TABLE1_DRAWS`, Table 2's cell) and under the attack each search found
    (``against`` = the method searched against; ``own`` where that is the method itself), on the same evaluation
    missions."""
    wanted = [with_defence(r) for r in rows if _paper_setting(r)]
    wanted = [r for r in wanted if TABLE_SCENARIOS.get(r["method"]) == r["train_scenario"]
              and (r.get("search_row") in search_rows or (not r.get("search_row") and r["attack"] in search_rows))]
    source = {r["attack"]: (r.get("search_row") or r["attack"], r.get("searched_against") or TABLE1_DRAWS,
                            r.get("search_budget"), r.get("search_missions")) for r in wanted}
    summary = {(s["attack"], s["method"]): s for s in summarize_cells(cell_metrics(wanted))}
    order = [TABLE1_DRAWS, *ROBUSTNESS_METHODS, *sorted({a for _, a, _, _ in source.values()} - {TABLE1_DRAWS,
                                                                                                 *ROBUSTNESS_METHODS})]
    table = []
    for row in search_rows:
        for method in TABLE_SCENARIOS:
            for against in order:
                attack = next((a for a, (r, g, _, _) in source.items() if r == row and g == against), None)
                s = summary.get((attack, method))
                if s is None:
                    continue
                _, _, budget, missions = source[attack]
                table.append({"table": "adaptive", "row": row, "method": method, "label": method_label(method),
                              "attack": attack, "against": against, "own": against == method,
                              "search_budget": budget, "search_missions": missions, "seeds": s["seeds"],
                              "episodes": s["episodes"], **_metric_columns(s),
                              **{k: s[k] for k in ("results_versions",) if k in s}})
    return table


def search_table(plan: Plan, root: Path, threat: bool = False) -> list[Row]:
    """One row per finished search of ``plan`` against a paper run (``threat``: against a threat-model student):
    what it searched, and its best and null candidates' objective, crash rate and mean drift on its own search
    missions (capped flights, as searched), read from its file."""
    out = []
    for job in plan.searches:
        if not job.done(root) or (job.run is not None and job.run.threat is not None) != threat:
            continue
        meta = json.loads(job.path(root).read_text())["meta"]
        best, null = meta["best"], meta["null_attack"]
        label, r = method_label(job.method), job.run
        if r is not None and r.threat is not None:
            distilled = "" if r.distill_scenario is None else f", distilled on {r.distill_scenario}"
            label += f" ({r.threat}{distilled})"
        out.append({"table": "searches", "row": job.row, "against": job.target, "label": label,
                    "train_seed": -1 if job.run is None else job.run.seed, "budget": job.budget,
                    "candidates": len(meta["candidates"]), "missions": job.missions, "population": job.population,
                    "search_seed": job.seed, "best_objective": best["objective"], "best_crash": best["crash_rate"],
                    "best_drift_attack_m": best["drift_attack_m"], "null_objective": null["objective"],
                    "null_crash": null["crash_rate"], "best_found_at": best["index"], "wall_s": meta["wall_s"],
                    "attack_file": f"records/attacks/{job.path(root).name}"})
    return out


def _setting(row: Row) -> tuple[str, str, str]:
    """(trained under, flown under, defence) of an ASGARD student's record row."""
    trained = row.get("train_threat") or "paper"
    return trained, row.get("threat") or trained, row.get("defence") or "own"


def threat_table(rows: Sequence[Row], threat_models: Sequence[str]) -> list[Row]:
    """The ASGARD student (trained on attack-mix) under no attack and Table 2's attacks, one row per (attack,
    setting): the paper's student with its monitor and with ``recompute``; per threat model of ``threat_models``
    the student trained under it with its own defence and with the observer on the received command and the
    ``clip`` rule and its own defence followed by the clip (``own+clip``; blind models), and the paper's student
    flown under it (``paper+echo``)."""
    settings = [("paper", "paper", "own"), ("paper", "paper", "recompute")]
    for label in threat_models:
        settings += [*((label, label, d) for d in threat_defences(label)), ("paper", label, "own")]
    wanted = [{**r, "method": "|".join(_setting(r))} for r in rows
              if r["method"] == "asgard-student" and r["train_scenario"] == "attack-mix" and not r.get("detect")
              and not r.get("search_row") and not r.get("train_distill_scenario") and _setting(r) in settings]
    summary = {(s["attack"], s["method"]): s for s in summarize_cells(cell_metrics(wanted))}
    table = []
    for attack in ("none", *ATTACKS):
        for setting in settings:
            s = summary.get((attack, "|".join(setting)))
            if s is None:
                continue
            trained, flown, defence = setting
            table.append({"table": "threat", "attack": attack, "trained_under": trained, "flown_under": flown,
                          "defence": defence, "seeds": s["seeds"], "episodes": s["episodes"], **_metric_columns(s),
                          **{k: s[k] for k in ("results_versions",) if k in s}})
    return table


def threat_adaptive_table(rows: Sequence[Row], threat_models: Sequence[str], search_rows: Sequence[str],
                          seeds: int) -> list[Row]:
    """Per threat model of ``threat_models``, row of ``search_rows`` and defence: the ASGARD student distilled and
    flown under that model under the row's Table 1 draws (``against`` = :data:`TABLE1_DRAWS`, its threat-model
    cell) and under the attack the adaptive attacker found against it (``against`` = ``own``), on the same
    evaluation missions, over training seeds 0 .. ``seeds`` - 1 (those searched against, so that both rows rest on
    the same students)."""
    wanted = []
    for r in rows:
        if (r["method"] != "asgard-student" or r["train_scenario"] != "attack-mix" or r.get("detect")
                or r.get("train_distill_scenario") or int(r["train_seed"]) >= seeds):
            continue
        trained, flown, defence = _setting(r)
        if trained not in threat_models or flown != trained:
            continue
        if r.get("search_row"):
            if r["search_row"] not in search_rows or r.get("searched_against") != search_target(
                    "asgard-student", trained):
                continue
            row, against = r["search_row"], "own"
        elif r["attack"] in search_rows:
            row, against = r["attack"], TABLE1_DRAWS
        else:
            continue
        wanted.append({**r, "attack": row, "method": "|".join((trained, against, defence))})
    summary = {(s["attack"], s["method"]): s for s in summarize_cells(cell_metrics(wanted))}
    table = []
    for label in threat_models:
        for row in search_rows:
            for against in (TABLE1_DRAWS, "own"):
                for defence in threat_defences(label):
                    s = summary.get((row, "|".join((label, against, defence))))
                    if s is None:
                        continue
                    table.append({"table": "threat-adaptive", "threat": label, "row": row, "against": against,
                                  "defence": defence, "seeds": s["seeds"], "episodes": s["episodes"],
                                  **_metric_columns(s), **{k: s[k] for k in ("results_versions",) if k in s}})
    return table


HARDENED_AGAINST: tuple[str, ...] = (TABLE1_DRAWS, "attack-mix student", "hardened student")
"""The ``against`` of :func:`hardened_table`'s rows: Table 2's draws, the attack found against the student distilled
on attack-mix, the attack found against the adversarially trained one."""


def hardened_table(rows: Sequence[Row], hardened: Sequence[str], search_rows: Sequence[str], seeds: int) -> list[Row]:
    """Adversarial training under the threat models: per threat model of ``hardened``, attack and student, the
    ASGARD student distilled under that model on attack-mix (Table 2's scenario) and the one distilled on
    :data:`~asgard.experiments.presets.HARDENED_SCENARIO` (``student``), each with its own defence under no attack
    and Table 2's attacks (every training seed with records) and under the attacks the searches of ``search_rows``
    found against each of them (``against``, one of :data:`HARDENED_AGAINST`; training seeds 0 .. ``seeds`` - 1,
    those searched)."""
    targets = {search_target("asgard-student", label, distill): (label, against)
               for label in hardened for distill, against in ((None, HARDENED_AGAINST[1]),
                                                              (HARDENED_SCENARIO, HARDENED_AGAINST[2]))}
    wanted = []
    for r in rows:
        if r["method"] != "asgard-student" or r["train_scenario"] != "attack-mix" or r.get("detect"):
            continue
        trained, flown, defence = _setting(r)
        distill = r.get("train_distill_scenario") or "attack-mix"
        if trained not in hardened or flown != trained or defence != "own" or distill not in ("attack-mix",
                                                                                             HARDENED_SCENARIO):
            continue
        if r.get("search_row"):
            label, against = targets.get(r.get("searched_against"), (None, None))
            if label != trained or r["search_row"] not in search_rows or int(r["train_seed"]) >= seeds:
                continue
            attack = r["search_row"]
        elif r["attack"] in ("none", *ATTACKS):
            attack, against = r["attack"], TABLE1_DRAWS
        else:
            continue
        wanted.append({**r, "attack": f"{attack}|{against}", "method": f"{trained}|{distill}"})
    summary = {(s["attack"], s["method"]): s for s in summarize_cells(cell_metrics(wanted))}
    table = []
    for label in hardened:
        if not any(m == f"{label}|{HARDENED_SCENARIO}" for _, m in summary):
            continue  # no records of its hardened student: the attack-mix rows are in the tables above
        attacks = [(a, TABLE1_DRAWS) for a in ("none", *ATTACKS)] + [
            (row, against) for row in search_rows for against in HARDENED_AGAINST[1:]]
        for attack, against in attacks:
            for distill in ("attack-mix", HARDENED_SCENARIO):
                s = summary.get((f"{attack}|{against}", f"{label}|{distill}"))
                if s is None:
                    continue
                table.append({"table": "hardened", "threat": label, "attack": attack, "against": against,
                              "student": distill, "seeds": s["seeds"], "episodes": s["episodes"],
                              **_metric_columns(s), **{k: s[k] for k in ("results_versions",) if k in s}})
    return table


def detection_tables(plan: Plan, root: Path) -> tuple[list[Row], list[Row]]:
    """The detection table (:func:`~asgard.experiments.detection.detection_rows`, threshold 0.5, own head) and the
    ROC rows (:func:`~asgard.experiments.detection.roc_rows`) of each student from the plan's finished detection
    cells, every seed's episodes pooled (the false positives from its clean cells' unattacked episodes only)."""
    from asgard.eval.detector import DetectionTrace
    from asgard.experiments.detection import detection_rows, roc_rows

    traces: dict[str, dict[str, list[DetectionTrace]]] = {}
    for job in plan.evals:
        if job.detect and job.done(root) and job.detection_path(root).is_file():
            traces.setdefault(job.method, {}).setdefault(job.attack, []).append(
                DetectionTrace.load(job.detection_path(root)))
    table: list[Row] = []
    roc: list[Row] = []
    for method in [m for m in STUDENTS if "none" in traces.get(m, {})]:
        mine = traces[method]
        clean = DetectionTrace.concat(mine["none"])
        attacked = {a: DetectionTrace.concat(mine[a]) for a in ATTACKS if a in mine}
        table += detection_rows(method, clean, attacked)
        roc += roc_rows(method, clean, attacked)
    return table, roc


def _pct(row: Row, metric: str) -> str:
    v = row[f"{metric}_mean"]
    if not math.isfinite(v):
        return "—"
    return f"{100 * v:.0f} ± {100 * row[f'{metric}_std']:.0f} %" if row["seeds"] > 1 else f"{100 * v:.0f} %"


def _num(row: Row, metric: str, digits: int = 3) -> str:
    v = row[f"{metric}_mean"]
    return f"{v:.{digits}f}" if math.isfinite(v) else "—"


def _markdown_adaptive(table: Sequence[Row], radius_m: float) -> str:
    against = list(dict.fromkeys(r["against"] for r in table))
    head = ["Row", "Method", *(("Table 1 draws" if a == TABLE1_DRAWS else f"worst vs {method_label(a)}")
                               for a in against)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row, method in dict.fromkeys((r["row"], r["method"]) for r in table):
        cells = []
        for a in against:
            r = next((x for x in table if (x["row"], x["method"], x["against"]) == (row, method, a)), None)
            text = "—" if r is None else (f"crash {_pct(r, 'crash')}, ≤5 m {_pct(r, 'success_5m')}, "
                                          f"≤{radius_m:g} m {_pct(r, 'success')}")
            cells.append(f"**{text}**" if r is not None and r["own"] else text)
        lines.append("| " + " | ".join([row, method_label(method), *cells]) + " |")
    return "\n".join(lines) + "\n"


def _markdown_searches(table: Sequence[Row]) -> str:
    head = ["Row", "Searched against", "Training seed", "Candidates × missions", "Best objective (crash, drift)",
            "Null attack objective (crash)", "Best found at", "Wall, s", "Attack file"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        lines.append(f"| {r['row']} | {r['label']} | {r['train_seed']} | {r['candidates']} × {r['missions']} "
                     f"| {r['best_objective']:.3f} ({100 * r['best_crash']:.0f} %, {r['best_drift_attack_m']:.2f} m) "
                     f"| {r['null_objective']:.3f} ({100 * r['null_crash']:.0f} %) | candidate {r['best_found_at']} "
                     f"| {r['wall_s']:.0f} | [{Path(r['attack_file']).name}]({r['attack_file']}) |")
    return "\n".join(lines) + "\n"


_DEFENCE_NAMES = {"own": "its own", "recompute": "recompute (reference)",
                  "observer-received": "observer on received (reference)", "clip": "clip (reference)",
                  "own+clip": "its own, output clipped"}


def _markdown_threat(table: Sequence[Row], radius_m: float) -> str:
    head = ["Attack", "Trained under", "Flown under", "Defence", "Seeds × episodes", f"Success ≤{radius_m:g} m",
            "Success ≤5 m", "Crash", "Drift under attack, m", "Restore ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        lines.append(f"| {r['attack']} | {r['trained_under']} | {r['flown_under']} "
                     f"| {_defence_name(r['trained_under'], r['defence'])} | {_threat_metric_cells(r)} |")
    return "\n".join(lines) + "\n"


def _threat_metric_cells(r: Row) -> str:
    """The threat tables' columns from ``Seeds × episodes`` to ``Restore ratio`` of one row."""
    return (f"{r['seeds']} × {r['episodes'] // max(r['seeds'], 1)} | {_pct(r, 'success')} | {_pct(r, 'success_5m')} "
            f"| {_pct(r, 'crash')} | {_num(r, 'drift_attack_m')} | {_num(r, 'restore_ratio')}")


def _defence_name(trained_under: str, defence: str) -> str:
    own = "blind monitor" if "blind" in trained_under else "student monitor"
    return f"its own ({own})" if defence == "own" else _DEFENCE_NAMES.get(defence, defence)


def _markdown_threat_adaptive(table: Sequence[Row], radius_m: float) -> str:
    head = ["Trained and flown under", "Row", "Attack", "Defence", "Seeds × episodes", f"Success ≤{radius_m:g} m",
            "Success ≤5 m", "Crash", "Drift under attack, m", "Restore ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        attack = "Table 1 draws" if r["against"] == TABLE1_DRAWS else "**its worst found**"
        lines.append(f"| {r['threat']} | {r['row']} | {attack} | {_defence_name(r['threat'], r['defence'])} "
                     f"| {_threat_metric_cells(r)} |")
    return "\n".join(lines) + "\n"


_HARDENED_ATTACKS = {HARDENED_AGAINST[1]: "worst found vs the attack-mix student",
                     HARDENED_AGAINST[2]: "**worst found vs itself**"}


def _markdown_hardened(table: Sequence[Row], radius_m: float) -> str:
    head = ["Threat model", "Attack", "Distilled on", "Seeds × episodes", f"Success ≤{radius_m:g} m", "Success ≤5 m",
            "Crash", "Drift under attack, m", "Restore ratio"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        attack = r["attack"] if r["against"] == TABLE1_DRAWS else f"{r['attack']}: {_HARDENED_ATTACKS[r['against']]}"
        student = "attack-mix" if r["student"] == "attack-mix" else f"**{r['student']}** (adversarial)"
        lines.append(f"| {r['threat']} | {attack} | {student} | {_threat_metric_cells(r)} |")
    return "\n".join(lines) + "\n"


def _hardened_lines(plan: Plan, rows: Sequence[Row], out_dir: Path, radius_m: float) -> list[str]:
    """Adversarial training under the threat models (markdown lines; nothing where no hardened student has
    records), the table written as ``out_dir/robustness_threat_hardened.csv``."""
    s = plan.scale
    table = hardened_table(rows, s.hardened_threat_models, s.search_rows, s.robustness_covered)
    if not table:
        return []
    write_table_csv(table, out_dir / "robustness_threat_hardened.csv")
    return ["#### Adversarial training under the threat models", "",
            f"A second student per threat model of {', '.join(f'`{t}`' for t in s.hardened_threat_models)}, "
            f"distilled on `{HARDENED_SCENARIO}`: Table 1's five and the adaptive attacker's search space of every "
            "row drawn at random (`<row>-search-space`: the levels and the gain on the clean command that the search "
            "tunes), from the same teacher with the same budget. Both students fly with their own blind monitor "
            "under Table 2's attacks (every training seed) and, for "
            f"{_seeds_text(s.robustness_covered)}, under the attack found against the attack-mix student and the "
            "attack the same search finds against the adversarially trained one (the real test: a defence trained on "
            "the search space may still have a worst case inside it).", "", _markdown_hardened(table, radius_m),
            "CSV: [robustness_threat_hardened.csv](robustness_threat_hardened.csv)", ""]


def _goal(zoo: Sequence[Row], adaptive: Sequence[Row], search_rows: Sequence[str]) -> str:
    """Whether ASGARD (paper, own monitor) meets the issue's goal under every zoo attack and the worst adaptive
    attack found against it, and where not; names the rows of ``search_rows`` whose search against ASGARD has no
    flown cell yet, so a goal met on the zoo alone never reads as met."""
    mine = [(r["attack"], r) for r in zoo if r["method"] == "asgard-student"]
    own = [r for r in adaptive if r["method"] == "asgard-student" and r["own"]]
    mine += [(f"the worst {r['row']} attack found against it", r) for r in own]
    flown = {r["row"] for r in own}
    missing = [row for row in search_rows if row not in flown]
    pending = (f" Not checked yet under the worst attack found against it for row(s) {', '.join(missing)}: that "
               "search or its cell has no records." if missing else "")
    if not mine:
        return "The goal for ASGARD cannot be checked yet: no zoo or adaptive cell of it has records." + pending
    short = [f"{name} ({_pct(r, 'success_5m')} within 5 m, {_pct(r, 'crash')} crashes)" for name, r in mine
             if not (r["success_5m_mean"] >= GOAL_SUCCESS_5M and r["crash_mean"] <= GOAL_CRASH)]
    goal = (f"The issue's goal for ASGARD under `paper`: ≥ {100 * GOAL_SUCCESS_5M:.0f} % success within 5 m and ≤ "
            f"{100 * GOAL_CRASH:.0f} % crashes under every zoo attack and the best adaptive attack found against it")
    if not short:
        return f"{goal}: met under all {len(mine)} attacks with records.{pending}"
    return f"{goal}: **not met** under {len(short)} of {len(mine)}: {'; '.join(short)}.{pending}"


def _threat_lines(plan: Plan, root: Path, rows: Sequence[Row], out_dir: Path, radius_m: float) -> list[str]:
    """The subsection "Threat models" (markdown lines; nothing where no row is there), its tables written as
    ``out_dir/robustness_threat.csv`` and, where the threat-model students were searched against,
    ``robustness_threat_adaptive.csv`` and ``robustness_threat_searches.csv``."""
    s = plan.scale
    threat = threat_table(rows, s.threat_models)
    if not threat:
        return []
    write_table_csv(threat, out_dir / "robustness_threat.csv")
    sts = s.budgets("attack-mix")[1]
    absent = [t for t in s.threat_models if not any(r["trained_under"] == t for r in threat)]
    missing = ([f"⚠ No records yet of the students distilled under {', '.join(f'`{t}`' for t in absent)}: their "
                "rows are missing below (the header counts the plan's cells without records); `asgard reproduce` "
                "with this plan flies them.", ""] if absent else [])
    return ["### Threat models", "",
            f"ASGARD students distilled under {', '.join(f'`{t}`' for t in s.threat_models)} from the "
            f"attack-mix ASGARD teacher (Table 2's), {sts:,} steps each as Table 2's student, beside the paper's "
            "student; under `blind-monitor` its defence is the learned blind monitor. `Flown under` another "
            "model than `trained under`: the paper's student meeting an attacker with the echo capability it "
            "was not trained for.", "", *missing, _markdown_threat(threat, radius_m),
            "CSV: [robustness_threat.csv](robustness_threat.csv)", "",
            *_threat_adaptive_lines(plan, root, rows, out_dir, radius_m),
            *_hardened_lines(plan, rows, out_dir, radius_m)]


def _seeds_text(n: int) -> str:
    """``training seed 0`` or ``training seeds 0 .. n - 1``."""
    return "training seed 0" if n == 1 else f"training seeds 0 .. {n - 1}"


def _threat_adaptive_lines(plan: Plan, root: Path, rows: Sequence[Row], out_dir: Path, radius_m: float) -> list[str]:
    """The threat-model students against the adaptive attacker (markdown lines; nothing where no search of theirs
    is done), the tables written as CSV into ``out_dir``."""
    s = plan.scale
    covered = s.robustness_covered
    adaptive = threat_adaptive_table(rows, s.threat_models, s.search_rows, covered)
    searches = search_table(plan, root, threat=True)
    if not (searches or any(r["against"] != TABLE1_DRAWS for r in adaptive)):
        return []
    lines = ["#### The adaptive attacker under the threat models", "",
             f"The same search as against the paper's pipelines ({s.search_budget} candidates, {s.search_missions} "
             f"search missions of seed {s.search_seed}), against each threat-model student of "
             f"{_seeds_text(covered)}, flown under its own threat model (the echo capability included); its best "
             "attack is then flown on the evaluation missions against that student with each of its defences, "
             "beside the row's Table 1 draws "
             "flown by the same students (so these rows may hold fewer seeds than the table above). Under these "
             "models the monitor does not read the clean command, so unlike under `paper` a bias can be chosen "
             "to beat it.", ""]
    if adaptive:
        write_table_csv(adaptive, out_dir / "robustness_threat_adaptive.csv")
        lines += [_markdown_threat_adaptive(adaptive, radius_m),
                  "CSV: [robustness_threat_adaptive.csv](robustness_threat_adaptive.csv)", ""]
    if searches:
        write_table_csv(searches, out_dir / "robustness_threat_searches.csv")
        lines += ["The searches, on their own search missions (flights capped 10 s after the window, as searched):",
                  "", _markdown_searches(searches),
                  "CSV: [robustness_threat_searches.csv](robustness_threat_searches.csv)", ""]
    return lines


def robustness_section(plan: Plan, root: Path, rows: Sequence[Row], out_dir: Path, radius_m: float) -> list[str]:
    """The report's section "Robustness beyond the paper" (markdown lines), its tables written as CSV (and the
    detection ROC as PNG) into ``out_dir``; where the plan has no robustness experiment, a line on how to add it."""
    s = plan.scale
    title = ["## Robustness beyond the paper", ""]
    if "robustness" not in plan.experiments:
        if "threat-models" in plan.experiments:
            return [*title, f"This plan holds the threat models only (the `threat-models` experiment, every training "
                    f"seed); `asgard reproduce --preset {s.name} --add robustness` adds the attack zoo, the adaptive "
                    "attacker and detection (docs/robustness.md). Every cell flies Table 2's "
                    f"{s.episodes} missions (evaluation seed {s.eval_seed}); success ≤{radius_m:g} m is the strict "
                    "one and ≤5 m the paper's ε.", "", *_threat_lines(plan, root, rows, out_dir, radius_m)]
        return [*title, f"Not in this plan: `asgard reproduce --preset {s.name} --add robustness` adds it (the attack "
                "zoo, the adaptive attacker and its cross-application, the threat models, detection; "
                "docs/robustness.md); `--add threat-models` its threat models alone, at every seed.", ""]
    from asgard.experiments.detection import markdown_detection_table, plot_roc

    covered = s.robustness_covered
    seeds = _seeds_text(covered)
    budget, missions = SEARCH_TARGET
    reduced = s.search_budget < budget or s.search_missions < missions
    lines = [*title,
             f"Every cell flies Table 2's {s.episodes} missions (evaluation seed {s.eval_seed}) through Table 2's "
             f"evaluator, for {seeds} ({covered} of the preset's {s.seeds}). Success "
             f"≤{radius_m:g} m is the strict one (our success radius, TaskConfig.success_radius_m) and ≤5 m the "
             "paper's ε; both are given. Reference defences: `recompute` executes clip(pi(l_t)); `observer` is the "
             "model-based disturbance observer on the pipeline's stored previous command (its executed gain clipped "
             "to the policy's bound, the observer's anti-windup), `observer on received` the same on the received "
             "command (all a blind monitor may read; docs/threat-models.md).", ""]
    zoo = zoo_table(rows, s.zoo_attacks)
    if zoo:
        write_table_csv(zoo, out_dir / "robustness_zoo.csv")
        lines += ["### The attack zoo", "",
                  f"{len(s.zoo_attacks)} zoo attacks (asgard.attacks.zoo, every value inside its Table 1 row's bound "
                  "and window; docs/attacks.md).", "", markdown_table(zoo, radius_m),
                  "CSV: [robustness_zoo.csv](robustness_zoo.csv)", ""]
    adaptive = adaptive_table(rows, s.search_rows)
    searches = search_table(plan, root)
    if adaptive or searches:
        scale_note = (f" ⚠ REDUCED SCALE: below the issue's target of ≥ {budget} candidates over {missions} search "
                      "missions, so the worst attack found is only a lower bound on the worst attack inside the "
                      "bounds." if reduced else "")
        lines += ["### The adaptive attacker and cross-application", "",
                  f"A black-box cross-entropy search (asgard.eval.search, `asgard attack search`) over a "
                  f"parameterised attack inside one Table 1 row's bound and window, against each deployed method: "
                  f"{s.search_budget} candidates (population {s.search_population}), each flown on {s.search_missions} "
                  f"search missions of seed {s.search_seed}, disjoint from the evaluation missions; objective crash "
                  "rate + 0.01 × mean drift in m. The best attack of each search is then flown on the evaluation "
                  "missions against every method: a method's own worst attack in bold, the others' beside it "
                  f"(cross-application), the row's Table 1 draws (Table 2's cell) first.{scale_note}", ""]
        if adaptive:
            write_table_csv(adaptive, out_dir / "robustness_adaptive.csv")
            lines += [_markdown_adaptive(adaptive, radius_m), "CSV: [robustness_adaptive.csv](robustness_adaptive.csv)",
                      ""]
        if searches:
            write_table_csv(searches, out_dir / "robustness_searches.csv")
            lines += ["The searches, on their own search missions (flights capped 10 s after the window, as "
                      "searched):", "", _markdown_searches(searches),
                      "CSV: [robustness_searches.csv](robustness_searches.csv)", ""]
    if zoo or adaptive:
        lines += [_goal(zoo, adaptive, s.search_rows), ""]
    if "threat-models" in plan.experiments:
        lines += ["The threat-model table covers every training seed of the plan (the `threat-models` "
                  "experiment is in it too): its `Seeds` column says how many.", ""]
    lines += _threat_lines(plan, root, rows, out_dir, radius_m)
    detection, roc = detection_tables(plan, root)
    if detection:
        write_table_csv(detection, out_dir / "robustness_detection.csv")
        png = plot_roc(roc, out_dir / "robustness_roc.png", "Attack detection by the students' own heads: ROC per "
                       "attack (clean flights for the false positives)")
        lines += ["### Detection", "",
                  "The deployed students' own attack-class heads as detectors (asgard.eval.detection): alarm when "
                  "P(attack) ≥ 0.5; TPR over the attacked flights, delay from the attack's start, false positives on "
                  "the clean cell's unattacked flights only (per flight and per minute); seeds pooled as episodes.",
                  "", markdown_detection_table(detection), "CSV: [robustness_detection.csv](robustness_detection.csv)",
                  ""]
        if png is not None:
            lines += [f"![ROC]({png.name})", ""]
    return lines
