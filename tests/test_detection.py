"""The attack-class heads as detectors: metrics on hand-made score sequences, the ROC, recording through the
evaluator without changing its records, and the ``asgard detect`` / ``asgard eval --detect`` command line."""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asgard.attacks import PRIVILEGED_DIM, AttackWindow
from asgard.cli import app
from asgard.errors import ConfigError
from asgard.eval import evaluate
from asgard.eval.detection import (
    attacked_flights,
    class_accuracy,
    clean_scores,
    detection_delay,
    detection_roc,
    detection_summary,
    false_positives,
    roc_curve,
    true_positive_rate,
    window_scores,
)
from asgard.eval.detector import DetectionTrace, attack_head, evaluate_detection
from asgard.experiments.detection import (
    detection_rows,
    markdown_detection_table,
    plot_roc,
    roc_rows,
    write_detection,
)
from asgard.methods.policy import PolicyController, TeacherController
from asgard.methods.teacher import teacher_parts
from asgard.methods.training import preset
from asgard.nets import ActorCritic
from asgard.tasks.waypoint import OBS_DIM
from test_deploy import random_controller, small_env
from test_student import tiny_student_config, tiny_teacher

torch.set_num_threads(1)


def trace(scores, active, labels, hz: int = 10, predicted=None) -> DetectionTrace:
    """A trace from ragged per-episode score and attacked-step lists (padding after each episode's end)."""
    t = max(len(s) for s in scores)
    n = len(scores)
    score, act, rec = np.zeros((n, t), np.float32), np.zeros((n, t), bool), np.zeros((n, t), bool)
    for i, (s, a) in enumerate(zip(scores, active, strict=True)):
        score[i, :len(s)], act[i, :len(a)], rec[i, :len(s)] = s, a, True
    pred = np.zeros((n, t), np.int64) if predicted is None else np.array(predicted)
    return DetectionTrace(score=score, predicted=pred, attack_active=act, recorded=rec,
                          attack_label=np.array(labels), hz=hz)


def window(length: int, start: int, stop: int) -> list[bool]:
    return [start <= k < stop for k in range(length)]


# ----------------------------------------------------------------------------- false positives
def test_false_positives_count_unattacked_episodes_only():
    # two clean flights (10 and 20 steps at 10 Hz: 0.5 min), one with two separate alarms at 0.5, one with none;
    # two attacked flights that alarm everywhere, before their window too: if they leaked in, 3 of 4 flights
    # and at least 4 alarms would be false positives
    clean_a = [0.6, 0.6, 0.1, 0.7, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1]
    clean_b = [0.1] * 20
    att = [1.0] * 12
    tr = trace([clean_a, clean_b, att, att], [[False] * 10, [False] * 20, window(12, 5, 9), window(12, 5, 9)],
               [0, 0, 1, 2])
    fp = false_positives(tr, 0.5)
    assert fp.flights == 2, f"{fp.flights} clean flights; 2 are unattacked"
    assert fp.alarmed_flights == 1 and fp.per_flight == 0.5, f"per flight {fp.per_flight}; 1 of 2 clean flights"
    assert fp.alarms == 2, f"{fp.alarms} alarms: rising edges at steps 0 and 3 of the first clean flight"
    assert fp.minutes == pytest.approx(30 / 10 / 60), f"{fp.minutes} min: 30 clean steps at 10 Hz"
    assert fp.per_minute == pytest.approx(2 / 0.05), f"{fp.per_minute} alarms per minute"
    only_attacked = trace([att, att], [window(12, 5, 9)] * 2, [1, 3])
    fp = false_positives(only_attacked, 0.5)
    assert fp.flights == 0 and np.isnan(fp.per_flight) and np.isnan(fp.per_minute), \
        "attacked flights must never enter the false-positive rate"
    assert np.isnan(clean_scores(tr)[2:]).all(), "attacked flights have no clean-flight score"


def test_a_trace_refuses_an_unattacked_episode_with_attacked_steps():
    with pytest.raises(ConfigError, match="attack_label 0"):
        trace([[0.1, 0.2]], [[False, True]], [0])


