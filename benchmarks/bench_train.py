"""Training throughput: env steps per second including PPO updates, 64 envs, one torch thread.

Prints a table, then as its last line one JSON object, e.g. {"baseline_rl_train_steps_per_s_n64": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from asgard.methods import METHODS, preset, train  # noqa: E402


def measure(method: str, iterations: int, num_envs: int) -> dict[str, float]:
    """Train ``iterations`` PPO iterations; steps/s over all but the first (warm-up) iteration."""
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = preset(method, "attack-mix", seed=0, out_dir=tmp, num_envs=num_envs, progress=False, tensorboard=False,
                     checkpoint_every=0)
        steps = iterations * cfg.ppo.n_steps * num_envs
        cfg = replace(cfg, run=replace(cfg.run, total_timesteps=steps))
        t0 = time.perf_counter()
        run_dir = train(cfg)
        wall = time.perf_counter() - t0
        with open(Path(run_dir) / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    per_iter = cfg.ppo.n_steps * num_envs
    timed = [float(r["train/collect_s"]) + float(r["train/update_s"]) for r in rows[1:]]
    collect = sum(float(r["train/collect_s"]) for r in rows[1:])
    return {"steps_per_s": per_iter * len(timed) / sum(timed), "collect_share": collect / sum(timed), "wall_s": wall}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--iterations", type=int, default=8, help="PPO iterations per method")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--method", action="append", choices=METHODS, help="only these methods (repeatable)")
    args = parser.parse_args()
    figures = {}
    print(f"{'method':>16} {'env steps/s':>12} {'collect share':>14}")
    for method in args.method or METHODS:
        res = measure(method, args.iterations, args.num_envs)
        figures[f"{method.replace('-', '_')}_train_steps_per_s_n{args.num_envs}"] = round(res["steps_per_s"])
        print(f"{method:>16} {res['steps_per_s']:>12,.0f} {res['collect_share']:>14.2f}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
