"""The paper's tables rebuilt from cell records, with the paper's numbers beside ours.

Rows are :func:`asgard.experiments.cells.read_cells` rows: the cell keys (method, train_scenario, train_seed,
train_timesteps, attack) and the :class:`~asgard.eval.EpisodeRecord` fields. A metric is first computed per
cell, i.e. per (method, train_scenario, attack, train_seed), over that cell's episodes; the table then gives its
mean and spread across training seeds. The spread is the population standard deviation over seeds (ddof=0; 0 with
one seed). Drift skips NaN (episodes without an attacked step), within a cell and across seeds. A cell's restore
ratio is pooled over its attacked steps (:func:`~asgard.eval.pooled_restore_ratio`, each episode weighted by its
``attack_bias_sum``); records written before that column existed give NaN rather than another definition. A mean
metric rests on the seeds where it is finite and their episodes with a value (``<metric>_seeds``,
``<metric>_episodes``); the markdown says so wherever that is fewer than the row's seeds or episodes. Rows that
carry ``results_versions`` (the code versions of the cells, :mod:`asgard.experiments.versions`) give the table's
``results_versions``, and a row resting on another version than this code's is marked stale.

A table is a tidy list of dicts, one per (attack, method), ready for CSV; the paper's cell, when the paper reports
one, is in the ``paper_*`` columns. Methods or attacks without records give no row, never an error.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from asgard.errors import ConfigError
from asgard.eval.metrics import pooled_restore_ratio
from asgard.experiments.paper_numbers import PaperCell, paper_cell
from asgard.experiments.presets import ATTACKS, BASELINES, STEALTHY, ZERO_SHOT
from asgard.provenance import RESULTS_VERSION
from asgard.tasks import CRASH_KINDS

__all__ = [
    "METHOD_LABELS",
    "MONITOR_ABLATION",
    "REFERENCE_LABELS",
    "TABLE2_METHODS",
    "attack_table",
    "beyond_paper",
    "cell_metrics",
    "markdown_table",
    "method_label",
    "monitor_ablation",
    "stealthy",
    "summarize_cells",
    "table2",
    "with_defence",
    "write_table_csv",
    "xy_ablation",
    "zero_shot",
]

Row = dict[str, Any]

METHOD_LABELS: dict[str, str] = {
    "baseline-rl": "Baseline-RL",
    "baseline-rl-privcritic": "Baseline-RL (privileged critic)",
    "recurrent-ppo": "Recurrent PPO",
    "nr-ppo": "NR-MDP PPO",
    "pr-ppo": "PR-MDP PPO",
    "rarl": "RARL",
    "armor-student": "ARMOR",
    "asgard-student": "ASGARD",
    "armor-teacher": "ARMOR teacher",
    "asgard-teacher": "ASGARD teacher",
    "scripted": "scripted (reference)",
    "asgard-student+recompute": "ASGARD + recompute (reference)",
    "baseline-rl+clip": "Baseline-RL + clip (reference)",
}
"""Report names: the deployed pipelines (students) are ARMOR and ASGARD, as in the paper."""
TABLE2_METHODS: tuple[str, ...] = tuple(METHOD_LABELS)
"""Table 2's rows per attack, in report order."""
REFERENCE_LABELS: dict[str, str] = {
    "asgard-student+observer": "ASGARD + observer (reference)",
    "asgard-student+observer-received": "ASGARD + observer on received (reference)",
    "asgard-student/residual": "ASGARD, residual monitor",
    "asgard-student/direct": "ASGARD, direct monitor",
    "asgard-student/absxy": "ASGARD, x, y shown",
    "asgard-teacher/absxy": "ASGARD teacher, x, y shown",
    "armor-student/absxy": "ARMOR, x, y shown",
    "armor-teacher/absxy": "ARMOR teacher, x, y shown",
    "baseline-rl/absxy": "Baseline-RL, x, y shown",
}
"""Report names of the reference defences beyond Table 2 (:mod:`asgard.experiments.robustness`)."""
BEYOND_PAPER_KEYS: tuple[str, ...] = ("threat", "train_threat", "detect", "search_row")
"""Cell keys of the robustness experiment's cells (another threat model, a detection cell, a searched attack): the
paper's tables leave rows carrying any of them out (their own tables read them)."""
STUDENTS: tuple[str, ...] = ("armor-student", "asgard-student")
"""The methods of the zero-shot and stealthy tables."""
CELL_KEYS: tuple[str, ...] = ("method", "train_scenario", "attack", "train_seed")
"""What identifies one cell of one training seed."""
RATE_METRICS: tuple[str, ...] = ("success", "success_5m", "crash", "timeout",
                                 *(f"crash_{k}" for k in CRASH_KINDS[1:]))
