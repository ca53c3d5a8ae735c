"""Probe whether a trained controller's clean misses come from the absolute x, y in its observation.

    python scripts/hidden_xy_probe.py RUN_OR_MODEL [RUN_OR_MODEL ...] [--episodes 100] [--seed 12345]
        [--attack none] [--out results/diagnostics/hidden_xy_probe.json]

Each controller (a run directory or a pretrained model's name, as ``asgard eval`` takes) flies Table 2's
missions (evaluation seed 12345, 100 missions: the paper report's cells) twice through the project's evaluator:
as trained, and with the observation's x, y replaced by 0 before the controller reads it (its history included,
since a student's history is built from the observations it is given). Nothing else changes: the simulator,
the missions, the success test and the attack see the true position. A controller that only ever needed the
target relative to it (g - p, in the observation) and its altitude flies the same either way; one whose
misses vanish with x, y at 0 was misled by them, since missions far from the start put x, y where training
rarely went. This is a diagnostic that feeds a trained network inputs it was not trained on; the fix it
points to is training with x, y hidden (``TaskConfig.observe_xy=False``, the ``xy-ablation`` experiment).

The last line printed is one JSON object; ``--out`` also writes it, with the code version.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asgard.defences.protocol import PolicyOutput
from asgard.deploy.fly import load_controller
from asgard.eval.evaluate import Controller, evaluate
from asgard.experiments.cells import attack_env
from asgard.provenance import current
from asgard.tasks.waypoint import XY_COLUMNS
from asgard.utils.config import to_plain


class HiddenXY:
    """``controller`` fed observations whose x, y (:data:`~asgard.tasks.waypoint.XY_COLUMNS`) are 0."""

    def __init__(self, controller: Controller) -> None:
        self.controller = controller

    @property
    def defence(self) -> Any:
        """The wrapped controller's defence."""
        return self.controller.defence

    def reset(self, mask: np.ndarray) -> None:
        """The wrapped controller's reset."""
        self.controller.reset(mask)

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """The wrapped controller's output for ``obs`` with x, y at 0."""
        shown = np.array(obs, copy=True)
        shown[:, XY_COLUMNS] = 0.0
        return self.controller.act(shown, privileged)


def _summary(records: list[Any]) -> dict[str, Any]:
    return {"success_0p5m_pct": 100.0 * np.mean([r.success for r in records]),
            "success_5m_pct": 100.0 * np.mean([r.success_5m for r in records]),
            "crash_pct": 100.0 * np.mean([r.crash for r in records]),
            "missed_episodes": [r.episode for r in records if not r.success]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories or pretrained model names")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--attack", default="none")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    code = to_plain(current())  # the code that flies, read before the flights (the tree may move meanwhile)
    out: dict[str, Any] = {"episodes": args.episodes, "seed": args.seed, "attack": args.attack, "controllers": {}}
    for run in args.runs:
        controller, env, label = load_controller(run)
        env = attack_env(env, args.attack)
        shown = _summary(evaluate(controller, env, args.episodes, args.seed))
        controller, _, _ = load_controller(run)  # a fresh copy: no memory carried over
        hidden = _summary(evaluate(HiddenXY(controller), env, args.episodes, args.seed))
        out["controllers"][str(run)] = {"label": label, "as_trained": shown, "xy_zeroed": hidden}
        print(f"{label} ({run}): as trained {shown['success_0p5m_pct']:.0f} % at 0.5 m, with x, y at 0 "
              f"{hidden['success_0p5m_pct']:.0f} %", flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({**out, "code": code}, indent=2) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
