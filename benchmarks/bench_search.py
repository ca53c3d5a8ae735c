"""The adaptive attacker's generations flown candidate by candidate against the same flown as one batch.

``asgard.eval.search.search_attack`` flies each generation's candidates side by side
(:func:`asgard.eval.search.evaluate_windows`), every candidate's records bit-identical to flying it alone (tested in
tests/test_search.py and tests/test_batch_invariance.py). This runs one search against a pretrained model (default:
the committed paper-scale ASGARD student, so nothing is trained) and then flies the same candidates' windows one by
one (:func:`asgard.eval.search.evaluate_window`, the path before batching), one torch thread. Figures: seconds of the
search (batched), seconds of the same candidates one by one, their ratio, and whether both gave the same objectives.

Prints a table, then as its last line one JSON object, e.g. {"search_speedup_b16_p8_n16": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from asgard.attacks import TABLE1  # noqa: E402
from asgard.deploy.fly import load_controller  # noqa: E402
from asgard.deploy.pretrained import resolve  # noqa: E402
from asgard.eval.search import SearchConfig, _score, evaluate_window, search_attack, search_env  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="asgard-student-paper", help="pretrained model name or run directory")
    parser.add_argument("--row", default="thrust", choices=list(TABLE1))
    parser.add_argument("--budget", type=int, default=16)
    parser.add_argument("--population", type=int, default=8)
    parser.add_argument("--missions", type=int, default=16)
    args = parser.parse_args()
    torch.set_num_threads(1)
    controller, env_cfg, label = load_controller(resolve(args.model))
    env = search_env(env_cfg)
    cfg = SearchConfig(budget=args.budget, population=args.population, missions=args.missions)
    t0 = time.perf_counter()
    result = search_attack(controller, env, TABLE1[args.row], cfg)
    batched = time.perf_counter() - t0
    t0 = time.perf_counter()
    alone = [_score(evaluate_window(controller, env, c.window, cfg.missions, cfg.seed, cfg.settle_s),
                    cfg.drift_weight)[0] for c in result.candidates]
    one_by_one = time.perf_counter() - t0
    same = alone == [c.objective for c in result.candidates]
    tag = f"b{args.budget}_p{args.population}_n{args.missions}"
    print(f"{label}, row {args.row}, {args.budget} candidates ({args.population} per generation) x {args.missions} "
          f"missions: one batch per generation {batched:.1f} s, one by one {one_by_one:.1f} s, speed-up "
          f"{one_by_one / batched:.2f}, same objectives: {same}")
    print(json.dumps({f"search_batched_s_{tag}": round(batched, 1), f"search_one_by_one_s_{tag}": round(one_by_one, 1),
                      f"search_speedup_{tag}": round(one_by_one / batched, 2), "search_same_objectives": same}))


if __name__ == "__main__":
    main()
