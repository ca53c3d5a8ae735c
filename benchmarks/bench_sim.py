"""Throughput of the batched simulator: control steps per second summed over drones, single thread.

One control step = velocity target + DSL velocity PID + 8 physics substeps (``Simulator.step``, 30 Hz control,
240 Hz physics). Drones start at hover at z = 1 m, spread 1 m apart on a grid, and get random velocity actions
in [-1, 1]. Run: ``.venv/bin/python benchmarks/bench_sim.py [--seconds 2.0] [--sizes 1 64 1024 4096]
[--reference-force-timing]`` (the last: ``SimConfig.reference_force_timing`` on).
The last line printed is one JSON object with the figures (drone-steps per second).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"  # before numpy is imported: one thread, as a fair per-core figure

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from asgard.sim import SimConfig, Simulator  # noqa: E402

SIZES = (1, 64, 1024, 4096)
REFERENCE_STEPS_PER_S = 1700.0
"""gym-pybullet-drones, one drone, PYB physics + VEL action, 240/30 Hz, env steps/s incl. resets (reference doc §7)."""


def start_positions(n: int) -> np.ndarray:
    """(n, 3) hover positions at z = 1 m on a square grid with 1 m spacing."""
    side = math.ceil(math.sqrt(n))
    idx = np.arange(n)
    return np.stack([(idx % side).astype(float), (idx // side).astype(float), np.ones(n)], axis=1)


def measure(n: int, seconds: float, seed: int = 0, warmup: int = 20, chunks: int = 5,
            config: SimConfig | None = None) -> dict[str, float]:
    """Drone-steps per second for ``n`` drones, stepping for about ``seconds`` in total.

    The time is split into ``chunks`` equal slices and the median slice rate is reported (robust to other
    processes on the machine); min and max are returned too. Actions are drawn before timing; the drones are
    put back at hover every 240 control steps (an 8 s episode) so they stay in a realistic regime.
    """
    sim = Simulator(config)
    init = sim.hover_state(start_positions(n))
    state = init.copy()
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(256, n, 4))
    for k in range(warmup):
        sim.step(state, actions[k % len(actions)])
    state = init.copy()
    rates, total_steps, total_time, k = [], 0, 0.0, 0
    for _ in range(chunks):
        steps = 0
        t0 = time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds / chunks or steps < 3:
            if k % 240 == 239:
                state = init.copy()
            sim.step(state, actions[k % len(actions)])
            k += 1
            steps += 1
        rates.append(n * steps / elapsed)
        total_steps += steps
        total_time += elapsed
    return {"rate": float(np.median(rates)), "min": min(rates), "max": max(rates), "steps": total_steps,
            "seconds": total_time}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="timed seconds per batch size")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES), help="batch sizes N")
    parser.add_argument("--reference-force-timing", action="store_true",
                        help="SimConfig.reference_force_timing=True (the reference's propeller-link force timing)")
    args = parser.parse_args()
    config = SimConfig(reference_force_timing=args.reference_force_timing)
    print(f"asgard simulator benchmark: numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.processor() or platform.machine()}, single thread, "
          f"reference_force_timing={config.reference_force_timing}")
    print(f"{'N':>6} {'steps':>7} {'seconds':>8} {'ms/step':>8} {'drone-steps/s':>14} {'(min - max)':>21} "
          f"{'x reference':>11}")
    result: dict[str, float] = {}
    for n in args.sizes:
        m = measure(n, args.seconds, config=config)
        print(f"{n:>6} {m['steps']:>7} {m['seconds']:>8.2f} {1e3 * n / m['rate']:>8.3f} {m['rate']:>14,.0f} "
              f"{m['min']:>10,.0f} - {m['max']:<10,.0f}{m['rate'] / REFERENCE_STEPS_PER_S:>11.1f}")
        result[f"drone_steps_per_s_n{n}"] = round(m["rate"], 1)
    print(f"reference: gym-pybullet-drones steps one drone at about {REFERENCE_STEPS_PER_S:,.0f} env steps/s")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
