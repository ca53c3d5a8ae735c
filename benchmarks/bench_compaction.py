"""The evaluator with and without dropping finished episodes from its batch (``asgard.eval.evaluate.COMPACT_FRACTION``).

A batch of missions lasts as long as its longest flight; without compaction every drone is simulated, and its
controller run, until then, though its record was final when its episode ended. With it, the evaluator keeps only
the drones still flying once they are at most ``COMPACT_FRACTION`` of the batch (records bit-identical, tested in
tests/test_compaction.py). This times both on a pretrained model (default: the committed paper-scale ASGARD
student, so nothing is trained), one torch thread, in two shapes:

* ``cells``: Table 2's six cells (none, pitch, roll, thrust, gain, all) of ``--missions`` missions as one batch,
  flown to the end (:func:`asgard.eval.evaluate_cells`, as the sweep flies a run's cells);
* ``search``: one generation of the adaptive attacker (``--population`` candidates of Table 1's thrust row x
  ``--missions`` search missions, each flight cut 10 s after its window: :func:`asgard.eval.search.search_attack`).

Each shape is timed off, on, on, off (the pairs interleaved against drifting load); figures: the mean seconds of
each, their ratio, and whether the records (cells) or objectives (search) were identical. Prints the load average.
Last line: one JSON object, e.g. {"compaction_speedup_cells_x6_n32": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import asdict  # noqa: E402
from typing import Any  # noqa: E402

import torch  # noqa: E402

from asgard.attacks import TABLE1  # noqa: E402
from asgard.deploy.fly import load_controller  # noqa: E402
from asgard.deploy.pretrained import resolve  # noqa: E402
from asgard.eval import evaluate_cells  # noqa: E402
from asgard.eval.search import SearchConfig, search_attack, search_env  # noqa: E402
from asgard.experiments.cells import attack_env  # noqa: E402

evaluate_module = importlib.import_module("asgard.eval.evaluate")
TABLE2 = ("none", "pitch", "roll", "thrust", "gain", "all")


def _same(x: Any) -> Any:
    """A value made comparable: NaN equals NaN (a record's drift under no attack is NaN)."""
    if isinstance(x, float) and math.isnan(x):
        return "nan"
    if isinstance(x, list | tuple):
        return [_same(v) for v in x]
    if isinstance(x, dict):
        return {k: _same(v) for k, v in x.items()}
    return x


def _timed(fn: Callable[[], Any], fraction: float) -> tuple[float, Any]:
    evaluate_module.COMPACT_FRACTION = fraction
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="asgard-student-paper", help="pretrained model name or run directory")
    parser.add_argument("--missions", type=int, default=32, help="missions per cell / search missions")
    parser.add_argument("--population", type=int, default=16, help="candidates of the search generation")
    parser.add_argument("--shapes", nargs="+", default=["cells", "search"], choices=["cells", "search"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    controller, env_cfg, label = load_controller(resolve(args.model))
    on = evaluate_module.COMPACT_FRACTION
    shapes: dict[str, Callable[[], Any]] = {
        f"cells_x{len(TABLE2)}_n{args.missions}": lambda: [
            [asdict(r) for r in cell] for cell in evaluate_cells(
                controller, [attack_env(env_cfg, a) for a in TABLE2], episodes=args.missions, seed=12345)],
        f"search_p{args.population}_n{args.missions}": lambda: [c.objective for c in search_attack(
            controller, search_env(env_cfg), TABLE1["thrust"],
            SearchConfig(budget=args.population, population=args.population, missions=args.missions)).candidates],
    }
    figures: dict[str, Any] = {"load_average_1min_start": round(os.getloadavg()[0], 2)}
    print(f"{label}; COMPACT_FRACTION {on}; load average {os.getloadavg()[0]:.2f}")
    print(f"{'shape':>22} {'off, s':>8} {'on, s':>8} {'speed-up':>9} {'identical':>10}")
    for tag, fn in shapes.items():
        if tag.split("_")[0] not in args.shapes:
            continue
        times: dict[float, list[float]] = {0.0: [], on: []}
        outs: dict[float, list[Any]] = {0.0: [], on: []}
        for fraction in (0.0, on, on, 0.0):
            seconds, out = _timed(fn, fraction)
            times[fraction].append(seconds)
            outs[fraction].append(_same(out))
        off_s, on_s = sum(times[0.0]) / 2, sum(times[on]) / 2
        same = all(o == outs[0.0][0] for o in outs[0.0] + outs[on])
        figures[f"compaction_off_s_{tag}"] = round(off_s, 1)
        figures[f"compaction_on_s_{tag}"] = round(on_s, 1)
        figures[f"compaction_speedup_{tag}"] = round(off_s / on_s, 2)
        figures[f"compaction_identical_{tag}"] = same
        print(f"{tag:>22} {off_s:>8.1f} {on_s:>8.1f} {off_s / on_s:>9.2f} {same!s:>10}", flush=True)
    evaluate_module.COMPACT_FRACTION = on
    figures["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
