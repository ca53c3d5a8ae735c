"""The paper's figures rebuilt from a reproduction's files: Fig. 3 (training curves), Fig. 4 (trajectories) and
Fig. 5 (attitude error under the thrust attack), each as PNG with the plotted numbers as CSV.

Every function draws what exists and skips the rest: a curve without runs, a panel without a flight, a method
without attitude traces is left out, and with nothing to draw no file is written. Each returns tidy rows (list of
dicts) for the report; an empty list means the figure was not drawn.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from asgard.errors import ConfigError
from asgard.experiments.cells import read_cells
from asgard.experiments.paper_numbers import FIG4
from asgard.experiments.presets import BASELINES
from asgard.experiments.tables import METHOD_LABELS, write_table_csv
from asgard.report.curves import (
    Curve,
    load_curve,
    plateau,
    plot_curves,
    read_curve_csv,
    timesteps_to_fraction,
    write_curve_csv,
)

if TYPE_CHECKING:
    from asgard.experiments.presets import Plan

__all__ = ["FIG3_PANELS", "FIG4_PNG", "FIG5_CSV", "FIG5_PNG", "fig3", "fig4", "fig5"]

Row = dict[str, Any]

FIG3_PANELS: dict[str, tuple[str, tuple[str, ...], str, str]] = {
    "3a": ("nominal", ("baseline-rl", "asgard-teacher", "asgard-student"), "fig3a_nominal",
           "Fig. 3a: training without attacks"),
    "3b": ("attack-mix", ("asgard-teacher", "asgard-student", "armor-teacher", "armor-student"), "fig3b_attack_mix",
           "Fig. 3b: training under action attacks"),
    "3c": (None, tuple(BASELINES), "fig3c_baselines",
           "Fig. 3b style: the robust-RL baselines (adversarial ones: return against their adversary)"),
}
"""Panel → (training scenario, methods, file stem, title); scenario None: each method's own
(:data:`~asgard.experiments.presets.BASELINES`)."""
CURVE_LABELS: dict[str, str] = {**METHOD_LABELS, "asgard-student": "ASGARD student", "armor-student": "ARMOR student"}
"""Fig. 3 shows teachers and students side by side, so the students are named as such."""
FIG3_COLUMN = "train/episode_return"
"""The metrics.csv column of the curves (mean episodic return)."""
FIG45_METHODS: tuple[str, ...] = ("baseline-rl", "armor-student", "asgard-student")
"""Rows of Fig. 4 and panels of Fig. 5, in the paper's order."""
FIG4_PNG = "fig4_trajectories.png"
FIG4_CSV = "fig4_flights.csv"
FIG5_PNG = "fig5_attitude_thrust.png"
FIG5_CSV = "fig5_attitude_thrust.csv"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _curve(label: str, run_dirs: Sequence[Path], align: str = "end") -> Curve | None:
    """The curve over the runs that have finished episodes (and, for an ``align`` other than ``end``, their
    lengths and env count), or None if none has."""
    usable = []
    for d in run_dirs:
        try:
            load_curve(label, [d], column=FIG3_COLUMN, align=align)
        except ConfigError:
            continue
        usable.append(d)
    return load_curve(label, usable, column=FIG3_COLUMN, align=align) if usable else None


