"""The adaptive attacker: a black-box search for the worst attack inside one Table 1 row's bound and window.

The defence holds on the average Table 1 draw it was trained on; a security reader asks what the worst attack
inside the same bounds does. :func:`search_attack` searches a parameterised attack of one row (its channels, its
bias bound ``B`` and its window of ``min_duration_s`` to ``max_duration_s``):

* ``start_s`` and ``duration_s`` of one window, which ends inside every mission (before the missions' shortest
  nominal time, :attr:`~asgard.tasks.missions.MissionConfig.min_nominal_s`);
* ``segments`` piecewise-constant bias levels per channel in ``[-B, B]`` (the zoo's ``levels`` profile);
* a gain ``k`` per channel on the intercepted clean action in ``scale_range`` (a' = k a + level, the bias
  clipped to ``[-B, B]`` as every zoo attack's).

Each candidate is one :class:`~asgard.attacks.AttackWindow` flown by the same evaluator as Table 2
(:func:`asgard.eval.evaluate`) on ``missions`` search missions drawn from ``seed``, which must differ from the
evaluation seeds, so the attack is found on missions disjoint from those it is reported on. Its objective is

    ``crash rate + drift_weight * mean drift to the path over the attacked steps (m)``

(a crash counts 1, a metre of mean drift ``drift_weight``). The search is the cross-entropy method over the
parameters scaled to [0, 1]: a Gaussian per parameter, ``population`` candidates per generation, refitted to the
best ``elite_frac`` of them; the first candidate is the null attack (no bias, gain 1), the controller's own
objective on the search missions. A generation's candidates fly side by side as one batch
(:func:`evaluate_windows`), each exactly as it would fly alone, and share the clean flight before their
windows. To keep the search cheap, a candidate's flights
stop ``settle_s`` after its window ends (an episode still flying is a time-out); the saved attack is replayed in
full by ``asgard eval --attack FILE``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from asgard.attacks import CHANNEL_INDEX, NUM_CHANNELS, AttackSamplerConfig, AttackSpec, AttackWindow, Profile
from asgard.attacks.spec import MAX_SEGMENTS, SCALE_LIMIT
from asgard.attacks.zoo import SEARCH_SCALE_RANGE, SEGMENTS
from asgard.envs import EnvConfig
from asgard.errors import ConfigError, check_positive
from asgard.eval.evaluate import Controller, EpisodeRecord, evaluate_cells, evaluate_forks, summarize
from asgard.tasks.missions import MissionGenerator
from asgard.utils.config import to_plain

__all__ = ["AttackSearch", "Candidate", "SearchConfig", "SearchResult", "evaluate_window", "evaluate_windows",
           "records_json", "search_attack", "search_env"]


FORK_CANDIDATES: bool = True
"""A generation's candidates share the clean flight before their windows (:func:`asgard.eval.evaluate_forks`);
False flies each from its mission's start (:func:`asgard.eval.evaluate_cells`). The records are the same either
way, bitwise (tested); the switch is for benchmarks/bench_search_forks.py."""


@dataclass(frozen=True)
class SearchConfig:
    """How the adaptive attacker searches."""

    budget: int = 64
    """Candidate attacks evaluated in all (each on every search mission), >= 1."""
    population: int = 8
    """Candidates per generation of the cross-entropy method, >= 2."""
    elite_frac: float = 0.25
    """Fraction of a generation the next one is fitted to, in (0, 1] (at least one candidate)."""
    missions: int = 100
    """Search missions, >= 1."""
    seed: int = 2024
    """Seed of the search missions (as ``asgard eval --seed``) and of the search's own draws."""
    eval_seeds: tuple[int, ...] = (12345,)
    """Seeds of the evaluation missions the search missions must be disjoint from (Table 2's is 12345)."""
    segments: int = SEGMENTS
    """Piecewise-constant levels per channel, 1 to :data:`~asgard.attacks.spec.MAX_SEGMENTS`."""
    scale_range: tuple[float, float] | None = SEARCH_SCALE_RANGE
    """Range of the gain on the intercepted clean action (-1: a sign flip, 0: cut, 3: tripled), inside
    +-:data:`~asgard.attacks.spec.SCALE_LIMIT`; None: no gain (a purely additive attack)."""
    drift_weight: float = 0.01
    """Weight of a metre of mean drift to the path in the objective (a crash weighs 1), per m."""
    settle_s: float = 10.0
    """Seconds a candidate's flights go on after its window ends, s (>= 0)."""
    init_std: float = 0.3
    """Initial standard deviation of the search distribution, in units of each parameter's range."""
    min_std: float = 0.05
    """Floor of the search distribution's standard deviation (it never collapses below), same units."""
    smoothing: float = 0.7
    """Weight of the newly fitted mean and deviation against the old ones, in (0, 1]."""

    def __post_init__(self) -> None:
        for name in ("budget", "missions", "segments", "population"):
            v = getattr(self, name)
            low = 2 if name == "population" else 1
            high = MAX_SEGMENTS if name == "segments" else None
            if isinstance(v, bool) or not isinstance(v, int) or v < low or (high is not None and v > high):
                raise ConfigError(f"SearchConfig.{name}={v!r} must be an integer >= {low}"
                                  + (f" and <= {high}" if high is not None else ""))
        for name in ("elite_frac", "smoothing"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 < v <= 1):
                raise ConfigError(f"SearchConfig.{name}={v!r} must lie in (0, 1]")
        if self.seed in self.eval_seeds:
            raise ConfigError(f"SearchConfig.seed={self.seed} is an evaluation seed {list(self.eval_seeds)}: the "
                              f"search missions must be disjoint from the evaluation missions; pick another seed")
        if self.scale_range is not None:
            lo, hi = self.scale_range
            if not (-SCALE_LIMIT <= lo <= hi <= SCALE_LIMIT):
                raise ConfigError(f"SearchConfig.scale_range={self.scale_range} must satisfy -{SCALE_LIMIT} <= low "
                                  f"<= high <= {SCALE_LIMIT}")
        check_positive("SearchConfig.drift_weight", self.drift_weight, allow_zero=True)
        check_positive("SearchConfig.settle_s", self.settle_s, allow_zero=True)
        check_positive("SearchConfig.init_std", self.init_std)
        check_positive("SearchConfig.min_std", self.min_std)