# ----------------------------------------------------------------------------- true positives, delay
def test_true_positive_rate_and_delay_on_hand_made_sequences():
    hz = 10
    a = [0, 0, 0, 0.2, 0.3, 0.8, 0.9, 0, 0, 0]  # window 3..6: first alarm at step 5, 0.2 s after the start
    b = [0, 0, 0.1, 0.2, 0.4, 0, 0, 0, 0.9, 0]  # window 2..4: alarm only after it ends -> missed
    c = [0.9, 0.9, 0.1, 0.1, 0.1, 0.1]          # window 2..5: alarm only before it opens -> missed
    d = [0.9, 0.9]                              # attacked, crashed before its window (step 4) -> not counted
    e = [0, 0.6, 0.7, 0.7, 0]                   # window 0..3, alarm on its second step: 0.1 s
    tr = trace([a, b, c, d, e], [window(10, 3, 7), window(10, 2, 5), window(6, 2, 6), [False, False],
                                 window(5, 0, 4)], [1, 1, 2, 2, 5], hz=hz)
    assert attacked_flights(tr).tolist() == [True, True, True, False, True]
    assert true_positive_rate(tr, 0.5) == pytest.approx(2 / 4), "a and e of the four flown windows"
    assert true_positive_rate(tr, 0.5, label=1) == pytest.approx(1 / 2)
    assert true_positive_rate(tr, 0.5, label=2) == 0.0, "c's alarms came before its window"
    assert np.isnan(true_positive_rate(tr, 0.5, label=3)), "no thrust flight"
    delay = detection_delay(tr, 0.5)
    np.testing.assert_allclose(delay, [0.2, np.nan, np.nan, np.nan, 0.1], err_msg="delays by hand, s")
    assert true_positive_rate(tr, 0.85) == pytest.approx(1 / 4), "at 0.85 only a (0.9 at step 6)"
    np.testing.assert_allclose(detection_delay(tr, 0.85)[0], 0.3)
    np.testing.assert_allclose(window_scores(tr), [0.9, 0.4, 0.1, np.nan, 0.7], rtol=1e-6)


def test_class_accuracy_counts_attacked_steps_of_attacked_flights():
    pred = [[0, 1, 1, 2, 0], [5, 5, 0, 0, 0], [3, 3, 3, 3, 3]]
    tr = trace([[0.1] * 5, [0.1] * 5, [0.1] * 5], [window(5, 1, 5), window(5, 0, 2), [False] * 5], [1, 5, 0],
               predicted=pred)
    # flight 0 (pitch): window steps 1-4 predicted 1, 1, 2, 0 -> 2 of 4; flight 1 (multi): 5, 5 -> 2 of 2;
    # the clean flight's predictions (3) do not count
    assert class_accuracy(tr) == pytest.approx(4 / 6)


# ----------------------------------------------------------------------------- ROC
def test_roc_by_hand():
    roc = roc_curve([0.9, 0.4], [0.5, 0.1])
    np.testing.assert_array_equal(roc.thresholds, [np.inf, 0.9, 0.5, 0.4, 0.1])
    np.testing.assert_allclose(roc.tpr, [0, 0.5, 0.5, 1, 1])
    np.testing.assert_allclose(roc.fpr, [0, 0, 0.5, 0.5, 1])
    assert roc.auc == pytest.approx(0.75), "3 of the 4 (attacked, clean) pairs are ordered right"


def test_roc_is_monotone_and_the_auc_of_perfect_random_and_inverted_detectors():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pos, neg = rng.random(rng.integers(1, 40)), rng.random(rng.integers(1, 40))
        roc = roc_curve(pos, neg)
        assert np.all(np.diff(roc.thresholds) < 0), "thresholds decrease"
        assert np.all(np.diff(roc.tpr) >= 0) and np.all(np.diff(roc.fpr) >= 0), "the ROC is monotone"
        assert (roc.tpr[0], roc.fpr[0], roc.tpr[-1], roc.fpr[-1]) == (0, 0, 1, 1), "from (0, 0) to (1, 1)"
        pairs = (pos[:, None] > neg[None]).mean() + 0.5 * (pos[:, None] == neg[None]).mean()
        assert roc.auc == pytest.approx(pairs), "AUC = P(attacked outscores clean), ties half"
    assert roc_curve([0.7, 0.8, 0.99], [0.1, 0.2, 0.69]).auc == 1.0, "a perfect detector"
    assert roc_curve([0.1, 0.2], [0.7, 0.8]).auc == 0.0, "an inverted detector"
    assert roc_curve([0.5, 0.5], [0.5]).auc == 0.5, "a constant score"
    random = roc_curve(rng.random(4000), rng.random(4000))
    assert abs(random.auc - 0.5) < 0.03, f"a random detector's AUC {random.auc:.3f} is not near 0.5"
    with pytest.raises(ConfigError, match="no negative"):
        roc_curve([0.5], [])


