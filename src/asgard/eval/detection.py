"""Detection metrics over recorded detector scores (:class:`~asgard.eval.detector.DetectionTrace`).

A detector alarms at step t when its score ``P(attack)`` is at least the threshold. Definitions:

* **attacked flight**: an episode with an attack window that was flown (at least one recorded step with
  ``attack_active``; an episode that crashed before its window opened cannot be detected and is left out);
  its window runs from its first to its last attacked step.
* **true-positive rate** (per attack): the fraction of attacked flights with an alarm on a step of the window.
  Alarms before the window opened do not count (nor against it: they are not false positives either, since
  false positives are measured on clean flights only).
* **detection delay**: ``(first alarmed step of the window - first step of the window) / hz``, s, of each
  detected flight. A student's latent of step k reads the received action of step k - 1, so its earliest
  possible alarm is one control step after the attack starts; a score already above the threshold when the
  window opens gives 0.
* **false positives**: computed on *unattacked* episodes only (``attack_label == 0``): per flight, the fraction
  of clean flights with any alarm; per minute, the alarms (rising edges: a step at or above the threshold whose
  previous step was below it, or the episode's first step) per minute of clean flight.
* **ROC** (per attack): true-positive rate against the per-flight false-positive rate as the threshold sweeps
  every observed flight score. A flight's score is its highest score over the steps that decide it (the window
  of an attacked flight, the whole of a clean one), so the flight alarms at threshold x exactly when that score
  is >= x. AUC by the trapezoid rule: the probability that an attacked flight outscores a clean one (ties half).
  The step-level ROC (:func:`step_roc`) compares single steps instead: attacked steps against clean flights' steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from asgard.errors import ConfigError
from asgard.eval.detector import DetectionTrace

__all__ = [
    "DEFAULT_THRESHOLD",
    "ROC",
    "FalsePositives",
    "attacked_flights",
    "class_accuracy",
    "clean_flights",
    "clean_scores",
    "detection_delay",
    "detection_roc",
    "detection_summary",
    "false_positives",
    "roc_curve",
    "step_roc",
    "true_positive_rate",
    "window_scores",
]

DEFAULT_THRESHOLD: float = 0.5
"""The default alarm threshold on ``P(attack)``: the head finds an attack likelier than none."""


def _check_threshold(threshold: float) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, int | float) or not np.isfinite(threshold):
        raise ConfigError(f"threshold={threshold!r} must be a finite number (an alarm is P(attack) >= threshold)")
    return float(threshold)


def attacked_flights(trace: DetectionTrace) -> np.ndarray:
    """``(N,)`` bool: the episode is attacked and its window was flown (at least one attacked step)."""
    return (trace.attack_label != 0) & trace.attack_active.any(axis=1)


def clean_flights(trace: DetectionTrace) -> np.ndarray:
    """``(N,)`` bool: the episode is unattacked (``attack_label == 0``), the only ones false positives count."""
    return trace.attack_label == 0


def window_scores(trace: DetectionTrace) -> np.ndarray:
    """``(N,)`` each attacked flight's highest score over its window (NaN for the other episodes)."""
    best = np.where(trace.attack_active, trace.score, -np.inf).max(axis=1, initial=-np.inf)
    return np.where(attacked_flights(trace), best, np.nan)


def clean_scores(trace: DetectionTrace) -> np.ndarray:
    """``(N,)`` each clean flight's highest score over the whole flight (NaN for attacked episodes)."""
    best = np.where(trace.recorded, trace.score, -np.inf).max(axis=1, initial=-np.inf)
    return np.where(clean_flights(trace) & trace.recorded.any(axis=1), best, np.nan)


def _alarms(trace: DetectionTrace, threshold: float) -> np.ndarray:
    return trace.recorded & (trace.score >= _check_threshold(threshold))  # (N, T)


def true_positive_rate(trace: DetectionTrace, threshold: float = DEFAULT_THRESHOLD, label: int | None = None) -> float:
    """Fraction of attacked flights (of attack class ``label``; None: all) alarmed during their window (NaN: none)."""
    flights = attacked_flights(trace) if label is None else attacked_flights(trace) & (trace.attack_label == label)
    if not flights.any():
        return float("nan")
    hit = (_alarms(trace, threshold) & trace.attack_active).any(axis=1)
    return float(hit[flights].mean())