"""Per-cell fractions of episodes, in [0, 1]."""
MEAN_METRICS: tuple[str, ...] = ("drift_attack_m", "restore_ratio", "passthrough_err", "episode_return")
"""Per-cell NaN-skipping means over episodes (drift in m, pass-through error in action units per channel on clean
steps, return in reward units), except the restore ratio (unitless), pooled over the cell's attacked steps."""
METRICS: tuple[str, ...] = (*RATE_METRICS, *MEAN_METRICS)
"""Every metric of a table row (``<metric>_mean`` and ``<metric>_std`` columns)."""
ZERO_SHOT_ATTACKS: dict[str, tuple[str, ...]] = dict(ZERO_SHOT.values())
"""Zero-shot training scenario → its unseen attacks."""


def _finite(values: Sequence[Any]) -> list[float]:
    return [float(v) for v in values if isinstance(v, int | float) and math.isfinite(v)]


def _union(versions: Sequence[str]) -> str:
    """Results versions ``"0+1"`` of strings of that form."""
    return "+".join(str(v) for v in sorted({int(x) for vs in versions for x in str(vs).split("+") if x != ""}))


def cell_metrics(rows: Sequence[Row]) -> list[Row]:
    """One dict per (method, train_scenario, attack, train_seed): the cell keys, ``episodes``, :data:`METRICS`,
    ``<metric>_n`` (episodes with a value) of the :data:`MEAN_METRICS`, and ``results_versions`` where the rows
    carry it."""
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in CELL_KEYS), []).append(r)
    out = []
    for key, eps in groups.items():
        n = len(eps)
        cell: Row = dict(zip(CELL_KEYS, key, strict=True))
        cell["episodes"] = n
        for m in ("success", "success_5m", "crash", "timeout"):
            cell[m] = sum(bool(e[m]) for e in eps) / n
        for kind in CRASH_KINDS[1:]:
            cell[f"crash_{kind}"] = sum(e["crash_kind"] == kind for e in eps) / n
        for m in MEAN_METRICS:
            if m != "restore_ratio":  # pooled below, not a mean of episodes
                finite = _finite([e[m] for e in eps])
                cell[m], cell[f"{m}_n"] = (float(np.mean(finite)) if finite else float("nan")), len(finite)
        if all("attack_bias_sum" in e for e in eps):
            ratios = np.array([e["restore_ratio"] for e in eps], dtype=float)
            bias = np.array([e["attack_bias_sum"] for e in eps], dtype=float)
            cell["restore_ratio"] = pooled_restore_ratio(ratios, bias)
            cell["restore_ratio_n"] = int((np.isfinite(ratios) & np.isfinite(bias) & (bias > 0)).sum())
        else:
            cell["restore_ratio"], cell["restore_ratio_n"] = float("nan"), 0
        if any("results_versions" in e for e in eps):
            cell["results_versions"] = _union([e.get("results_versions", "") for e in eps])
        out.append(cell)
    return out