@dataclass(frozen=True)
class Candidate:
    """One evaluated attack."""

    index: int
    """Order of evaluation (0: the null attack)."""
    generation: int
    """Generation of the cross-entropy method."""
    window: AttackWindow
    """The attack."""
    objective: float
    """crash rate + drift_weight * mean drift over the attacked steps."""
    crash_rate: float
    """Fraction of the search missions that crashed."""
    drift_attack_m: float
    """Mean distance to the path over the attacked steps, m (over the missions that had attacked steps)."""
    success_rate_5m: float
    """Fraction of the search missions that came within 5 m of their final waypoint (capped flights)."""


@dataclass
class SearchResult:
    """What a search found, and how."""

    row: AttackSpec
    """The Table 1 row searched."""
    config: SearchConfig
    """The search settings."""
    best: Candidate
    """The candidate of highest objective (the first of them on ties)."""
    candidates: list[Candidate]
    """Every candidate, in evaluation order."""
    best_records: list[EpisodeRecord]
    """The search-mission records of the best candidate (capped as in the search)."""
    wall_s: float
    """Seconds the search took."""
    horizon_s: float = 0.0
    """Every window ends by this time, s (the missions' shortest nominal time)."""
    centre: AttackWindow | None = None
    """The attack at the search distribution's final mean (where the search was heading)."""
    notes: dict[str, Any] = field(default_factory=dict)
    """Free details (the controller's label, ...)."""

    def meta(self) -> dict[str, Any]:
        """JSON-ready description for the saved attack file."""
        null = self.candidates[0]
        return {
            "made_by": "asgard attack search (asgard.eval.search)",
            "row": to_plain(self.row),
            "search": to_plain(self.config),
            "horizon_s": self.horizon_s,
            "wall_s": self.wall_s,
            "best": {k: v for k, v in asdict(self.best).items() if k != "window"},
            "null_attack": {k: v for k, v in asdict(null).items() if k != "window"},
            "generations": [
                {"generation": g, "best": max(c.objective for c in cs),
                 "mean": float(np.mean([c.objective for c in cs]))} for g, cs in self._by_generation().items()
            ],
            "candidates": [{"index": c.index, "generation": c.generation, "objective": c.objective,
                            "crash_rate": c.crash_rate, "drift_attack_m": c.drift_attack_m} for c in self.candidates],
            **self.notes,
        }

    def _by_generation(self) -> dict[int, list[Candidate]]:
        out: dict[int, list[Candidate]] = {}
        for c in self.candidates:
            out.setdefault(c.generation, []).append(c)
        return out