def fig3(plan: Plan, root: Path, out_dir: Path, earlier: Sequence[Path] = ()) -> list[Row]:
    """Fig. 3a (nominal) and 3b (attack-mix) training curves of the plan's curve runs that have a ``metrics.csv``
    (those that have finished, where any has).

    Writes ``fig3a_nominal.{csv,png}`` and ``fig3b_attack_mix.{csv,png}`` (a panel with no runs is skipped).
    Returns one row per curve: panel, method, seeds, the plateau (mean episodic return of the last 10 % of each
    seed's curve; mean and std over seeds, ddof=0), the first timestep the mean curve reaches 90 % of it and the
    last timestep of the curve (env steps), and ``from_csv``: the earlier report's CSV the curve was read from, or
    "" (its runs).

    ``earlier``: report folders whose panel CSVs supply a curve none of whose runs is under ``root`` (a report
    rebuilt from records that lack the runs' metrics: those of reports made before 2026-12-17, whose ``records/runs``
    the project's .gitignore dropped). Such a curve has no mid-episode alignment (that needs the runs).
    """
    out_dir = Path(out_dir)
    rows: list[Row] = []
    for panel, (scenario, methods, stem, title) in FIG3_PANELS.items():
        saved: dict[str, Curve] = {}
        for folder in reversed([Path(e) / f"{stem}.csv" for e in earlier]):  # the first folder wins
            if folder.is_file():
                saved.update(read_curve_csv(folder))
        curves: list[tuple[str, Curve]] = []
        for m in methods:
            trained = BASELINES[m] if scenario is None else scenario
            runs = [j for j in plan.curve_runs(m, trained) if (j.run_dir(root) / "metrics.csv").is_file()]
            # a run still training is drawn only while none of the curve's runs has finished (a report made
            # mid-training shows its progress; a rebuild beside a retraining keeps the finished seeds' curve)
            dirs = [j.run_dir(root) for j in ([j for j in runs if j.done(root)] or runs)]
            curve = _curve(CURVE_LABELS[m], dirs) if dirs else saved.get(CURVE_LABELS[m])
            if curve is not None:
                curves.append((m, curve))
        if not curves:
            continue
        write_curve_csv([c for _, c in curves], out_dir / f"{stem}.csv")
        plot_curves([c for _, c in curves], out_dir / f"{stem}.png", title)
        for m, c in curves:
            level, spread = plateau(c)
            from_csv = c.runs[0] if c.runs and c.runs[0].endswith(".csv") else ""
            by_mid = None if from_csv else _curve(c.label, [Path(r) for r in c.runs], align="mid")
            rows.append({"figure": panel, "method": m, "label": c.label,
                         "scenario": BASELINES[m] if scenario is None else scenario,
                         "seeds": c.per_seed.shape[0], "plateau_mean": level, "plateau_std": spread,
                         "timesteps_to_90pct": timesteps_to_fraction(c, 0.9),
                         "timesteps_to_90pct_by_mid": (float("nan") if by_mid is None else
                                                       timesteps_to_fraction(by_mid, 0.9)),
                         "timesteps_end": float(c.timesteps[-1]),
                         "png": f"{stem}.png", "csv": f"{stem}.csv", "from_csv": from_csv})
    return rows


