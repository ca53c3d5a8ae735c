"""Evaluation cells flown one by one against the same cells flown as one batch (``asgard.eval.evaluate_cells``).

A reproduction's cells of one run differ only in their attack; the sweep flies up to eight of them as one batch
(:class:`asgard.experiments.sweep.CellGroup`), with every cell's records bit-identical to flying it alone (tested
in tests/test_batch_invariance.py). This times both ways for the deployed ASGARD student and Baseline-RL
(random seeded weights, as in bench_eval.py): ``--cells`` cells of ``--drones`` missions each, under Table 1's
presets in turn, at most ``--steps`` control steps, one torch thread. Figures: seconds for the cells one by one,
seconds as one batch, and their ratio (the speed-up), each controller measured back to back in one run.

Prints a table, then as its last line one JSON object, e.g. {"eval_cells_speedup_student_x8_n32": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from asgard.envs import EnvConfig  # noqa: E402
from asgard.eval import evaluate, evaluate_cells  # noqa: E402
from asgard.experiments.cells import attack_env  # noqa: E402
from bench_eval import baseline, student  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

ATTACKS = ("none", "pitch", "roll", "thrust", "gain", "all", "roll-ramp", "roll-step")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cells", type=int, default=8, choices=range(1, len(ATTACKS) + 1))
    parser.add_argument("--drones", type=int, default=32, help="missions per cell")
    parser.add_argument("--steps", type=int, default=300, help="control steps per cell at most")
    args = parser.parse_args()
    torch.set_num_threads(1)
    configs = [attack_env(EnvConfig(), a) for a in ATTACKS[: args.cells]]
    figures: dict[str, float] = {}
    tag = f"x{args.cells}_n{args.drones}"
    print(f"{'controller':>12} {'one by one, s':>14} {'one batch, s':>13} {'speed-up':>9}")
    for name, make in (("student", student), ("baseline_rl", baseline)):
        controller = make()
        t0 = time.perf_counter()
        for cfg in configs:
            evaluate(controller, cfg, episodes=args.drones, seed=0, max_steps=args.steps)
        alone = time.perf_counter() - t0
        t0 = time.perf_counter()
        evaluate_cells(controller, configs, episodes=args.drones, seed=0, max_steps=args.steps)
        together = time.perf_counter() - t0
        figures[f"eval_cells_one_by_one_s_{name}_{tag}"] = round(alone, 2)
        figures[f"eval_cells_one_batch_s_{name}_{tag}"] = round(together, 2)
        figures[f"eval_cells_speedup_{name}_{tag}"] = round(alone / together, 2)
        print(f"{name:>12} {alone:>14.2f} {together:>13.2f} {alone / together:>9.2f}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
