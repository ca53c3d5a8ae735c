"""The reproduction report: every table and figure of a plan rebuilt from its files, beside the paper's numbers.

:func:`write_report` reads the plan's cell CSVs that exist (missing cells are left out), writes the tables as CSV
and markdown, draws the figures, copies the records into ``<out_dir>/records/`` (so the folder stands alone) and
writes ``report.md``. It states numbers only; the captions say how each was computed. Its header states the code
version that wrote it and the versions of the runs, cells and flights it was built from (``provenance.json``
lists each); results of another version than this code's (reused with ``--allow-stale``) get a loud section of
their own and mark the table rows resting on them (:mod:`asgard.experiments.versions`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from asgard.experiments.cells import read_cells
from asgard.experiments.figures import FIG4_CSV, FIG4_PNG, FIG5_CSV, FIG5_PNG, fig3, fig4, fig5
from asgard.experiments.paper_numbers import FIG3, FIG5
from asgard.experiments.presets import ZERO_SHOT, Plan, Scale
from asgard.experiments.records import copy_records, imported
from asgard.experiments.robustness import robustness_section
from asgard.experiments.tables import (
    markdown_table,
    monitor_ablation,
    stealthy,
    table2,
    write_table_csv,
    xy_ablation,
    zero_shot,
)
from asgard.experiments.versions import Made, cell_versions, describe_stale, in_root, stale
from asgard.provenance import PROVENANCE_KEY, RESULTS_VERSION, current, describe_version
from asgard.tasks import TaskConfig
from asgard.utils.config import to_plain

__all__ = ["write_report"]

Row = dict[str, Any]


def _sci(x: float | None) -> str:
    """``3.0e5`` style, or ``—``."""
    if x is None or not math.isfinite(x):
        return "—"
    mantissa, exponent = f"{x:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _num(x: Any, fmt: str) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _header(plan: Plan, root: Path, cells: Sequence[Path], made: Sequence[Made], radius_m: float) -> list[str]:
    s = plan.scale
    done_runs = sum(j.done(root) for j in plan.train)
    log = imported(root)
    imported_runs = sum(j.done(root) and j.run_dir(root).name in log["runs"] for j in plan.train)
    imported_cells = sum(p.name in log["cells"] for p in cells)
    todo = set(plan.todo(root))
    spared = sum(not j.done(root) and j not in todo for j in plan.train)
    notes = [f"{imported_runs} of them imported from records, curves only" if imported_runs else "",
             f"{spared} more not needed: every cell that flies them has records" if spared else ""]
    note = "; ".join(n for n in notes if n)
    cells_note = f" ({imported_cells} imported from the records of an earlier invocation)" if imported_cells else ""
    return [
        f"# ASGARD reproduction report: preset `{s.name}`",
        "",
        *_provenance_lines(made),
        f"- Training budgets: {s.nominal_timesteps:,} timesteps nominal (Fig. 3a), {s.attack_timesteps:,} under "
        f"attacks, {s.student_timesteps:,} per student under attacks and {s.nominal_student_timesteps:,} per nominal "
        "student (env steps over all envs)" + _zeroshot_budget(s),
        f"- Seeds: {s.seeds} per method; episodes: {s.episodes} per evaluation cell (evaluation seed {s.eval_seed}); "
        f"Fig. 4 flights: {s.flights} per method",
        f"- Experiments: {', '.join(plan.experiments)}",
        f"- Training runs finished: {done_runs} of {len(plan.train)}{f' ({note})' if note else ''}; evaluation cells "
        f"with records: {len(cells)} of {len(plan.evals)}{cells_note}",
        "",
        f"Ours: mean ± std over training seeds (ddof=0; no ± with one seed); the paper's number in brackets. "
        f"Success ≤{radius_m:g} m: the final waypoint reached within our success radius, no crash, before the time "
        "limit; success ≤5 m: came within the paper's ε = 5 m of the final waypoint before any crash or the time "
        "limit. Drift under attack: mean distance to the mission path over the attacked steps, m. Restore ratio: "
        "sum |executed − clean| / sum |received − clean| over attacked steps (1: no defence, 0: full restoration). "
        "Crash kinds: share of episodes per kind, where nonzero. ARMOR and ASGARD are the deployed students. "
        "ASGARD + recompute flies the ASGARD student with the reference defence executed = clip(pi(l_t)) in place "
        "of its monitor: under the paper's threat model the monitor reads the latent the policy reads, so this "
        "trivial rule is the upper bound of any monitor, and where ASGARD matches it the learned monitor adds "
        "nothing the rule does not (docs/threat-models.md). Baseline-RL + clip flies Baseline-RL with executed = "
        "clip(received, -1, 1), the policy's own action box, the one rule that needs nothing but the received "
        "command (allowed under every threat model): a learned defence adds something only where it beats it.",
        "",
    ]


def _zeroshot_budget(s: Scale) -> str:
    """The zero-shot runs' budgets where they differ from the attack budgets (a smaller preset's say-so)."""
    zs, zss = s.budgets(ZERO_SHOT["zeroshot-pitch"][0])
    if (zs, zss) == (s.attack_timesteps, s.student_timesteps):
        return ""
    return (f"; the zero-shot teachers {zs:,} and their students {zss:,}, smaller than Table 2's to fit the preset's "
            "time, so the zero-shot tables are not converged")


def _provenance_lines(made: Sequence[Made]) -> list[str]:
    """The header lines: the code that writes the report, and the versions of what it was built from."""
    now = current()
    parts = []
    for v in sorted({m.provenance.results_version for m in made}):
        mine = [m for m in made if m.provenance.results_version == v]
        counts = ", ".join(f"{sum(m.kind == k for m in mine)} {k}" for k in ("runs", "cells", "flights"))
        counts += f", {n} attack files" if (n := sum(m.kind == "attacks" for m in mine)) else ""
        parts.append(f"{describe_version(v)}, commit(s) {', '.join(sorted({m.provenance.short for m in mine}))}: "
                     f"{counts}")
    hosts = []
    for host in sorted({m.provenance.machine for m in made}, key=lambda h: (h is None, h or "")):
        counts = _kind_counts([m for m in made if m.provenance.machine == host])
        hosts.append(f"{host}: {counts}" if host else f"not recorded (made before asgard recorded machines): {counts}")
    return [f"- Code: written by asgard of {describe_version(RESULTS_VERSION)} (asgard.provenance.RESULTS_VERSION), "
            f"commit {now.short}",
            f"- Built from: {'; '.join(parts) if parts else 'no runs, cells or flights yet'} (each in "
            "[provenance.json](provenance.json))",
            *([f"- Machines (CPU, torch; the same code and seed train another run on another CPU, "
               f"asgard.provenance): {'; '.join(hosts)}"] if hosts else [])]


def _kind_counts(made: Sequence[Made]) -> str:
    """``<n> runs, <n> cells, ...``: how many of ``made`` are of each kind, the kinds with none left out."""
    return ", ".join(f"{n} {k}" for k in ("runs", "cells", "flights", "attacks")
                     if (n := sum(m.kind == k for m in made)))


def _stale_section(bad: Sequence[Made], via_runs: Sequence[str]) -> list[str]:
    """The loud section on results of another code version, or nothing when there are none."""
    if not bad and not via_runs:
        return []
    kinds = _kind_counts(bad)
    made = f"{kinds} were made by another results version (reused with `--allow-stale`)" if bad else ""
    flown = f"{len(via_runs)} cells or flights were flown by this code from stale runs" if via_runs else ""
    lines = [f"## ⚠ STALE RESULTS: not made by this code's results version {RESULTS_VERSION}", "",
             f"This report mixes code versions: {'; '.join(t for t in (made, flown) if t)}. Table rows resting on "
             "any of them are marked ⚠ STALE with the version; the figures draw them too.",
             "", *(f"- {line}" for line in describe_stale(bad)), "", "<details><summary>Every stale result</summary>",
             ""]
    lines += [f"- {m.kind[:-1]} `{m.name}`: results version {m.provenance.results_version}, commit "
              f"{m.provenance.short}" for m in sorted(bad, key=lambda m: (m.kind, m.name))]
    lines += [f"- `{name}`: flies a stale run" for name in sorted(via_runs)]
    return [*lines, "", "</details>", ""]


def _table_sections(rows: Sequence[Row], out_dir: Path, radius_m: float) -> list[str]:
    specs = [
        ("Table 2: action attacks (trained on attack-mix)", table2(rows), "table2.csv",
         "Every learned method trained on attack-mix; the scripted controller is the reference; `none` is no attack."),
        ("Zero-shot: trained on pitch only", zero_shot(rows, "pitch-only"), "zeroshot_pitch.csv",
         "Students trained on the pitch attack only, under attacks not seen in training."),
        ("Zero-shot: trained on gain only", zero_shot(rows, "gain-only"), "zeroshot_gain.csv",
         "Students trained on the gain attack only, under attacks not seen in training."),
        ("Stealthy attacks", stealthy(rows), "stealthy.csv",
         "Students trained on attack-mix under the ramp and step roll profiles; the paper gives one row per method "
         "for both profiles, shown beside each."),
    ]
    ablation = monitor_ablation(rows)
    for scenario, stem in (("attack-mix", "mix"), ("pitch-only", "pitch"), ("gain-only", "gain")):
        part = [r for r in ablation if r["train_scenario"] == scenario and r["form"] != "gated"]
        if part:  # only when the ablation's own runs exist; the gated rows are the paper experiments'
            specs.append((f"Monitor-form ablation: trained on {scenario}",
                          [r for r in ablation if r["train_scenario"] == scenario], f"monitor_ablation_{stem}.csv",
                          "The deployed ASGARD student with each monitor form (`asgard.methods.teacher.MONITOR_FORMS`: "
                          "ASGARD's own is the gated one; residual is the paper's; direct outputs the action), "
                          "the same budgets, missions and attacks"
                          + (" (the training scenario's unseen ones)" if scenario != "attack-mix" else "")
                          + ", over the training seeds every form has (the gated form's other seeds are in the "
                          "tables above)."))
    observation = xy_ablation(rows)
    if any(r["observe_xy"] for r in observation):  # only when the ablation's own runs exist
        specs.append(("Observation ablation: absolute x, y shown or hidden", observation, "xy_ablation.csv",
                      "Baseline-RL and the teachers and deployed students of ASGARD and ARMOR trained on attack-mix "
                      "with the drone's absolute horizontal position hidden from the observation (Table 2's runs: "
                      "`TaskConfig.observe_xy=False`, the default; the target relative to the drone and the altitude "
                      "remain) and with it shown (`observe_xy=True`, the default of results made before "
                      "2026-12-17), the same budgets, missions and attacks."))
    lines: list[str] = []
    for title, table, name, caption in specs:
        if not table:
            continue
        write_table_csv(table, out_dir / name)
        lines += [f"## {title}", "", caption, "", markdown_table(table, radius_m), f"CSV: [{name}]({name})", ""]
    return lines


def _fig3_section(curves: Sequence[Row], out_dir: Path) -> list[str]:
    if not curves:
        return []
    lines = ["## Fig. 3: training curves", ""]
    for png in dict.fromkeys(r["png"] for r in curves):
        lines += [f"![{png}]({png})", ""]
    lines += ["Plateau: mean episodic return over the last 10 % of each seed's curve (mean ± std over seeds); steps "
              "to 90 %: first timestep where the mean curve reaches 90 % of its plateau, with each logged return "
              "at the iteration its episodes ended (as plotted) and, beside it, halfway through them (timesteps − "
              "envs × episode length / 2): an episode is flown by the policies of its whole span, and 64 envs "
              "flying missions of 4 800-9 000 control steps span 3-6e5 steps, so a return logged at its end "
              "was earned by policies up to that much older (asgard.report.curves.ALIGNMENTS).",
              "",
              "| Panel | Curve | Seeds | Plateau (ours) | Steps to 90 % (ours) | Mid-episode | Curve ends at, "
              "steps | Paper |", "|---|---|---|---|---|---|---|---|"]
    from_csv = sorted({os.path.relpath(r["from_csv"], out_dir) for r in curves if r.get("from_csv")})
    if from_csv:
        lines[-3:-3] = [f"Curves marked † are read from an earlier report's curve CSV ({', '.join(from_csv)}): none of "
                        "their runs is in this report's root, and the records they were imported from lack the runs' "
                        "metrics (reports made before 2026-12-17 lost their `records/runs/` to the project's "
                        ".gitignore), so they have no mid-episode column.", ""]
    for r in curves:
        paper = FIG3.get(r["figure"], {}).get(r["method"])
        mark = " †" if r.get("from_csv") else ""
        lines.append(f"| {r['figure']} | {r['label']}{mark} | {r['seeds']} "
                     f"| {r['plateau_mean']:.0f} ± {r['plateau_std']:.0f} "
                     f"| {_sci(r['timesteps_to_90pct'])} | {_sci(r.get('timesteps_to_90pct_by_mid'))} "
                     f"| {_sci(r['timesteps_end'])} | {paper.text if paper else '—'} |")
    return [*lines, ""]


def _fig4_section(flights: Sequence[Row]) -> list[str]:
    if not flights:
        return []
    lines = ["## Fig. 4: trajectories under attack", "", f"![Fig. 4]({FIG4_PNG})", "",
             "Top-down view: mission path dashed, flown path orange, attacked steps red.", "",
             "Outcome: at our 0.5 m success radius; within 5 m: the paper's success (closest approach to the final "
             "waypoint while it was the target, before any crash).", "",
             "| Method | Flight seed | Outcome | Within 5 m (closest, m) | Drift under attack, m | Drift overall, m "
             "| Paper's outcome |",
             "|---|---|---|---|---|---|---|"]
    for r in flights:
        five = "—" if r.get("success_5m") is None else \
            f"{'yes' if r['success_5m'] else 'no'} ({_num(r.get('closest_final_m'), '.2f')})"
        lines.append(f"| {r['label']} | {r['flight_seed']} | {r['outcome']} | {five} "
                     f"| {_num(r['drift_attack_m'], '.3f')} | {_num(r['drift_all_m'], '.3f')} "
                     f"| {r['paper_outcome'] or '—'} |")
    return [*lines, "", f"CSV: [{FIG4_CSV}]({FIG4_CSV})", ""]


def _fig5_section(means: Sequence[Row]) -> list[str]:
    if not means:
        return []
    lines = ["## Fig. 5: attitude error under the thrust attack", "", f"![Fig. 5]({FIG5_PNG})", "",
             "Mean roll and pitch error per second since the attack began, band ±1 std over episodes and seeds. "
             "Largest |mean| over the attack:", "",
             "| Method | Seeds | Max abs mean roll error, deg | Max abs mean pitch error, deg | Paper |",
             "|---|---|---|---|---|"]
    for m in dict.fromkeys(r["method"] for r in means):
        mine = [r for r in means if r["method"] == m]
        roll = max(abs(r["roll_mean_deg"]) for r in mine)
        pitch = max(abs(r["pitch_mean_deg"]) for r in mine)
        paper = FIG5.get(m)
        lines.append(f"| {mine[0]['label']} | {max(r['seeds'] for r in mine)} | {roll:.1f} | {pitch:.1f} "
                     f"| {paper[1] if paper else '—'} |")
    return [*lines, "", f"CSV: [{FIG5_CSV}]({FIG5_CSV})", ""]


def _timings_section(timings: Mapping[str, float] | None) -> list[str]:
    if not timings:
        return []
    lines = ["## Timings", "", "| Phase | Time, h:mm:ss | s |", "|---|---|---|"]
    lines += [f"| {phase} | {_hms(float(s))} | {float(s):.0f} |" for phase, s in timings.items()]
    return [*lines, ""]


def write_report(plan: Plan, root: Path, out_dir: Path, timings: Mapping[str, float] | None = None) -> Path:
    """Build every table and figure of ``plan`` from the files under ``root`` and write ``out_dir/report.md``.

    Args:
        plan: the reproduction plan (its evals, flights and training runs are looked up under ``root``).
        root: the reproduction's folder (``runs/``, ``evals/``, ``flights/``).
        out_dir: the report folder: report.md, table CSVs, figure PNGs and CSVs, ``records/``.
        timings: wall time per phase, s (a section is written when given).

    Returns:
        The path of ``report.md``.
    """
    root, out_dir = Path(root), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    done = [j for j in plan.evals if j.done(root)]
    cells = [j.path(root) for j in done]
    flights = [j.path(root) for j in plan.flights if j.done(root)]
    copy_records(plan.train, cells, flights, root, out_dir / "records",
                 [j.path(root) for j in plan.searches if j.done(root)])
    versions = {j: cell_versions(j, root) for j in [*done, *(j for j in plan.flights if j.done(root))]}
    rows = [{**r, "results_versions": "+".join(map(str, sorted(versions[j])))} for j in done
            for r in read_cells([j.path(root)])]
    made = in_root(plan, root)
    bad = stale(made)
    stale_names = {m.name for m in bad}
    via_runs = [j.path(root).name for j, v in versions.items() if v != {RESULTS_VERSION}
                and j.path(root).name not in stale_names]
    (out_dir / "provenance.json").write_text(json.dumps(
        {"report": {PROVENANCE_KEY: to_plain(current())},
         "built_from": [{"kind": m.kind, "name": m.name, PROVENANCE_KEY: to_plain(m.provenance)} for m in made],
         "stale": sorted(stale_names | set(via_runs))}, indent=1))
    radius_m = TaskConfig().success_radius_m
    lines = _header(plan, root, cells, made, radius_m)
    lines += _stale_section(bad, via_runs)
    lines += _table_sections(rows, out_dir, radius_m)
    earlier = [Path(src).parent for src in imported(root)["sources"]]  # the reports whose records were imported
    lines += _fig3_section(fig3(plan, root, out_dir, earlier), out_dir)
    lines += _fig4_section(fig4(plan, root, out_dir))
    lines += _fig5_section(fig5(cells, out_dir))
    lines += robustness_section(plan, root, rows, out_dir, radius_m)
    lines += _timings_section(timings)
    lines += ["## Records", "", f"The {len(cells)} cell CSVs (with their attitude and detection traces and worker "
              "times), the flights, the adaptive attacker's attack files and the finished runs' training curves are "
              "copied into [records/](records/); `asgard reproduce --records` reuses them.", ""]
    path = out_dir / "report.md"
    path.write_text("\n".join(lines))
    return path
