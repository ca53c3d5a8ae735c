"""One generation of the adaptive attacker with and without forking its candidates from one clean flight
(``asgard.eval.search.FORK_CANDIDATES``).

A candidate attack's window starts anywhere in the flight (0 to ~106 s into flights of 36-162 s); before it, every
candidate flies the same clean mission. Forked (:func:`asgard.eval.evaluate_forks`), each search mission flies that
part once and is copied into each candidate's episode when its window starts; unforked, every candidate flies it
again (records bitwise identical either way, tested in tests/test_forks.py). Both with the evaluator's compaction
on. Times one generation (``--population`` candidates of Table 1's ``--row`` row x ``--missions`` search missions,
flights cut 10 s after their windows) on a pretrained model (default: the committed paper-scale ASGARD student),
one torch thread, off, on, on, off (interleaved against drifting load), with the drone-steps each flew (the work,
which load does not change). Prints the load average. Last line: one JSON object, e.g.
{"search_fork_speedup_p16_n25": ...}.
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
from asgard.envs import WaypointEnv  # noqa: E402
from asgard.eval import search as search_module  # noqa: E402
from asgard.eval.search import SearchConfig, search_attack, search_env  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="asgard-student-paper", help="pretrained model name or run directory")
    parser.add_argument("--missions", type=int, default=25, help="search missions")
    parser.add_argument("--population", type=int, default=16, help="candidates of the generation")
    parser.add_argument("--row", default="thrust", choices=sorted(TABLE1), help="Table 1 row searched")
    args = parser.parse_args()
    torch.set_num_threads(1)
    controller, env_cfg, label = load_controller(resolve(args.model))
    config = SearchConfig(budget=args.population, population=args.population, missions=args.missions)
    tag = f"p{args.population}_n{args.missions}"
    figures: dict[str, object] = {"load_average_1min_start": round(os.getloadavg()[0], 2)}
    print(f"{label}; row {args.row}; load average {os.getloadavg()[0]:.2f}")
    times: dict[bool, list[float]] = {False: [], True: []}
    work: dict[bool, int] = {}
    objectives: list[list[float]] = []
    drone_steps = [0]
    step = WaypointEnv.step

    def counted(self: WaypointEnv, *a: object, **k: object) -> object:
        drone_steps[0] += self.num_envs
        return step(self, *a, **k)

    WaypointEnv.step = counted  # type: ignore[method-assign]
    for fork in (False, True, True, False):
        search_module.FORK_CANDIDATES = fork
        drone_steps[0] = 0
        t0 = time.perf_counter()
        result = search_attack(controller, search_env(env_cfg), TABLE1[args.row], config)
        times[fork].append(time.perf_counter() - t0)
        work[fork] = drone_steps[0]
        objectives.append([c.objective for c in result.candidates])
        print(f"fork={fork!s:>5}: {times[fork][-1]:.1f} s, {drone_steps[0]} drone-steps (load "
              f"{os.getloadavg()[0]:.2f})", flush=True)
    search_module.FORK_CANDIDATES = True
    WaypointEnv.step = step  # type: ignore[method-assign]
    off_s, on_s = sum(times[False]) / 2, sum(times[True]) / 2
    figures[f"search_fork_drone_steps_off_{tag}"] = work[False]
    figures[f"search_fork_drone_steps_on_{tag}"] = work[True]
    figures[f"search_fork_off_s_{tag}"] = round(off_s, 1)
    figures[f"search_fork_on_s_{tag}"] = round(on_s, 1)
    figures[f"search_fork_speedup_{tag}"] = round(off_s / on_s, 2)
    figures[f"search_fork_identical_{tag}"] = all(o == objectives[0] for o in objectives)
    figures["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
