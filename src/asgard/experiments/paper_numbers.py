"""The paper's reported numbers, typed in from ``asgard.tex``: the only place in the code where they appear.

Table 2 (``tab:physical_attack``), the two zero-shot tables (``tab:zero-shot-performance``,
``tab:zero-shot-performance2``) and the stealthy table (``tab:stealthy_attacks``) give success and crash rates
(%) and the state drift (m, mean ± the paper's spread as printed) of Baseline-RL, ARMOR and ASGARD, where ARMOR
and ASGARD are the deployed students. The paper's success radius is 5 m. Fig. 3, 4 and 5 have no tables; what their
text states is kept as numbers and strings. The stealthy table has one row per method for both stealthy profiles.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["FIG3", "FIG4", "FIG5", "PAPER_METHOD", "STEALTHY", "TABLE2", "ZERO_SHOT", "PaperCell", "PaperCurve",
           "paper_cell"]


@dataclass(frozen=True)
class PaperCell:
    """One method under one attack, as printed in a table of the paper."""

    success_pct: float
    """Mission success rate (5 m radius), %."""
    crash_pct: float
    """Crash rate, %."""
    drift_m: float
    """State drift during the attack, m."""
    drift_pm_m: float
    """The ± printed beside the drift, m."""


@dataclass(frozen=True)
class PaperCurve:
    """What the text of Sec. 5.2 states about one training curve of Fig. 3."""

    plateau_return: float
    """Episodic return the curve levels off at (approximate)."""
    timesteps: float
    """Env steps by which it gets there."""
    bound: str
    """How ``timesteps`` is stated: ``≈`` (about) or ``<`` (under)."""
    text: str
    """The statement, in words."""


PAPER_METHOD: dict[str, str] = {"baseline-rl": "baseline-rl", "armor-student": "armor", "asgard-student": "asgard"}
"""Our method → the paper's column (the paper reports the deployed students as ARMOR and ASGARD)."""

P = PaperCell
TABLE2: dict[str, dict[str, PaperCell]] = {
    "pitch": {"baseline-rl": P(18, 69, 0.307, 0.012), "armor": P(25, 57, 0.287, 0.008),
              "asgard": P(95, 0, 0.159, 0.004)},
    "roll": {"baseline-rl": P(19, 80, 0.418, 0.003), "armor": P(23, 75, 0.428, 0.010),
             "asgard": P(94, 0, 0.393, 0.003)},
    "thrust": {"baseline-rl": P(61, 3, 0.608, 0.010), "armor": P(68, 0, 0.567, 0.034),
               "asgard": P(97, 0, 0.394, 0.001)},
    "gain": {"baseline-rl": P(64, 35, 0.304, 0.001), "armor": P(85, 14, 0.295, 0.001),
             "asgard": P(94, 0, 0.267, 0.001)},
    "all": {"baseline-rl": P(0, 100, 0.359, 0.001), "armor": P(0, 100, 0.368, 0.001),
            "asgard": P(67, 10, 0.259, 0.001)},
}
"""Table 2: attack → paper method → cell."""

ZERO_SHOT: dict[str, dict[str, dict[str, PaperCell]]] = {
    "pitch-only": {  # tab:zero-shot-performance
        "roll": {"armor": P(18, 81, 0.430, 0.014), "asgard": P(80, 12, 0.375, 0.063)},
        "thrust": {"armor": P(50, 10, 0.597, 0.036), "asgard": P(60, 6, 0.356, 0.072)},
        "gain": {"armor": P(80, 15, 0.295, 0.001), "asgard": P(91, 5, 0.270, 0.016)},
    },
    "gain-only": {  # tab:zero-shot-performance2
        "pitch": {"armor": P(16, 82, 0.315, 0.009), "asgard": P(44, 10, 0.231, 0.006)},
        "roll": {"armor": P(14, 86, 0.436, 0.008), "asgard": P(81, 18, 0.385, 0.002)},
        "thrust": {"armor": P(64, 4, 0.579, 0.050), "asgard": P(96, 0, 0.395, 0.000)},
    },
}
"""Zero-shot tables: training scenario → unseen attack → paper method → cell."""

STEALTHY: dict[str, PaperCell] = {"armor": P(0, 100, 0.419, 0.002), "asgard": P(100, 0, 0.392, 0.002)}
"""Stealthy table (roll, both profiles together): paper method → cell."""
del P

_NOMINAL_TS = "reach ≈4000 within ≈3e5 timesteps (teacher and student)"
_ARMOR_3B = "≈4000 after 1e7 timesteps, large fluctuations across runs"
_ASGARD_3B = "≈4500 in under 2e6 timesteps, tight variance across runs"
FIG3: dict[str, dict[str, PaperCurve]] = {
    "3a": {  # nominal training, 1e6 timesteps, five seeds
        "baseline-rl": PaperCurve(4000.0, 7e5, "≈", "reaches ≈4000 after ≈7e5 timesteps"),
        "asgard-teacher": PaperCurve(4000.0, 3e5, "≈", _NOMINAL_TS),
        "asgard-student": PaperCurve(4000.0, 3e5, "≈", _NOMINAL_TS),
    },
    "3b": {  # training under attacks, 1e7 timesteps, five seeds
        "armor-teacher": PaperCurve(4000.0, 1e7, "≈", _ARMOR_3B),
        "armor-student": PaperCurve(4000.0, 1e7, "≈", _ARMOR_3B),
        "asgard-teacher": PaperCurve(4500.0, 2e6, "<", _ASGARD_3B),
        "asgard-student": PaperCurve(4500.0, 2e6, "<", _ASGARD_3B),
    },
}
"""Fig. 3: panel → method → what the text states (Sec. 5.2)."""

FIG4: dict[str, str] = {"baseline-rl": "crash", "armor-student": "crash", "asgard-student": "success"}
"""Fig. 4 (``all`` attack on the straight-then-right mission): method → the outcome the paper shows."""

FIG5: dict[str, tuple[float, str]] = {
    "baseline-rl": (10.0, "exceeds ±10° on average"),
    "armor-student": (10.0, "around ±10°"),
    "asgard-student": (4.0, "below ±4° throughout the attack"),
}
"""Fig. 5 (thrust attack): method → (attitude error bound, deg; the statement)."""


def paper_cell(method: str, attack: str, table: str = "table2", scenario: str | None = None) -> PaperCell | None:
    """The paper's cell of our ``method`` under ``attack`` in ``table`` (table2, zero-shot, stealthy), or None.

    ``scenario`` is the zero-shot training scenario (``pitch-only`` or ``gain-only``). Methods the paper does not
    report (the teachers, the scripted controller) and attacks outside the table give None.
    """
    key = PAPER_METHOD.get(method)
    if key is None:
        return None
    if table == "table2":
        return TABLE2.get(attack, {}).get(key)
    if table == "zero-shot":
        return ZERO_SHOT.get(scenario or "", {}).get(attack, {}).get(key)
    if table == "stealthy":
        return STEALTHY.get(key)
    return None
