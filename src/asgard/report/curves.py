"""Training curves across seeds: mean episodic return against timesteps, with the spread over seeds.

Each run's ``metrics.csv`` has one row per PPO iteration; iterations where no episode ended have no return.
A seed's curve is the mean return of the episodes that ended, smoothed over a window of iterations, then put
on a common timestep grid by linear interpolation so seeds can be averaged. A logged return sits at the
iteration its episodes ended in (``align="end"``, as logged), at the step they began (``align="start"``) or halfway
(``"mid"``; :data:`ALIGNMENTS`): with many envs and long episodes the first lags the policies that flew them by up to
``num_envs * episode_length`` steps.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from asgard.errors import ConfigError

LENGTH_COLUMN = "train/episode_length"
"""The metrics.csv column of the mean length of the episodes that ended in an iteration, control steps."""


@dataclass
class Curve:
    """A learning curve over seeds."""

    label: str
    """Legend label."""
    timesteps: np.ndarray
    """(T,) grid, env steps."""
    per_seed: np.ndarray
    """(S, T) smoothed mean episodic return of each seed."""
    runs: list[str]
    """Run directories it came from."""

    @property
    def mean(self) -> np.ndarray:
        """(T,) mean over seeds."""
        return self.per_seed.mean(axis=0)

    @property
    def std(self) -> np.ndarray:
        """(T,) standard deviation over seeds."""
        return self.per_seed.std(axis=0)


ALIGNMENTS: dict[str, float] = {"end": 0.0, "mid": 0.5, "start": 1.0}
"""Where a logged episode sits on the timestep axis, as the fraction of its span moved back: ``end``, the iteration
it finished in (as logged); ``start``, the env step it began at, ``timesteps - num_envs * episode_length`` (the
episodes finished in that iteration, their mean length); ``mid``, halfway. An episode is flown by the policies of
its whole span, so ``end`` overstates how late a return was earned and ``start`` understates it; with many envs and
long episodes the span is long: 64 envs flying 4 800-step missions span 3e5 steps."""


def _read_run(run_dir: Path, column: str, align: str = "end") -> tuple[np.ndarray, np.ndarray]:
    if align not in ALIGNMENTS:
        raise ConfigError(f"curve align={align!r} is unknown; allowed: {list(ALIGNMENTS)}")
    path = Path(run_dir) / "metrics.csv"
    if not path.exists():
        raise ConfigError(f"{run_dir} has no metrics.csv; is it a run directory?")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or column not in rows[0]:
        raise ConfigError(f"{path} has no column {column!r}")
    t = np.array([float(r["timesteps"]) for r in rows])
    y = np.array([float(r[column]) if r[column] not in ("", "nan") else np.nan for r in rows])
    if align != "end":
        if LENGTH_COLUMN not in rows[0]:
            raise ConfigError(f"{path} has no column {LENGTH_COLUMN!r} (needed for align={align!r})")
        config = Path(run_dir) / "config.json"
        num_envs = json.loads(config.read_text())["run"]["num_envs"] if config.is_file() else None
        if num_envs is None:
            raise ConfigError(f"{run_dir} has no config.json with run.num_envs (needed for align={align!r})")
        length = np.array([float(r[LENGTH_COLUMN]) if r[LENGTH_COLUMN] not in ("", "nan") else np.nan
                           for r in rows])
        t = t - ALIGNMENTS[align] * num_envs * length
    return t, y


def _smooth(t: np.ndarray, y: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Trailing mean over the last ``window`` iterations that have a value."""
    ok = np.isfinite(y) & np.isfinite(t)
    t, y = t[ok], y[ok]
    if y.size == 0:
        raise ConfigError("the run has no finished episode yet")
    c = np.cumsum(np.insert(y, 0, 0.0))
    k = np.minimum(np.arange(1, y.size + 1), window)
    return t, (c[1:] - c[np.arange(y.size) + 1 - k]) / k


def load_curve(label: str, run_dirs: Sequence[Path], points: int = 200, window: int = 10,
               column: str = "train/episode_return", align: str = "end") -> Curve:
    """Curve of ``column`` over the runs (seeds), on ``points`` timesteps shared by all of them; ``align`` places
    each logged value at its iteration's end, its episodes' middle or their start (:data:`ALIGNMENTS`)."""
    if not run_dirs:
        raise ConfigError(f"curve {label!r}: no run directories given")
    series = [_sorted(*_smooth(*_read_run(d, column, align), window)) for d in run_dirs]
    start = max(s[0][0] for s in series)
    end = min(s[0][-1] for s in series)
    grid = np.linspace(start, end, points)
    per_seed = np.stack([np.interp(grid, t, y) for t, y in series])
    return Curve(label, grid, per_seed, [str(d) for d in run_dirs])


def _sorted(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(t, kind="stable")
    return t[order], y[order]


def timesteps_to_fraction(curve: Curve, fraction: float = 0.9, tail: float = 0.1) -> float:
    """First timestep where the mean curve reaches ``fraction`` of its plateau (mean of the last ``tail``)."""
    level, _ = plateau(curve, tail)
    hit = np.flatnonzero(curve.mean >= fraction * level)
    return float(curve.timesteps[hit[0]]) if hit.size else float("nan")


def plateau(curve: Curve, tail: float = 0.1) -> tuple[float, float]:
    """Mean and std over seeds of the final ``tail`` of each seed's curve."""
    n_tail = max(1, round(tail * curve.timesteps.size))
    per_seed = curve.per_seed[:, -n_tail:].mean(axis=1)
    return float(per_seed.mean()), float(per_seed.std())


def write_curve_csv(curves: Sequence[Curve], path: Path) -> None:
    """One row per (curve, timestep): label, timesteps, mean, std, then each seed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        seeds = max(c.per_seed.shape[0] for c in curves)
        w.writerow(["label", "timesteps", "mean", "std", *[f"seed{i}" for i in range(seeds)]])
        for c in curves:
            for j, t in enumerate(c.timesteps):
                w.writerow([c.label, int(t), f"{c.mean[j]:.4f}", f"{c.std[j]:.4f}",
                            *[f"{v:.4f}" for v in c.per_seed[:, j]]])


def read_curve_csv(path: Path) -> dict[str, Curve]:
    """The curves of a :func:`write_curve_csv` file, by label (each seed's column as written; the curve's ``runs``
    is the file)."""
    rows: dict[str, list[list[float]]] = {}
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        if header[:4] != ["label", "timesteps", "mean", "std"]:
            raise ConfigError(f"{path}: not a curve CSV (header {header[:4]}; expected label, timesteps, mean, std, "
                              "then one column per seed)")
        for row in reader:
            rows.setdefault(row[0], []).append([float(row[1]), *(float(v) for v in row[4:] if v != "")])
    curves = {}
    for label, values in rows.items():
        if len({len(v) for v in values}) != 1:
            raise ConfigError(f"{path}: curve {label!r} has rows with different numbers of seeds")
        table = np.array(values)
        curves[label] = Curve(label, table[:, 0], table[:, 1:].T, [str(path)])
    return curves


def plot_curves(curves: Sequence[Curve], path: Path, title: str, ylabel: str = "mean episodic return") -> None:
    """Mean curves with a shaded band of one std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    for c in curves:
        ax.plot(c.timesteps, c.mean, label=f"{c.label} ({c.per_seed.shape[0]} seeds)")
        ax.fill_between(c.timesteps, c.mean - c.std, c.mean + c.std, alpha=0.25)
    ax.set(xlabel="timesteps", ylabel=ylabel, title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