def summarize_cells(cells: Sequence[Row]) -> list[Row]:
    """Per (method, train_scenario, attack): ``seeds``, ``episodes`` (total) and mean/std over seeds of every metric;
    for the :data:`MEAN_METRICS` also ``<metric>_seeds`` and ``<metric>_episodes``, the seeds and episodes the
    value rests on; ``results_versions`` where the cells carry it.

    The std is over training seeds with ddof=0 (0 with one seed); NaN values are skipped.
    """
    groups: dict[tuple[Any, ...], list[Row]] = {}
    for c in cells:
        groups.setdefault(tuple(c[k] for k in CELL_KEYS[:3]), []).append(c)
    out = []
    for key, seeds in groups.items():
        row: Row = dict(zip(CELL_KEYS[:3], key, strict=True))
        row["seeds"] = len(seeds)
        row["episodes"] = sum(c["episodes"] for c in seeds)
        for m in METRICS:
            v = np.array([c[m] for c in seeds], dtype=float)
            v = v[np.isfinite(v)]
            row[f"{m}_mean"] = float(v.mean()) if v.size else float("nan")
            row[f"{m}_std"] = float(v.std(ddof=0)) if v.size else float("nan")
        for m in MEAN_METRICS:
            used = [c for c in seeds if _finite([c[m]])]
            row[f"{m}_seeds"], row[f"{m}_episodes"] = len(used), sum(c[f"{m}_n"] for c in used)
        if any("results_versions" in c for c in seeds):
            row["results_versions"] = _union([c.get("results_versions", "") for c in seeds])
        out.append(row)
    return out


def _paper_columns(cell: PaperCell | None) -> Row:
    if cell is None:
        return {"paper_success_pct": None, "paper_crash_pct": None, "paper_drift_m": None, "paper_drift_pm_m": None}
    return {"paper_success_pct": cell.success_pct, "paper_crash_pct": cell.crash_pct, "paper_drift_m": cell.drift_m,
            "paper_drift_pm_m": cell.drift_pm_m}


def _table(rows: Sequence[Row], name: str, attacks: Sequence[str], methods: Sequence[str],
           scenario: dict[str, str], scenario_label: str | None = None) -> list[Row]:
    """Rows of ``attacks`` × ``methods`` (attack-major), each method from its training ``scenario``; a cell flown
    with another defence than its run's own (a ``defence`` column) is the method ``<method>+<defence>``."""
    rows = [with_defence(r) for r in rows if not beyond_paper(r)]
    wanted = [r for r in rows if r["attack"] in attacks and r["method"] in methods
              and r["train_scenario"] == scenario[r["method"]]]
    summary = {(s["attack"], s["method"]): s for s in summarize_cells(cell_metrics(wanted))}
    table = []
    for attack in attacks:
        for method in methods:
            s = summary.get((attack, method))
            if s is None:
                continue
            paper = paper_cell(method, attack, name, scenario_label)
            table.append({"table": name, "attack": attack, "method": method, "label": method_label(method),
                          "train_scenario": s["train_scenario"], "seeds": s["seeds"], "episodes": s["episodes"],
                          **{k: v for k, v in s.items() if k.endswith(("_mean", "_std", "_seeds", "_episodes"))},
                          **{k: s[k] for k in ("results_versions",) if k in s}, **_paper_columns(paper)})
    return table


def attack_table(rows: Sequence[Row], name: str, attacks: Sequence[str], methods: Sequence[str],
                 scenario: str | Mapping[str, str] = "attack-mix") -> list[Row]:
    """A table of ``attacks`` × ``methods`` (attack-major) as Table 2's, every method trained on ``scenario`` (or
    each on its own: method -> scenario); the paper's columns are empty unless ``name`` is one of the paper's
    tables."""
    scenarios = dict.fromkeys(methods, scenario) if isinstance(scenario, str) else {m: scenario[m] for m in methods}
    return _table(rows, name, attacks, methods, scenarios)


def beyond_paper(row: Row) -> bool:
    """Whether a record row is of a robustness cell (:data:`BEYOND_PAPER_KEYS`), which the paper's tables leave out."""
    return any(row.get(k) not in (None, "", False) for k in BEYOND_PAPER_KEYS)


def method_label(method: str) -> str:
    """The report name of a method (``<method>+<defence>`` for a reference defence)."""
    return METHOD_LABELS.get(method) or REFERENCE_LABELS[method]