def detection_delay(trace: DetectionTrace, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """``(N,)`` seconds from each attacked flight's first attacked step to its first alarm inside the window
    (NaN: not an attacked flight, or not detected)."""
    t = np.arange(trace.score.shape[1])
    start = np.where(trace.attack_active, t, np.iinfo(np.int64).max).min(axis=1)  # (N,)
    hits = _alarms(trace, threshold) & trace.attack_active
    first = np.where(hits, t, np.iinfo(np.int64).max).min(axis=1)  # (N,)
    ok = attacked_flights(trace) & hits.any(axis=1)
    return np.where(ok, (first - np.where(ok, start, 0)) / trace.hz, np.nan)


@dataclass(frozen=True)
class FalsePositives:
    """Alarms on the unattacked episodes of a trace at one threshold."""

    flights: int
    """Clean flights (``attack_label == 0``)."""
    alarmed_flights: int
    """Clean flights with at least one alarm."""
    per_flight: float
    """``alarmed_flights / flights`` (NaN without clean flights)."""
    alarms: int
    """Alarms (rising edges of ``score >= threshold``) over the clean flights."""
    minutes: float
    """Minutes of clean flight (recorded steps / hz / 60)."""
    per_minute: float
    """``alarms / minutes`` (NaN without clean flight time)."""


def false_positives(trace: DetectionTrace, threshold: float = DEFAULT_THRESHOLD) -> FalsePositives:
    """False positives per flight and per minute, over the unattacked episodes of ``trace`` only."""
    clean = clean_flights(trace)
    above = _alarms(trace, threshold)[clean]  # (C, T)
    before = np.zeros_like(above)
    before[:, 1:] = above[:, :-1]
    edges = int((above & ~before).sum())
    alarmed = int(above.any(axis=1).sum())
    minutes = float(trace.recorded[clean].sum()) / trace.hz / 60.0
    n = int(clean.sum())
    return FalsePositives(flights=n, alarmed_flights=alarmed, per_flight=alarmed / n if n else float("nan"),
                          alarms=edges, minutes=minutes, per_minute=edges / minutes if minutes > 0 else float("nan"))


def class_accuracy(trace: DetectionTrace) -> float:
    """Fraction of attacked steps of attacked flights where the head's class is the attack's (NaN: none)."""
    steps = trace.attack_active & attacked_flights(trace)[:, None]
    if not steps.any():
        return float("nan")
    return float((trace.predicted == trace.attack_label[:, None])[steps].mean())


@dataclass(frozen=True)
class ROC:
    """A receiver operating characteristic over alarm thresholds (alarm: score >= threshold)."""

    thresholds: np.ndarray
    """``(K,)`` decreasing thresholds, ``inf`` first (no alarm: the point (0, 0)), then every distinct score."""
    tpr: np.ndarray
    """``(K,)`` true-positive rate at each threshold (non-decreasing)."""
    fpr: np.ndarray
    """``(K,)`` false-positive rate at each threshold (non-decreasing)."""
    auc: float
    """Area under (fpr, tpr), trapezoid rule."""
    positives: int
    """Positive samples (attacked flights)."""
    negatives: int
    """Negative samples (clean flights)."""


def roc_curve(positive: np.ndarray, negative: np.ndarray) -> ROC:
    """The ROC of scores of positive and negative samples (1-d, finite).

    Raises:
        ConfigError: either set is empty or holds a non-finite score.
    """
    pos, neg = np.asarray(positive, dtype=float).ravel(), np.asarray(negative, dtype=float).ravel()
    for name, v in (("positive", pos), ("negative", neg)):
        if v.size == 0:
            raise ConfigError(f"roc_curve: no {name} samples; a ROC needs attacked and clean flights")
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"roc_curve: {name} scores hold NaN or inf")
    thresholds = np.concatenate([[np.inf], np.unique(np.concatenate([pos, neg]))[::-1]])
    sp, sn = np.sort(pos), np.sort(neg)
    tpr = (pos.size - np.searchsorted(sp, thresholds, side="left")) / pos.size  # fraction >= threshold
    fpr = (neg.size - np.searchsorted(sn, thresholds, side="left")) / neg.size
    auc = float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2))
    return ROC(thresholds=thresholds, tpr=tpr, fpr=fpr, auc=auc, positives=int(pos.size), negatives=int(neg.size))


def detection_roc(attacked: DetectionTrace, clean: DetectionTrace) -> ROC:
    """The flight-level ROC: attacked flights of ``attacked`` (their window scores) against the unattacked
    episodes of ``clean`` (their flight scores); both may be the same mixed trace."""
    pos, neg = window_scores(attacked), clean_scores(clean)
    return roc_curve(pos[np.isfinite(pos)], neg[np.isfinite(neg)])


def step_roc(attacked: DetectionTrace, clean: DetectionTrace) -> ROC:
    """The step-level ROC: the scores of the attacked steps of ``attacked``'s attacked flights against those of
    every step of ``clean``'s unattacked episodes. It asks whether a step's score tells an attacked step from a
    clean one, whatever the lengths of windows and flights (the flight-level ROC compares a window's best score
    with a whole clean flight's, so a long clean flight weighs more)."""
    pos = attacked.score[attacked.attack_active & attacked_flights(attacked)[:, None]]
    neg = clean.score[clean.recorded & clean_flights(clean)[:, None]]
    return roc_curve(pos, neg)


def detection_summary(attacked: DetectionTrace, clean: DetectionTrace,
                      threshold: float = DEFAULT_THRESHOLD) -> dict[str, Any]:
    """Every detection metric of one attack at one threshold: TPR, delay, class accuracy from ``attacked``;
    false positives from the unattacked episodes of ``clean``; the ROC's AUC from both.

    Keys: ``threshold``, ``attacked_flights``, ``tpr``, ``delay_mean_s``, ``delay_median_s`` (over detected
    flights), ``class_acc``, ``clean_flights``, ``clean_minutes``, ``fpr_flight``, ``fpr_per_min``, ``auc``
    and ``auc_step`` (:func:`step_roc`) (NaN when either side has no flight).
    """
    delay = detection_delay(attacked, threshold)
    delay = delay[np.isfinite(delay)]
    fp = false_positives(clean, threshold)
    n_att = int(attacked_flights(attacked).sum())
    both = n_att > 0 and bool(np.isfinite(clean_scores(clean)).any())
    auc = detection_roc(attacked, clean).auc if both else float("nan")
    auc_step = step_roc(attacked, clean).auc if both else float("nan")
    return {"threshold": _check_threshold(threshold), "attacked_flights": n_att,
            "tpr": true_positive_rate(attacked, threshold),
            "delay_mean_s": float(delay.mean()) if delay.size else float("nan"),
            "delay_median_s": float(np.median(delay)) if delay.size else float("nan"),
            "class_acc": class_accuracy(attacked), "clean_flights": fp.flights, "clean_minutes": fp.minutes,
            "fpr_flight": fp.per_flight, "fpr_per_min": fp.per_minute, "auc": auc, "auc_step": auc_step}