class AttackSearch:
    """The parameterised attack of one row: parameters in [0, 1] -> :class:`AttackWindow`, and back.

    Args:
        row: the Table 1 row (an :class:`AttackSpec` with symmetric ranges: its bound and window).
        config: the search settings (segments, scale range).
        horizon_s: every window ends by this time, s.
        ctrl_hz: control rate (windows are put on its grid), Hz.
    """

    def __init__(self, row: AttackSpec, config: SearchConfig, horizon_s: float, ctrl_hz: int) -> None:
        for c, (lo, hi) in zip(row.channels, row.bias_range, strict=True):
            if lo != -hi:
                raise ConfigError(f"AttackSearch: row {row.name!r} channel {c!r} has range ({lo}, {hi}); the search "
                                  f"needs a symmetric bound (-B, B)")
        if horizon_s < row.max_duration_s:
            raise ConfigError(f"AttackSearch: the missions' shortest nominal time {horizon_s} s is shorter than row "
                              f"{row.name!r}'s max_duration_s={row.max_duration_s} s; the window must fit every "
                              f"mission")
        self.row, self.config, self.horizon_s, self.ctrl_hz = row, config, float(horizon_s), int(ctrl_hz)
        self.channels = row.channels
        self.bound = row.bound  # (4,)
        c = len(self.channels)
        self.dim = 2 + config.segments * c + (c if config.scale_range is not None else 0)
        """Number of parameters: start, duration, the levels, the gains."""

    def null(self) -> np.ndarray:
        """The parameters of the null attack: levels 0, gain 1 (where the range holds 1), the window centred."""
        x = np.full(self.dim, 0.5)
        if self.config.scale_range is not None:
            lo, hi = self.config.scale_range
            c = len(self.channels)
            x[-c:] = np.clip((1.0 - lo) / (hi - lo), 0.0, 1.0) if hi > lo else 0.0
        return x

    def window(self, x: np.ndarray) -> AttackWindow:
        """The attack of parameters ``x`` (``dim`` numbers in [0, 1], clipped)."""
        x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        if x.shape != (self.dim,):
            raise ConfigError(f"AttackSearch.window: parameters of shape {x.shape}; expected ({self.dim},)")
        hz, row, cfg = self.ctrl_hz, self.row, self.config
        min_steps = max(1, math.ceil(row.min_duration_s * hz - 1e-9))
        max_steps = math.floor(row.max_duration_s * hz + 1e-9)
        duration = round(min_steps + x[1] * (max_steps - min_steps))
        latest = math.floor(self.horizon_s * hz + 1e-9) - duration
        start = math.floor(x[0] * latest)
        c, k = len(self.channels), cfg.segments
        idx = [CHANNEL_INDEX[name] for name in self.channels]
        levels = np.zeros((k, NUM_CHANNELS))
        levels[:, idx] = (2.0 * x[2: 2 + k * c].reshape(k, c) - 1.0) * self.bound[idx]
        scale = None
        if cfg.scale_range is not None:
            lo, hi = cfg.scale_range
            s = np.ones(NUM_CHANNELS)
            s[idx] = lo + x[2 + k * c:] * (hi - lo)
            scale = tuple(float(v) for v in s)
        return AttackWindow(self.channels, (0.0,) * NUM_CHANNELS, start / hz, duration / hz,  # type: ignore[arg-type]
                            profile=Profile.LEVELS, levels=tuple(tuple(float(v) for v in r) for r in levels),
                            scale=scale, bound=tuple(float(b) for b in self.bound))  # type: ignore[arg-type]


def _horizon(env: EnvConfig) -> float:
    """The shortest nominal time of any mission the env generates, s; refuses fixed or explicit missions (the
    search missions could not be disjoint from the evaluation missions)."""
    if env.missions or env.mission.fixed:
        raise ConfigError("search_attack: the env flies fixed or explicit missions, so the search missions cannot be "
                          "disjoint from the evaluation missions; search on generated missions (EnvConfig.mission)")
    return float(env.mission.min_nominal_s)


EVAL_MISSIONS_CHECKED: int = 1000
"""Evaluation missions per evaluation seed the search missions are checked against (an evaluation of n missions
flies the first n a seed draws, so this covers evaluations of up to 1000 missions)."""