def with_defence(row: Row) -> Row:
    """A record row flown with another defence than its run's own (a ``defence`` column) as the method
    ``<method>+<defence>``; other rows unchanged."""
    defence = row.get("defence")
    if defence in (None, "", "own"):
        return row
    return {**row, "method": f"{row['method']}+{defence}"}


MONITOR_ABLATION: tuple[tuple[str, str], ...] = (("gated", "asgard-student"), ("residual", "asgard-student/residual"),
                                                 ("direct", "asgard-student/direct"))
"""The monitor-form ablation's rows: form (``asgard.methods.teacher.MONITOR_FORMS``) → the deployed student's
method name (the default form's is ASGARD itself)."""


def monitor_ablation(rows: Sequence[Row]) -> list[Row]:
    """The monitor-form ablation (issue 18): the deployed ASGARD student of each form trained on attack-mix under
    none and Table 2's attacks, and trained on pitch-only and gain-only under their unseen attacks; each row has a
    ``form`` column, scenario-major then attack, form.

    The forms are compared on the same training seeds: per scenario, the default form's rows keep only the seeds
    that another form has cells of (its other seeds are Table 2's and the zero-shot tables' own), so a seed-0
    ablation sits beside the default's seed 0, not beside its mean over more seeds."""
    methods = [m for _, m in MONITOR_ABLATION]
    form = {m: f for f, m in MONITOR_ABLATION}
    default = methods[0]
    out = []
    for scenario, attacks in (("attack-mix", ("none", *ATTACKS)), *ZERO_SHOT_ATTACKS.items()):
        mine = [r for r in rows if r["method"] in methods and r["train_scenario"] == scenario]
        paired = {r["train_seed"] for r in mine if r["method"] != default}
        mine = [r for r in mine if r["method"] != default or r["train_seed"] in paired]
        table = _table(mine, f"monitor-ablation ({scenario})", attacks, methods, dict.fromkeys(methods, scenario))
        out += [{**r, "form": form[r["method"]]} for r in table]
    return out


XY_ABLATION: tuple[str, ...] = tuple(f"{m}{v}" for m in ("asgard-student", "asgard-teacher", "armor-student",
                                                          "armor-teacher", "baseline-rl") for v in ("", "/absxy"))
"""The observation ablation's rows: each teacher-student method as Table 2 has it (x, y hidden, the default), then
with the absolute x, y shown (``TaskConfig.observe_xy=True``)."""


def xy_ablation(rows: Sequence[Row]) -> list[Row]:
    """The observation ablation (issue 18): Baseline-RL and the teachers and students of ASGARD and ARMOR trained
    on attack-mix with the absolute x, y hidden (Table 2's runs, the default) and shown, under none and Table 2's
    attacks; an ``observe_xy`` column."""
    table = _table(rows, "xy-ablation", ("none", *ATTACKS), XY_ABLATION, dict.fromkeys(XY_ABLATION, "attack-mix"))
    return [{**r, "observe_xy": r["method"].endswith("/absxy")} for r in table]


def table2(rows: Sequence[Row]) -> list[Row]:
    """Table 2: attacks none, pitch, roll, thrust, gain, all; every method trained on attack-mix (scripted: none;
    the :data:`~asgard.experiments.presets.BASELINES` on their own scenario)."""
    scenario = {m: "none" if m == "scripted" else BASELINES.get(m, "attack-mix") for m in TABLE2_METHODS}
    return _table(rows, "table2", ("none", *ATTACKS), TABLE2_METHODS, scenario)


def zero_shot(rows: Sequence[Row], scenario: str) -> list[Row]:
    """A zero-shot table: the students trained on ``scenario`` (pitch-only or gain-only) under its unseen attacks."""
    if scenario not in ZERO_SHOT_ATTACKS:
        raise ConfigError(f"zero_shot scenario={scenario!r} is unknown; allowed: {list(ZERO_SHOT_ATTACKS)}")
    return _table(rows, "zero-shot", ZERO_SHOT_ATTACKS[scenario], STUDENTS, dict.fromkeys(STUDENTS, scenario),
                  scenario)