def test_detection_roc_points_are_the_rates_at_their_thresholds():
    rng = np.random.default_rng(1)
    n, t = 12, 30
    labels = np.array([0] * 6 + [1, 2, 3, 4, 5, 1])
    active = np.zeros((n, t), bool)
    active[6:, 10:20] = True
    rec = np.ones((n, t), bool)
    rec[3, 25:] = False
    score = rng.random((n, t)).astype(np.float32) * rec
    tr = DetectionTrace(score=score, predicted=np.zeros((n, t), np.int64), attack_active=active, recorded=rec,
                        attack_label=labels, hz=30)
    roc = detection_roc(tr, tr)
    assert (roc.positives, roc.negatives) == (6, 6)
    for x, f, p in zip(roc.thresholds[1:], roc.fpr[1:], roc.tpr[1:], strict=True):
        assert p == pytest.approx(true_positive_rate(tr, float(x))), f"TPR at {x}"
        assert f == pytest.approx(false_positives(tr, float(x)).per_flight), f"FPR per flight at {x}"


# ----------------------------------------------------------------------------- table, figure, trace files
def test_table_figure_and_trace_files(tmp_path):
    clean = trace([[0.1, 0.2, 0.6, 0.1], [0.1] * 6], [[False] * 4, [False] * 6], [0, 0])
    pitch = trace([[0.0, 0.9, 0.9], [0.0, 0.2, 0.3, 0.95]], [window(3, 1, 3), window(4, 1, 4)], [1, 1])
    rows = detection_rows("asgard-student", clean, {"pitch": pitch}, threshold=0.5)
    assert len(rows) == 1 and rows[0]["label"] == "ASGARD"
    r = rows[0]
    assert (r["tpr"], r["fpr_flight"], r["attacked_flights"], r["clean_flights"]) == (1.0, 0.5, 2, 2)
    assert r["delay_mean_s"] == pytest.approx((0.0 + 0.2) / 2) and r["auc"] == pytest.approx(1.0)
    # steps: attacked 0.9, 0.9, 0.2, 0.3, 0.95 against clean 0.1 (x8), 0.2, 0.6: 10 + 10 + 8.5 + 9 + 10 of 50 pairs
    assert r["auc_step"] == pytest.approx(47.5 / 50)
    md = markdown_detection_table(rows)
    assert "| pitch | ASGARD | own | 0.5 | 0 | 2 / 2" in md, md
    muted = detection_rows("asgard-student", clean, {"pitch": pitch}, threshold=0.5, mute_s=0.25)[0]
    assert (muted["fpr_flight"], muted["tpr"]) == (0.0, 0.5), \
        "muted for 0.25 s at 10 Hz (3 steps): the clean alarm at step 2 and the pitch alarms at steps 1-2 go"
    assert muted["delay_mean_s"] == pytest.approx(0.2), "the second pitch flight alarms at step 3, 0.2 s in"
    png = plot_roc(roc_rows("asgard-student", clean, {"pitch": pitch}), tmp_path / "roc.png")
    assert png is not None and png.is_file() and (tmp_path / "roc.csv").is_file()
    assert plot_roc([], tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()
    clean.save(tmp_path / "none.npz")
    pitch.save(tmp_path / "pitch.npz")
    with pytest.raises(ConfigError, match=r"detection\.json"):
        write_detection(tmp_path)
    (tmp_path / "detection.json").write_text(json.dumps({"method": "asgard-student", "head": "own",
                                                         "attacks": ["pitch"], "missions": 2}))
    assert write_detection(tmp_path, 0.5) == rows, "the table rebuilt from the saved traces"
    high = write_detection(tmp_path, 0.92)[0]
    assert (high["tpr"], high["fpr_flight"]) == (0.5, 0.0), "at 0.92 only the 0.95 flight alarms"
    both = DetectionTrace.concat([clean, pitch])
    assert both.score.shape == (4, 6) and both.recorded.sum() == 17, "padded to the longest, lengths kept"
    back = DetectionTrace.load(both.save(tmp_path / "t.npz"))
    for name in ("score", "predicted", "attack_active", "recorded", "attack_label"):
        np.testing.assert_array_equal(getattr(back, name), getattr(both, name), err_msg=name)
    assert back.hz == both.hz


# ----------------------------------------------------------------------------- recording through the evaluator
def test_recording_leaves_the_records_unchanged_and_scores_every_flown_step():
    ctrl = random_controller("asgard-student").batched()
    pitch = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.5, duration_s=2.0)
    env = small_env(pitch, n=3)
    plain = evaluate(random_controller("asgard-student").batched(), env, episodes=3, seed=0, max_steps=150)
    seen = []
    records, tr = evaluate_detection(ctrl, env, episodes=3, seed=0, max_steps=150,
                                     on_step=lambda step, obs, info, rec: seen.append(step))
    np.testing.assert_equal([asdict(r) for r in records], [asdict(r) for r in plain],
                            err_msg="scoring the steps must not change the flight or its records")
    assert seen == list(range(len(seen))) and len(seen) == tr.score.shape[1], "the user's on_step is still called"
    lengths = np.rint(np.array([r.length_s for r in records]) * tr.hz).astype(int)
    np.testing.assert_array_equal(tr.recorded.sum(1), lengths, err_msg="one score per flown step of each episode")
    assert np.all(tr.recorded[:, 0]), "every episode starts at step 0"
    inside = np.zeros_like(tr.recorded)
    inside[:, 15:75] = True  # the window: from 0.5 s for 2 s at 30 Hz
    np.testing.assert_array_equal(tr.attack_active, inside & tr.recorded, err_msg="the attacked steps")
    np.testing.assert_array_equal(tr.attack_label, [r.attack_label for r in records])
    # the scores are the head's own: 1 - P(none) of the encoder's classifier on the latent of that step
    head = attack_head(ctrl)
    assert head is ctrl.pipeline.encoder.classifier
    summary = detection_summary(tr, tr)
    assert summary["attacked_flights"] == 3 and summary["clean_flights"] == 0 and np.isnan(summary["fpr_flight"])