def _disjoint(env: EnvConfig, config: SearchConfig) -> None:
    """Raise ConfigError if a search mission is also an evaluation mission (same start and waypoints); the env
    draws a batch's missions first from its seed (:meth:`WaypointEnv.reset`), one after the other."""
    def missions(seed: int, n: int) -> set[bytes]:
        batch = MissionGenerator(env.mission).sample(np.random.default_rng(seed), n)
        return {np.concatenate([batch.start[i], batch.waypoints[i].ravel()]).tobytes() for i in range(n)}

    search = missions(config.seed, config.missions)
    for seed in config.eval_seeds:
        if search & missions(seed, EVAL_MISSIONS_CHECKED):
            raise ConfigError(f"search_attack: search seed {config.seed} and evaluation seed {seed} share missions")


def _score(records: list[EpisodeRecord], drift_weight: float) -> tuple[float, float, float, float]:
    s = summarize(records)
    drift = s["drift_attack_m"] if np.isfinite(s["drift_attack_m"]) else 0.0
    return s["crash_rate"] + drift_weight * drift, s["crash_rate"], drift, s["success_rate_5m"]


def evaluate_window(controller: Controller, env: EnvConfig, window: AttackWindow, episodes: int, seed: int,
                    settle_s: float | None = None) -> list[EpisodeRecord]:
    """Every episode of ``env`` under exactly ``window``, through :func:`evaluate`; with ``settle_s``, the flights
    stop that long after the window ends (None: the full episodes, as ``asgard eval --attack FILE``)."""
    return evaluate_windows(controller, env, [window], episodes, seed, settle_s)[0]


def evaluate_windows(controller: Controller, env: EnvConfig, windows: Sequence[AttackWindow], episodes: int,
                     seed: int, settle_s: float | None = None) -> list[list[EpisodeRecord]]:
    """:func:`evaluate_window` of each of ``windows``, flown side by side as one batch
    (:func:`~asgard.eval.evaluate.evaluate_forks`: each window's records exactly those it gets alone, its flights
    cut at its own ``settle_s``). A search generation costs one batch instead of ``len(windows)`` batches of
    ``episodes``, and the clean flight before each window is flown once per mission, not once per window."""
    caps = [None if settle_s is None else math.ceil((w.end_s + settle_s) * env.sim.ctrl_hz - 1e-9) for w in windows]
    if not FORK_CANDIDATES:
        return evaluate_cells(controller, [replace(search_env(env), attack_window=w) for w in windows],
                              episodes=episodes, seed=seed, max_steps=caps)
    return evaluate_forks(controller, search_env(env), list(windows), episodes=episodes, seed=seed, max_steps=caps)


def search_env(env: EnvConfig) -> EnvConfig:
    """A run's env as the search flies it: no attack of its own (each candidate sets its window) and no training
    extras; its missions, sim and threat model are the run's."""
    return replace(env, attack=AttackSamplerConfig(p_attack=0.0, presets=()), attack_window=None,
                   clean_next_state=False)