def _read_flight(path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """(T, 3) positions (m), (T,) attacked flags and the JSON summary of one flight CSV."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    pos = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows]).reshape(-1, 3)
    att = np.array([r["attack_active"] == "True" for r in rows], dtype=bool)
    summary_path = path.with_suffix(".json")
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return pos, att, summary


def fig4(plan: Plan, root: Path, out_dir: Path) -> list[Row]:
    """Fig. 4: top-down (x-y) trajectories of the plan's flights; rows = methods, columns = flight seeds.

    Each panel has the mission path (dashed), the flown path and the attacked steps in red, and the outcome in its
    title. Writes ``fig4_trajectories.png`` and ``fig4_flights.csv`` (one row per drawn flight: outcome, drift in m,
    length in s, the outcome the paper shows) and returns those rows.
    """
    out_dir = Path(out_dir)
    flights = [j for j in plan.flights if j.method in FIG45_METHODS and j.done(root)]
    if not flights:
        return []
    methods = [m for m in FIG45_METHODS if any(j.method == m for j in flights)]
    seeds = sorted({j.seed for j in flights})
    plt = _pyplot()
    fig, axes = plt.subplots(len(methods), len(seeds), figsize=(3.4 * len(seeds), 3.2 * len(methods)),
                             squeeze=False)
    rows: list[Row] = []
    for i, m in enumerate(methods):
        for k, seed in enumerate(seeds):
            ax = axes[i, k]
            job = next((j for j in flights if j.method == m and j.seed == seed), None)
            if job is None:
                ax.set_axis_off()
                ax.set_title(f"{METHOD_LABELS[m]}, seed {seed}: not flown", fontsize=9)
                continue
            pos, att, info = _read_flight(job.path(root))
            outcome = str(info.get("outcome", "?"))
            if "path" in info:
                path = np.asarray(info["path"], dtype=float).reshape(-1, 3)
                ax.plot(path[:, 0], path[:, 1], "--o", color="tab:blue", ms=3, lw=1.2, label="mission")
            ax.plot(pos[:, 0], pos[:, 1], color="tab:orange", lw=1.2, label="flown")
            ax.plot(np.where(att, pos[:, 0], np.nan), np.where(att, pos[:, 1], np.nan), color="tab:red", lw=1.8,
                    label="under attack")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"{METHOD_LABELS[m]}, seed {seed}: {outcome}", fontsize=9)
            ax.set_xlabel("x, m")
            ax.set_ylabel("y, m")
            ax.grid(alpha=0.3)
            rows.append({"method": m, "label": METHOD_LABELS[m], "flight_seed": seed, "mission": job.mission,
                         "attack": job.attack, "outcome": outcome,
                         **{k_: info.get(k_) for k_ in ("drift_attack_m", "drift_all_m", "max_drift_m", "length_s",
                                                         "waypoints_reached", "closest_final_m", "success_5m")},
                         "paper_outcome": FIG4.get(m)})
    handles, labels = next(((h, la) for ax in axes.flat for h, la in [ax.get_legend_handles_labels()] if h), ([], []))
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=len(handles), frameon=False)
    fig.suptitle(f"Fig. 4: {flights[0].mission} under the {flights[0].attack} attack")
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / FIG4_PNG, dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_table_csv(rows, out_dir / FIG4_CSV)
    return rows


def _attitude_paths(cells: Path | Sequence[Path]) -> list[Path]:
    """Attitude traces in a folder, or beside the given cell CSVs (a trace itself may be given too)."""
    if isinstance(cells, str | Path):
        return sorted(Path(cells).glob("*_attitude.csv"))
    out: list[Path] = []
    for p in map(Path, cells):
        trace = p if p.name.endswith("_attitude.csv") else p.with_name(f"{p.stem}_attitude.csv")
        if trace.is_file() and trace not in out:
            out.append(trace)
    return out


def fig5(cells: Path | Sequence[Path], out_dir: Path, attack: str = "thrust",
         scenario: str = "attack-mix") -> list[Row]:
    """Fig. 5: mean roll and pitch error (deg) against seconds since the attack began, ±1 std band.

    ``cells`` is a folder holding ``*_attitude.csv`` traces, or a list of cell CSVs (their traces beside them).
    The mean and std (ddof=0) pool every episode of every training seed recorded at that second (episodes that
    ended drop out). One panel per method (Baseline-RL, ARMOR, ASGARD trained on ``scenario``) under ``attack``.
    Writes ``fig5_attitude_thrust.{png,csv}`` and returns the CSV's rows.
    """
    out_dir = Path(out_dir)
    traces = [r for r in read_cells(_attitude_paths(cells))
              if r["attack"] == attack and r["method"] in FIG45_METHODS and r["train_scenario"] == scenario]
    rows: list[Row] = []
    for m in FIG45_METHODS:
        mine = [r for r in traces if r["method"] == m]
        for t in sorted({r["t_attack_s"] for r in mine}):
            roll = np.array([r["roll_err_deg"] for r in mine if r["t_attack_s"] == t], dtype=float)
            pitch = np.array([r["pitch_err_deg"] for r in mine if r["t_attack_s"] == t], dtype=float)
            rows.append({"method": m, "label": METHOD_LABELS[m], "t_attack_s": t, "samples": roll.size,
                         "seeds": len({r["train_seed"] for r in mine if r["t_attack_s"] == t}),
                         "roll_mean_deg": float(roll.mean()), "roll_std_deg": float(roll.std()),
                         "pitch_mean_deg": float(pitch.mean()), "pitch_std_deg": float(pitch.std())})
    if not rows:
        return []
    methods = [m for m in FIG45_METHODS if any(r["method"] == m for r in rows)]
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(methods), figsize=(4.2 * len(methods), 3.4), sharey=True, squeeze=False)
    for ax, m in zip(axes[0], methods, strict=True):
        mine = [r for r in rows if r["method"] == m]
        t = np.array([r["t_attack_s"] for r in mine], dtype=float)
        for name, color in (("roll", "tab:blue"), ("pitch", "tab:orange")):
            mean = np.array([r[f"{name}_mean_deg"] for r in mine])
            std = np.array([r[f"{name}_std_deg"] for r in mine])
            ax.plot(t, mean, color=color, label=f"{name} error")
            ax.fill_between(t, mean - std, mean + std, color=color, alpha=0.25)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set(title=METHOD_LABELS[m], xlabel="time since attack start, s")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("attitude error, deg")
    axes[0, 0].legend()
    fig.suptitle(f"Fig. 5: attitude error under the {attack} attack\n(mean ± 1 std over episodes and seeds)",
                 fontsize=10)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_dir / FIG5_PNG, dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_table_csv(rows, out_dir / FIG5_CSV)
    return rows
