"""Evaluation throughput at 100 drones: a deployed student, a teacher and Baseline-RL through ``asgard.eval.evaluate``.

Each controller flies one evaluation cell (``evaluate``: 100 missions in one batch, Table 1 attack mix, the
evaluator's batch-invariant network calls) for at most ``--steps`` control steps, one torch thread. Weights are
random (seeded; the timing does not depend on them): the deployed ASGARD student is the onboard pipeline behind
:class:`~asgard.deploy.onboard.OnboardBatchController` (student encoder, policy, F, student monitor), the teacher
the ASGARD teacher's :class:`~asgard.methods.policy.TeacherController` (encoder, policy, F, monitor), Baseline-RL
a :class:`~asgard.methods.policy.PolicyController`. Figure: env steps per second, the drone steps the cell simulated
(the evaluator drops finished episodes, and random controllers crash at different times, so the rows flying at
each step, summed) over its wall time, best of ``--repeats``; and the student's cost per env step as a ratio to
the teacher's, measured in the same run (until 2026-12-25 the figure counted every drone at every step, which
after the evaluator began dropping finished episodes, 2026-12-17, credited a controller whose drones crashed
early with steps it never simulated). Each cell is flown with the networks' traced graphs
(:class:`asgard.nets.invariant.RowFunction`, the default) and eagerly (``TRACE_ROWS = False``), alternating, and
the ratio of the two rates is printed too.

Prints a table, then as its last line one JSON object, e.g. {"eval_env_steps_per_s_student_n100": ...}.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from asgard.attacks import PRIVILEGED_DIM  # noqa: E402
from asgard.envs import EnvConfig  # noqa: E402
from asgard.eval import evaluate  # noqa: E402
from asgard.methods.policy import PolicyController, TeacherController  # noqa: E402
from asgard.methods.scenarios import scenario_attacks  # noqa: E402
from asgard.methods.teacher import TeacherConfig, teacher_parts  # noqa: E402
from asgard.nets import ActorCritic, ActorCriticConfig, InputGroup, invariant  # noqa: E402
from asgard.tasks.waypoint import OBS_DIM  # noqa: E402
from bench_onboard import default_controller  # noqa: E402  (benchmarks/ is on sys.path when run as a script)


def student():
    """The deployed ASGARD student pipeline (default architecture), as the evaluator flies it."""
    return default_controller("asgard-student", None).batched()


def teacher():
    """The ASGARD teacher's evaluation controller (encoder, policy, F, monitor)."""
    torch.manual_seed(0)
    parts = teacher_parts("asgard-teacher", OBS_DIM, PRIVILEGED_DIM, TeacherConfig())
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig(actor_input=InputGroup.CUSTOM),
                        actor_features=parts.encoder)
    return TeacherController(model, parts.head.eval(), parts.monitor.eval())


def baseline():
    """Baseline-RL's evaluation controller."""
    torch.manual_seed(0)
    return PolicyController(ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig()))


CONTROLLERS = {"student": student, "teacher": teacher, "baseline_rl": baseline}


def cell_rate(make, drones: int, steps: int) -> tuple[float, float]:
    """(env steps/s, seconds) of one cell: the env steps are the drone rows simulated, step by step (the evaluator
    drops finished episodes from its batch, so a cell whose drones crash early simulates fewer)."""
    cfg = EnvConfig(attack=scenario_attacks("attack-mix", 1.0))
    controller, count = make(), [0]

    def on_step(step, obs, info, recording) -> None:
        count[0] += obs.shape[0]

    t0 = time.perf_counter()
    evaluate(controller, cfg, episodes=drones, seed=0, max_steps=steps, on_step=on_step)
    wall = time.perf_counter() - t0
    return count[0] / wall, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--drones", type=int, default=100)
    parser.add_argument("--steps", type=int, default=300, help="control steps per cell at most")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    figures: dict[str, float] = {}
    secs: dict[str, float] = {}
    print(f"{'controller':>12} {'env steps/s':>12} {'s per cell (<= ' + str(args.steps) + ' steps)':>24} "
          f"{'eager env steps/s':>18} {'traced / eager':>15}")
    for name, make in CONTROLLERS.items():
        best = {True: (0.0, float("inf")), False: (0.0, float("inf"))}
        for _ in range(args.repeats):  # traced and eager cells alternate, so a change of load hits both alike
            for traced in (True, False):
                invariant.TRACE_ROWS = traced
                rate = cell_rate(make, args.drones, args.steps)
                best[traced] = max(best[traced], rate)
        invariant.TRACE_ROWS = True
        (rate, secs[name]), eager = best[True], best[False][0]
        figures[f"eval_env_steps_per_s_{name}_n{args.drones}"] = round(rate)
        figures[f"eval_env_steps_per_s_{name}_n{args.drones}_eager"] = round(eager)
        figures[f"eval_trace_speedup_{name}"] = round(rate / eager, 2)
        print(f"{name:>12} {rate:>12,.0f} {secs[name]:>24.2f} {eager:>18,.0f} {rate / eager:>15.2f}")
    n = args.drones
    ratio = figures[f"eval_env_steps_per_s_teacher_n{n}"] / figures[f"eval_env_steps_per_s_student_n{n}"]
    figures["eval_student_over_teacher_step_cost_ratio"] = round(ratio, 2)
    print(f"student / teacher cost per env step: {ratio:.2f} (issue 15's target, for cells of the same missions: "
          "<= 1.5)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
