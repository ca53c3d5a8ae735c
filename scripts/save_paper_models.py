"""Save the paper-scale seed-0 deployed students and Baseline-RL of a reproduction as pretrained models.

    python scripts/save_paper_models.py --root runs/reproduce/paper [--out models]

The runs are found by the reproduction's own jobs (:func:`asgard.experiments.presets.build_plan` at the ``paper``
scale, seed 0, so the run keys are the ones `asgard reproduce --preset paper` trains); each card's notes hold its
Table 2 cells at seed 0 (success at 0.5 m and within 5 m, crashes, from the reproduction's records), and
``models/README.md`` lists the models with how they were made.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from asgard.deploy.fly import load_controller
from asgard.deploy.pretrained import read_card, save_model
from asgard.experiments.cells import read_cells
from asgard.experiments.presets import ATTACKS, build_plan, get_scale
from asgard.experiments.tables import METHOD_LABELS, table2

MODELS = {"asgard-student": "asgard-student-paper", "armor-student": "armor-student-paper",
          "baseline-rl": "baseline-rl-paper"}
"""Method → model name."""
MADE_BY = "asgard reproduce --preset paper --seeds 1 --only table2 (seed 0; the run of this method)"


def _notes(rows: list[dict], method: str) -> str:
    cells = {r["attack"]: r for r in table2(rows) if r["method"] == method}
    parts = [f"{a}: {100 * c['success_mean']:.0f} / {100 * c['success_5m_mean']:.0f} / {100 * c['crash_mean']:.0f}"
             for a in ("none", *ATTACKS) if (c := cells.get(a))]
    n = next(iter(cells.values()))["episodes"] if cells else 0
    return (f"Table 2 missions (evaluation seed 12345, {n} per attack), % success at 0.5 m / within 5 m / crashes: "
            + "; ".join(parts)) if parts else ""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, required=True, help="the paper reproduction's runs folder")
    parser.add_argument("--out", type=Path, default=Path("models"))
    args = parser.parse_args()
    plan = build_plan(get_scale("paper", seeds=1), ["table2"])
    runs = {j.name: j for j in plan.train if j.name in MODELS and j.seed == 0}
    rows = read_cells([e.path(args.root) for e in plan.evals if e.done(args.root) and e.defence == "own"])
    lines = ["# Pretrained models", "",
             "Small trained controllers, usable by name wherever a run is: `asgard eval NAME`, `asgard fly NAME`, "
             "`asgard export NAME` (the students), `asgard attack search NAME`; `asgard models list` lists them. "
             "Each folder's `model.json` says which run and code version made it. Made by "
             "`python scripts/save_paper_models.py --root <paper reproduction root>` from the runs of "
             f"`{MADE_BY.split(' (')[0]}`.", "",
             "| Model | Method | Training | Parameters | Size | Table 2 at seed 0 |", "|---|---|---|---|---|---|"]
    shown: set[bool] = set()
    for method, name in MODELS.items():
        job = runs[method]
        folder = save_model(job.run_dir(args.root), name, args.out, made_by=MADE_BY, notes=_notes(rows, method))
        c = read_card(folder)
        lines.append(f"| `{name}` | {METHOD_LABELS[method]} | {c.scenario}, {c.timesteps:,} steps, seed {c.seed} "
                     f"| {c.num_parameters:,} | {c.bytes / 1e6:.2f} MB | {c.notes or '—'} |")
        print(f"{name}: {folder} ({c.bytes / 1e6:.2f} MB)")
        shown.add(load_controller(folder)[1].task.observe_xy)
    lines += ["", "Observation: the absolute x, y " + " / ".join("shown" if s else "hidden" for s in sorted(shown))
              + " (`TaskConfig.observe_xy`, read from each model's saved env). The models saved before the default "
              "became hidden (2026-12-17) were trained with x, y shown; they are in the git history."]
    (args.out / "README.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
