"""Evaluation metrics and the batched episode runner."""

from __future__ import annotations

import numpy as np
import pytest

from asgard.attacks import AttackWindow
from asgard.controllers import ScriptedController
from asgard.envs import EnvConfig
from asgard.eval import distance_to_path, evaluate, summarize
from asgard.tasks import MissionConfig

Scripted = ScriptedController


def test_distance_to_path_by_hand():
    path = np.array([[[0.0, 0, 0], [10, 0, 0], [10, 10, 0]]] * 4)
    pos = np.array([[5.0, 2, 0], [12, 5, 0], [-3, -4, 0], [10, 10, 1]])
    d = distance_to_path(pos, path)
    assert np.allclose(d, [2.0, 2.0, 5.0, 1.0]), f"distances {d}"


def test_scripted_controller_evaluation_succeeds_clean_and_drifts_under_roll():
    fixed = MissionConfig(fixed=("straight-then-right",))
    clean = summarize(evaluate(Scripted(), EnvConfig(mission=fixed), episodes=2, seed=0))
    assert clean["success_rate"] == 1.0 and clean["crash_rate"] == 0.0, f"clean {clean}"
    assert clean["drift_all_m"] < 0.3, f"clean drift {clean['drift_all_m']:.3f} m"
    roll = AttackWindow(channels=("roll",), bias=(0.0, 1.0, 0.0, 0.0), start_s=10.0, duration_s=60.0)
    rec = evaluate(Scripted(), EnvConfig(mission=fixed, attack_window=roll), episodes=2, seed=0)
    s = summarize(rec)
    assert rec[0].attack_label == 2, "roll attack class"
    assert s["drift_attack_m"] > clean["drift_all_m"] + 0.3, f"roll bias must push the drone off the path: {s}"
    assert s["restore_ratio"] == 1.0, "no defence: the executed action is the corrupted one"
    assert s["passthrough_err"] == 0.0, "no defence leaves clean steps untouched"


def test_crash_is_recorded_with_its_kind():
    # a thrust bias of -5 drives the drone into the ground
    fixed = MissionConfig(fixed=("straight-then-right",))
    down = AttackWindow(channels=("thrust",), bias=(0.0, 0.0, -5.0, 0.0), start_s=1.0, duration_s=30.0)
    rec = evaluate(Scripted(), EnvConfig(mission=fixed, attack_window=down), episodes=1, seed=0)[0]
    assert rec.crash and rec.crash_kind == "ground" and not rec.success, f"record {rec}"
    assert rec.length_s == pytest.approx(1.0 + 1.0 / 0.25 * 0.8, abs=1.5), f"hit the ground after {rec.length_s} s"
