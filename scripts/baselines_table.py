"""Print docs/baselines.md's summary table from a reproduction report's CSVs.

    python scripts/baselines_table.py results/reproduce/paper

One row per method of the report's Table 2 (and its stealthy table, for the roll-ramp / roll-step columns):
% success within 0.5 m / within 5 m / crashes, the mean over training seeds, rounded to whole percent. The
teachers and the reference-defence rows are left out (docs/baselines.md compares deployed controllers).
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

ATTACKS = ("none", "pitch", "roll", "thrust", "gain", "all", "roll-ramp", "roll-step")
SKIP = ("asgard-teacher", "armor-teacher", "asgard-student+recompute")


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open())) if path.exists() else []


def _pct(x: str) -> str:
    return f"{100 * float(x):.0f}"


def table(report: Path) -> str:
    rows = _rows(report / "table2.csv") + _rows(report / "stealthy.csv")
    if not rows:
        raise SystemExit(f"report={report}: no table2.csv or stealthy.csv there")
    cells: dict[str, dict[str, str]] = {}
    seeds: dict[str, dict[str, str]] = {}
    for r in rows:
        if r["method"] in SKIP or r["attack"] not in ATTACKS:
            continue
        cells.setdefault(r["label"], {})[r["attack"]] = (
            f"{_pct(r['success_mean'])} / {_pct(r['success_5m_mean'])} / {_pct(r['crash_mean'])}")
        seeds.setdefault(r["label"], {})[r["table"]] = r["seeds"]
    out = ["| method | seeds | " + " | ".join(ATTACKS) + " |", "|---|---|" + "---|" * len(ATTACKS)]
    for label, by_attack in cells.items():
        n = seeds[label]
        n_seeds = n.get("table2", "—") + (f" (stealthy {n['stealthy']})" if n.get("stealthy", n.get("table2"))
                                          != n.get("table2") else "")
        out.append(f"| {label} | {n_seeds} | "
                   + " | ".join(by_attack.get(a, "—") for a in ATTACKS) + " |")
    return "\n".join(out)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    print(table(Path(sys.argv[1])))
