"""Distillation throughput: env steps per second of the ASGARD and ARMOR students, collection and updates, 64 envs.

A tiny teacher of each kind is trained in the benchmark itself (two PPO iterations of 8 envs x 32 steps: the
timing does not depend on how good it is), then each student is distilled with its method's default
:class:`~asgard.algos.distill.DistillConfig` (rollout length, epochs, minibatches) under the teacher's attack
mix, one torch thread. The figure is env steps per second over all but the first (warm-up) iteration, from the
runner's ``train/collect_s`` + ``train/update_s`` columns of ``metrics.csv``.

Prints a table, then as its last line one JSON object, e.g. {"distill_env_steps_per_s_asgard_n64": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import torch  # noqa: E402

from asgard.methods import armor_teacher, asgard_teacher, train  # noqa: E402
from asgard.methods.student import student_preset, train_student  # noqa: E402

TEACHERS = {"asgard": ("asgard-teacher", asgard_teacher, "asgard-student"),
            "armor": ("armor-teacher", armor_teacher, "armor-student")}


def tiny_teacher(factory, out_dir: Path) -> Path:
    """A teacher trained for two tiny PPO iterations (seconds)."""
    cfg = factory(seed=0, timesteps=8 * 32 * 2, num_envs=8, out_dir=str(out_dir), progress=False, tensorboard=False,
                  save_git=False)
    return train(replace(cfg, ppo=replace(cfg.ppo, n_steps=32, num_minibatches=2, n_epochs=1)))


def measure(kind: str, iterations: int, num_envs: int, tmp: Path) -> dict[str, float]:
    """Distil ``iterations`` iterations of the ``kind`` student; env steps/s over all but the first."""
    _, factory, method = TEACHERS[kind]
    teacher = tiny_teacher(factory, tmp / kind)
    cfg = student_preset(method, teacher, num_envs=num_envs, out_dir=str(tmp / kind), progress=False,
                         tensorboard=False, save_git=False, checkpoint_every=0)
    per_iter = cfg.distill.n_steps * num_envs
    cfg = replace(cfg, run=replace(cfg.run, total_timesteps=per_iter * iterations))
    run_dir = train_student(cfg)
    with open(Path(run_dir) / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))[1:]
    collect = sum(float(r["train/collect_s"]) for r in rows)
    update = sum(float(r["train/update_s"]) for r in rows)
    return {"steps_per_s": per_iter * len(rows) / (collect + update), "collect_share": collect / (collect + update),
            "n_steps": cfg.distill.n_steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=6, help="distillation iterations per student")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--student", action="append", choices=list(TEACHERS), help="only these (repeatable)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    figures: dict[str, float] = {}
    print(f"{'student':>8} {'rollout steps':>13} {'env steps/s':>12} {'collect share':>14}")
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.student or list(TEACHERS):
            res = measure(kind, args.iterations, args.num_envs, Path(tmp))
            figures[f"distill_env_steps_per_s_{kind}_n{args.num_envs}"] = round(res["steps_per_s"])
            print(f"{kind:>8} {res['n_steps']:>13} {res['steps_per_s']:>12,.0f} {res['collect_share']:>14.2f}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
