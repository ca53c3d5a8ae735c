"""Env throughput: batched waypoint env with task and attacks, random actions, no policy, one thread.

Prints a table, then as its last line one JSON object: {"env_steps_per_s_n64": ..., "env_steps_per_s_n1024": ...}.
Each env step = injector + velocity PID + 8 physics substeps + task (reward terms, crash checks, auto-reset).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from asgard.attacks import AttackSamplerConfig  # noqa: E402
from asgard.envs import EnvConfig, WaypointEnv  # noqa: E402


def measure(n: int, seconds: float, clean_next_state: bool = False) -> float:
    """Env steps per second (summed over the N envs) under the Table 1 attack mix."""
    env = WaypointEnv(
        EnvConfig(num_envs=n, attack=AttackSamplerConfig(p_attack=1.0), clean_next_state=clean_next_state)
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (64, n, 4))
    for i in range(10):
        env.step(actions[i % 64])
    steps, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for i in range(10):
            env.step(actions[i % 64])
        steps += 10
    return steps * n / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=3.0, help="timing window per case, s")
    args = parser.parse_args()
    figures = {}
    print(f"{'N':>6} {'clean next state':>17} {'env steps/s':>14}")
    for n in (64, 1024):
        for cns in (False, True):
            rate = measure(n, args.seconds, cns)
            key = f"env_steps_per_s_n{n}" + ("_with_clean_next_state" if cns else "")
            figures[key] = round(rate)
            print(f"{n:>6} {cns!s:>17} {rate:>14,.0f}")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