def stealthy(rows: Sequence[Row]) -> list[Row]:
    """The stealthy table: the students trained on attack-mix under roll-ramp and roll-step, and the
    :data:`~asgard.experiments.presets.BASELINES` (on their own scenario) where they were flown."""
    return _table(rows, "stealthy", STEALTHY, (*BASELINES, *STUDENTS), {**BASELINES, **dict.fromkeys(STUDENTS,
                                                                                                     "attack-mix")})


def write_table_csv(table: Sequence[Row], path: Path) -> None:
    """Write a table (list of dicts with the same keys) as CSV; None and NaN are written as empty fields."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        if not table:
            return
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        for row in table:
            w.writerow({k: "" if v is None or (isinstance(v, float) and math.isnan(v)) else v for k, v in row.items()})


def _pct(mean: float, std: float, seeds: int) -> str:
    if not math.isfinite(mean):
        return "—"
    return f"{100 * mean:.0f} ± {100 * std:.0f} %" if seeds > 1 else f"{100 * mean:.0f} %"


def _metres(mean: float, std: float, seeds: int, digits: int = 3) -> str:
    if not math.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f} ± {std:.{digits}f}" if seeds > 1 else f"{mean:.{digits}f}"


def _mean_metric(row: Row, metric: str, digits: int = 3) -> str:
    """A mean metric's cell: mean ± std over the seeds it rests on, and how many where fewer than the row's."""
    k, e = row[f"{metric}_seeds"], row[f"{metric}_episodes"]
    text = _metres(row[f"{metric}_mean"], row[f"{metric}_std"], k, digits)
    if not k:
        return text
    if k < row["seeds"]:
        return f"{text} [{k} of {row['seeds']} seeds, {e} episodes]"
    return f"{text} [{e} of {row['episodes']} episodes]" if e < row["episodes"] else text


def _label(row: Row) -> str:
    """The method's name, marked where the row rests on results of another code version than this one's."""
    versions = row.get("results_versions")
    if versions is None or versions == str(RESULTS_VERSION):
        return row["label"]
    other = [v for v in versions.split("+") if v != str(RESULTS_VERSION)]
    return f"{row['label']} ⚠ STALE: results version {', '.join(other)}"


def _crash_kinds(row: Row) -> str:
    kinds = [f"{k} {100 * row[f'crash_{k}_mean']:.0f} %" for k in CRASH_KINDS[1:] if row[f"crash_{k}_mean"] > 0]
    return ", ".join(kinds) if kinds else "—"


def markdown_table(table: Sequence[Row], success_radius_m: float) -> str:
    """A table as markdown: ours (mean ± std over seeds) with the paper's number in brackets where it has one.

    The paper's success rate (5 m radius) stands beside our 5 m success; our own radius is ``success_radius_m``.
    A mean metric that rests on fewer seeds or episodes than the row says how many in brackets; a row resting on
    another results version than this code's is marked ``⚠ STALE`` with that version.
    """
    head = ["Attack", "Method", "Seeds × episodes", f"Success ≤{success_radius_m:g} m", "Success ≤5 m (paper)",
            "Crash (paper)", "Crash kinds", "Drift under attack, m (paper)", "Restore ratio", "Pass-through error",
            "Return"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in table:
        n = r["seeds"]
        s5 = _pct(r["success_5m_mean"], r["success_5m_std"], n)
        crash = _pct(r["crash_mean"], r["crash_std"], n)
        drift = _mean_metric(r, "drift_attack_m")
        if r["paper_success_pct"] is not None:
            s5 += f" (paper {r['paper_success_pct']:.0f} %)"
            crash += f" (paper {r['paper_crash_pct']:.0f} %)"
            drift += f" (paper {r['paper_drift_m']:.3f} ± {r['paper_drift_pm_m']:.3f})"
        cells = [r["attack"], _label(r), f"{n} × {r['episodes'] // max(n, 1)}",
                 _pct(r["success_mean"], r["success_std"], n), s5, crash, _crash_kinds(r), drift,
                 _mean_metric(r, "restore_ratio"), _mean_metric(r, "passthrough_err"),
                 _mean_metric(r, "episode_return", digits=0)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