def test_the_attack_head_of_each_controller():
    cfg = preset("asgard-teacher", "attack-mix").resolved()
    parts = teacher_parts("asgard-teacher", OBS_DIM, PRIVILEGED_DIM, cfg.teacher)
    model = ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, cfg.model, actor_features=parts.encoder)
    teacher = TeacherController(model, parts.head, parts.monitor)
    assert attack_head(teacher) is parts.encoder.classifier, "a teacher: its VAE encoder's head"
    plain = PolicyController(ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, preset("baseline-rl", "nominal").model))
    with pytest.raises(ConfigError, match="no encoder with an attack-class head"):
        attack_head(plain)
    records, tr = evaluate_detection(teacher, small_env(None, n=2), episodes=2, seed=0, max_steps=20)
    assert tr.recorded.any() and np.all((tr.score >= 0) & (tr.score <= 1))


# ----------------------------------------------------------------------------- command line
@pytest.mark.slow
def test_cli_detect_and_eval_detect(tmp_path):
    teacher = tiny_teacher(tmp_path, "asgard-teacher")
    from asgard.methods.student import train_student

    student = train_student(replace(tiny_student_config(teacher, tmp_path, "asgard-student")))
    runner = CliRunner()
    out = tmp_path / "detect"
    res = runner.invoke(app, ["detect", str(student), "--out", str(out), "--missions", "2", "--attacks", "pitch"])
    assert res.exit_code == 0, res.output
    assert "| pitch | ASGARD | own |" in res.output, res.output
    for name in ("none.npz", "pitch.npz", "none_records.csv", "pitch_records.csv", "detection.csv", "detection.md"):
        assert (out / name).is_file(), name
    # a tiny student can crash before any attack window opens: then there is no attacked flight to draw a ROC of
    # (plot_roc's own test draws one from hand-made traces)
    attacked_flights = "| 0 / " not in res.output
    assert (out / "roc.png").is_file() == attacked_flights and (out / "roc.csv").is_file() == attacked_flights
    res = runner.invoke(app, ["detect", str(student), "--out", str(out), "--rebuild", "--threshold", "0.9"])
    assert res.exit_code == 0 and "| pitch | ASGARD | own | 0.9 | 0 |" in res.output, res.output
    res = runner.invoke(app, ["detect", str(student), "--out", str(tmp_path / "t"), "--missions", "2", "--attacks",
                              "pitch", "--head", "teacher", "--teacher", str(teacher)])
    assert res.exit_code == 0 and "| pitch | ASGARD | teacher |" in res.output, res.output
    res = runner.invoke(app, ["detect", str(student), "--out", str(tmp_path / "x"), "--head", "other"])
    assert res.exit_code != 0 and "head" in res.output
    for flag, folder in (("--no-detect", "plain"), ("--detect", "scored")):
        res = runner.invoke(app, ["eval", str(student), "--missions", "2", "--attack", "pitch", "--out",
                                  str(tmp_path / folder), flag])
        assert res.exit_code == 0, res.output
    assert "detect tpr" in res.output, res.output
    with open(tmp_path / "plain" / "records.csv") as a, open(tmp_path / "scored" / "records.csv") as b:
        assert list(csv.reader(a)) == list(csv.reader(b)), "--detect changed the records"
    assert (tmp_path / "scored" / "detection.npz").is_file() and not (tmp_path / "plain" / "detection.npz").exists()