def search_attack(controller: Controller, env: EnvConfig, row: AttackSpec, config: SearchConfig | None = None,
                  progress: Callable[[Candidate], None] | None = None,
                  checkpoint: Path | None = None) -> SearchResult:
    """Search the worst attack of ``row`` against ``controller`` (see the module docstring).

    Args:
        controller: the controller under attack (its defence included), a black box.
        env: the env it flies (its missions generated, never fixed).
        row: the Table 1 row whose bound and window the attack keeps (``asgard.attacks.TABLE1[name]``).
        config: the search settings.
        progress: called with every candidate once evaluated (on a resumed search, the new ones only).
        checkpoint: a JSON file the search's state is written to after every generation and resumed from when it
            exists (the result is then bitwise the uninterrupted search's, tested); None: no checkpoint. It must
            belong to the same row and settings against the same controller (the caller's to keep apart: the
            sweep names it after its job).

    Returns:
        The best candidate, every candidate and the best one's search records.

    Raises:
        ConfigError: a checkpoint of another row or other settings.
    """
    config = config or SearchConfig()
    start = time.time()
    horizon = _horizon(env)
    space = AttackSearch(row, config, horizon, env.sim.ctrl_hz)
    _disjoint(env, config)
    rng = np.random.default_rng([config.seed, 1])  # the search's own draws, apart from the missions' seed
    state = _SearchState(space.null(), np.full(space.dim, config.init_std), [], [], [], 0, 0.0)
    if checkpoint is not None and Path(checkpoint).exists():
        state = _SearchState.load(Path(checkpoint), space, rng)
    mean, std, xs_all, candidates, best_records = state.mean, state.std, state.xs, state.candidates, state.best_records
    generation = state.generation
    while len(candidates) < config.budget:
        size = min(config.population, config.budget - len(candidates))
        xs = np.clip(mean + std * rng.standard_normal((size, space.dim)), 0.0, 1.0)
        if generation == 0:
            xs[0] = space.null()
        scores = []
        windows = [space.window(x) for x in xs]
        flown = evaluate_windows(controller, env, windows, config.missions, config.seed, config.settle_s)
        for x, window, records in zip(xs, windows, flown, strict=True):
            objective, crash, drift, success = _score(records, config.drift_weight)
            cand = Candidate(len(candidates), generation, window, objective, crash, drift, success)
            if not candidates or objective > max(c.objective for c in candidates):
                best_records = records
            candidates.append(cand)
            xs_all.append(x)
            scores.append(objective)
            if progress is not None:
                progress(cand)
        n_elite = max(1, math.ceil(config.elite_frac * size))
        elite = xs[np.argsort(-np.asarray(scores), kind="stable")[:n_elite]]
        a = config.smoothing
        mean = a * elite.mean(axis=0) + (1 - a) * mean
        std = np.maximum(a * elite.std(axis=0) + (1 - a) * std, config.min_std)
        generation += 1
        if checkpoint is not None:
            _SearchState(mean, std, xs_all, candidates, best_records, generation,
                         state.elapsed_s + time.time() - start).save(Path(checkpoint), space, rng)
    best = max(candidates, key=lambda c: (c.objective, -c.index))
    return SearchResult(row=row, config=config, best=best, candidates=candidates, best_records=best_records,
                        wall_s=state.elapsed_s + time.time() - start, horizon_s=horizon, centre=space.window(mean))


@dataclass
class _SearchState:
    """What a search resumes from (:func:`search_attack`'s ``checkpoint``): the search distribution, every
    candidate's parameters and scores, the best one's records, the generations done, and the seconds spent."""

    mean: np.ndarray
    std: np.ndarray
    xs: list[np.ndarray]
    candidates: list[Candidate]
    best_records: list[EpisodeRecord]
    generation: int
    elapsed_s: float

    def save(self, path: Path, space: AttackSearch, rng: np.random.Generator) -> None:
        """Write the state of the search of ``space`` with ``rng``'s draws (JSON; floats exactly, as Python writes
        them) atomically: a crash leaves the last one. :meth:`load` reads it back."""
        data = {
            "made_by": "asgard.eval.search.search_attack checkpoint", "row": to_plain(space.row),
            "search": to_plain(space.config), "generation": self.generation, "elapsed_s": self.elapsed_s,
            "mean": self.mean.tolist(), "std": self.std.tolist(), "rng": rng.bit_generator.state,
            "candidates": [{"x": x.tolist(), **{k: v for k, v in asdict(c).items() if k != "window"}}
                           for x, c in zip(self.xs, self.candidates, strict=True)],
            "best_records": [asdict(r) for r in self.best_records],
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, allow_nan=True))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path, space: AttackSearch, rng: np.random.Generator) -> _SearchState:
        """The state saved at ``path`` for the search of ``space`` (its row and settings, checked), with ``rng``
        set to the saved draws (the search's own generator)."""
        data = json.loads(path.read_text())
        for name, want in (("row", to_plain(space.row)), ("search", to_plain(space.config))):
            if data.get(name) != json.loads(json.dumps(want)):
                raise ConfigError(f"search checkpoint {path}: its {name} is {data.get(name)!r}, this search's "
                                  f"{want!r}; it belongs to another search (delete it, or give another path)")
        rng.bit_generator.state = data["rng"]
        xs = [np.asarray(c.pop("x"), dtype=np.float64) for c in data["candidates"]]
        candidates = [Candidate(window=space.window(x), **c) for x, c in zip(xs, data["candidates"], strict=True)]
        return cls(np.asarray(data["mean"], dtype=np.float64), np.asarray(data["std"], dtype=np.float64), xs,
                   candidates, [EpisodeRecord(**r) for r in data["best_records"]], int(data["generation"]),
                   float(data["elapsed_s"]))


def records_json(records: list[EpisodeRecord]) -> str:
    """The records as one JSON string (NaN written as NaN): equal strings, identical records."""
    return json.dumps([asdict(r) for r in records], allow_nan=True)
