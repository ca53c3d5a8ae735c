"""Run controllers on batches of missions and keep one record per episode.

Each of the N envs flies exactly one episode (envs that finish early keep stepping, but what follows is not
recorded), so a call with ``episodes = N`` is one batched run. Tables are rebuilt from the records.
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from asgard.attacks import AttackSamplerConfig, AttackWindow, BatchWindows, windows_to_batch
from asgard.defences.protocol import Defence, PolicyOutput, can_take_rows
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval.metrics import closest_final_approach, distance_to_path, pooled_restore_ratio
from asgard.tasks.missions import MissionBatch
from asgard.tasks.waypoint import CRASH_KINDS


class Controller(Protocol):
    """What the evaluator drives: batched, possibly recurrent, possibly with a defence after the attack point.

    The same protocol is flown by ``asgard fly`` and the deployed pipeline (:mod:`asgard.deploy.onboard`); the
    action path is :mod:`asgard.defences.protocol`'s.
    """

    defence: Defence | None
    """The defence applied to the received action (the monitor), or None (the received action executes)."""

    def reset(self, mask: np.ndarray) -> None:
        """Clear the memory of the envs in ``mask`` (new episodes), the defence's included."""

    def act(self, obs: np.ndarray, privileged: np.ndarray | None = None) -> PolicyOutput:
        """The clean actions (N, 4) for observations (N, 20) and the defence's context; ``privileged`` x_t
        (N, 11) is for teachers only."""

    # optional: ``take_rows(rows)`` keeps only the envs ``rows`` (indices; a repeated one is copied) and their
    # memory, the defence's included; with it the evaluator stops flying finished episodes (:data:`COMPACT_FRACTION`)
    # and forks episodes (:func:`evaluate_forks`)


COMPACT_FRACTION: float = 0.75
"""The evaluator drops finished episodes' envs from its batch once the envs still flying are at most this share
of the batch (then the batch is those envs, and so on), where the controller and its defence can drop envs
(``take_rows``: :func:`~asgard.defences.protocol.can_take_rows`) and no ``on_step`` hook needs every row; 0: never.
Records are the same either way, bitwise (tested): the controllers are batch invariant and the simulator
row-wise, so a drone flies the same in a smaller batch. Measured gains in docs/benchmarks.md."""

StepHook = Callable[[int, np.ndarray, dict[str, Any], np.ndarray], None]
"""``on_step(step, obs, info, recording)`` of :func:`evaluate`."""


@dataclass
class EpisodeRecord:
    """The outcome of one evaluated episode."""

    episode: int
    """Index of the episode in the evaluation (= env index)."""
    seed: int
    """Seed of the evaluation batch."""
    mission: str
    """Mission label."""
    attack_label: int
    """Attack class of the episode's window (0: none)."""
    success: bool
    """Final waypoint reached within the env's success radius, no crash, before the time limit."""
    success_5m: bool
    """Came within 5 m of the final waypoint (while it was the target) before any crash or the time limit."""
    crash: bool
    """The episode ended in a crash."""
    crash_kind: str
    """none, ground, out_of_volume, over_tilt or numerical."""
    timeout: bool
    """The time limit ended the episode."""
    length_s: float
    """Episode length, s."""
    episode_return: float
    """Sum of rewards."""
    drift_attack_m: float
    """Mean distance to the mission path over the attacked steps, m (NaN if no step was attacked)."""
    drift_all_m: float
    """Mean distance to the mission path over the whole episode, m."""
    max_drift_m: float
    """Largest distance to the mission path, m."""
    waypoints_reached: int
    """Waypoints reached (the final one included on success)."""
    restore_ratio: float
    """Defence quality on attacked steps: sum |executed - clean| / sum |received - clean| (1: no defence,
    0: perfect restoration; NaN if no step was attacked)."""
    attack_bias_sum: float
    """sum |received - clean| over the attacked steps and channels (action units x steps; 0 if none): this
    episode's weight in the pooled restore ratio of many episodes (:func:`asgard.eval.pooled_restore_ratio`)."""
    passthrough_err: float
    """Mean |executed - received| per channel on clean steps (0: the defence leaves clean actions alone)."""


def evaluate(
    controller: Controller,
    env_config: EnvConfig,
    episodes: int,
    seed: int = 0,
    max_steps: int | None = None,
    on_step: StepHook | None = None,
) -> list[EpisodeRecord]:
    """Fly ``episodes`` episodes in one batch and return their records.

    Args:
        controller: the controller (policy plus optional defence).
        env_config: env settings (its ``num_envs`` is replaced by ``episodes``).
        episodes: number of episodes (= parallel envs).
        seed: env seed (missions and attack windows are drawn from it).
        max_steps: optional cap on the steps simulated (default: the longest time limit); an episode still
            flying at the cap is a time-out whose length, return and waypoints are what it flew until then.
        on_step: called after every step as ``on_step(step, obs, info, recording)``; ``recording`` (N,) marks the
            envs whose episode this step belongs to and did not end on it (their ``obs`` is this episode's).
    """
    env = WaypointEnv(replace(env_config, num_envs=episodes))
    obs, info = env.reset(seed=seed)
    return _fly(controller, env, obs, info, seed, max_steps, on_step)


def evaluate_cells(
    controller: Controller,
    env_configs: Sequence[EnvConfig],
    episodes: int,
    seed: int = 0,
    max_steps: int | Sequence[int | None] | None = None,
    on_step: Sequence[StepHook | None] | None = None,
    on_batch_step: StepHook | None = None,
) -> list[list[EpisodeRecord]]:
    """Fly several cells of one controller as one batch: cell g is ``evaluate(controller, env_configs[g],
    episodes, seed, max_steps, on_step[g])``, and its records are exactly those (tested bitwise).

    Each cell's missions and attack windows are drawn by an env of its own config and seed, as :func:`evaluate`
    draws them, and then flown side by side in one env of ``len(env_configs) * episodes`` drones. The configs
    may differ only in what is drawn at an episode's start (the attack sampler or an explicit window); the
    controllers are batch invariant (:mod:`asgard.nets.invariant`) and the simulator is row-wise, so a drone flies
    the same in either batch. One batch of many drones costs far less per drone-step than many small ones
    (measured, 2-core Xeon: a deployed student 612 us per drone-step at 32 drones, 139 us at 480).

    Args:
        controller: the controller (policy plus optional defence), shared by the cells.
        env_configs: one env config per cell (their ``num_envs`` is replaced by ``episodes``).
        episodes: missions per cell.
        seed: env seed of every cell (missions and attack windows are drawn from it, per cell).
        max_steps: optional cap on the steps simulated, as in :func:`evaluate`: one for every cell, or one per cell
            (None entries: uncapped), each cell's episodes cut at its own cap as if flown alone.
        on_step: optional per-cell step hooks (None entries allowed), each called with its cell's rows only, on
            the steps it is called on when its cell flies alone (not after its cell's last episode ended).
        on_batch_step: optional hook called at every step of the whole batch with all its rows (cell g's are
            rows ``g * episodes`` on), before the per-cell hooks, until the batch's last episode ended; for a
            consumer that must see every row at every step (:func:`asgard.eval.detector.evaluate_cells_detection`).

    Raises:
        ConfigError: no cells, hooks or caps of another count, or configs that differ in more than ``attack`` and
            ``attack_window``.
    """
    configs = [replace(c, num_envs=episodes) for c in env_configs]
    if not configs:
        raise ConfigError("evaluate_cells: env_configs is empty; give at least one cell")
    hooks = list(on_step) if on_step is not None else [None] * len(configs)
    if len(hooks) != len(configs):
        raise ConfigError(f"evaluate_cells: {len(hooks)} on_step hooks for {len(configs)} cells; give one per cell")
    caps = list(max_steps) if isinstance(max_steps, Sequence) else [max_steps] * len(configs)
    if len(caps) != len(configs):
        raise ConfigError(f"evaluate_cells: {len(caps)} max_steps for {len(configs)} cells; give one per cell")
    base = configs[0]
    for c in configs[1:]:
        if replace(c, attack=base.attack, attack_window=base.attack_window) != base:
            raise ConfigError("evaluate_cells: the cells' env configs may differ only in `attack` and "
                              "`attack_window` (what an episode's start draws); fly cells with other differences "
                              "separately")
    if len(configs) == 1:
        alone = hooks[0] if on_batch_step is None else _both(on_batch_step, hooks[0])
        return [evaluate(controller, configs[0], episodes, seed, caps[0], alone)]
    drawn = []
    for c in configs:
        alone = WaypointEnv(c)
        alone.reset(seed=seed)
        assert alone.missions is not None
        drawn.append((alone.missions, alone.injector.windows))
    n = episodes * len(configs)
    env = WaypointEnv(replace(base, num_envs=n))
    obs, info = env.reset_given(seed, MissionBatch.concat([m for m, _ in drawn]),
                                BatchWindows.concat([w for _, w in drawn]))
    cells = [slice(g * episodes, (g + 1) * episodes) for g in range(len(configs))]
    uncapped = int(env.task.time_limit.max())
    cell_limits = [uncapped if c is None else int(c) for c in caps]
    finished = [False] * len(configs)

    def each_cell(step: int, obs: np.ndarray, info: dict[str, Any], recording: np.ndarray) -> None:
        if on_batch_step is not None:
            on_batch_step(step, obs, info, recording)
        # a cell's hook is called on exactly the steps it is called on alone: until its cap, and not after the
        # step on which its last episode ended (alone, the loop stops there)
        for g, (rows, hook) in enumerate(zip(cells, hooks, strict=True)):
            if hook is not None and not finished[g] and step < cell_limits[g]:
                hook(step, obs[rows], _info_rows(info, rows, n), recording[rows])
                finished[g] = not recording[rows].any()

    limits = np.repeat(cell_limits, episodes)
    wanted = any(hooks) or on_batch_step is not None
    records = _fly(controller, env, obs, info, seed, limits, each_cell if wanted else None)
    return [[replace(r, episode=r.episode - rows.start) for r in records[rows]] for rows in cells]


def evaluate_forks(
    controller: Controller,
    env_config: EnvConfig,
    windows: Sequence[AttackWindow],
    episodes: int,
    seed: int = 0,
    max_steps: Sequence[int | None] | None = None,
) -> list[list[EpisodeRecord]]:
    """Cell g is ``evaluate(controller, replace(env_config, attack_window=windows[g]), episodes, seed,
    max_steps[g])``, and its records are exactly those (tested bitwise), as in :func:`evaluate_cells`; but the
    flight before each window is flown once per mission instead of once per cell.

    The missions fly clean from their start; when they reach window g's first step, each mission still flying is
    copied into cell g's episode (:class:`Fork`, :meth:`~asgard.envs.WaypointEnv.fork`), and one that has already
    ended gives its record (a window that never started changes nothing). The adaptive attacker flies a
    generation's candidates this way (:func:`asgard.eval.search.evaluate_windows`): their windows start anywhere
    in the flight, and the clean part before them was a large share of a generation's drone-steps. A controller
    whose memory cannot be copied (no ``take_rows``: :func:`~asgard.defences.protocol.can_take_rows`) flies the
    cells as :func:`evaluate_cells` does.

    Args:
        controller: the controller (policy plus optional defence), shared by the cells.
        env_config: the env of every cell but its window (its own ``attack`` is not flown).
        windows: one attack window per cell.
        episodes: missions per cell.
        seed: env seed of every cell.
        max_steps: optional cap per cell (None entries: uncapped), each >= 1.

    Raises:
        ConfigError: no windows, caps of another count or below 1, or an env whose injector is not a plain one.
    """
    if not windows:
        raise ConfigError("evaluate_forks: windows is empty; give at least one cell")
    caps = list(max_steps) if max_steps is not None else [None] * len(windows)
    if len(caps) != len(windows):
        raise ConfigError(f"evaluate_forks: {len(caps)} max_steps for {len(windows)} windows; give one per window")
    for cap in caps:
        if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int | np.integer) or cap < 1):
            raise ConfigError(f"evaluate_forks: max_steps entry {cap!r} must be None or an integer >= 1")
    if not can_take_rows(controller):
        return evaluate_cells(controller, [replace(env_config, attack_window=w) for w in windows], episodes, seed,
                              caps)
    clean = replace(env_config, num_envs=episodes, attack=AttackSamplerConfig(p_attack=0.0, presets=()),
                    attack_window=None)
    env = WaypointEnv(clean)
    obs, info = env.reset(seed=seed)
    uncapped = int(env.task.time_limit.max())
    limits = [uncapped if c is None else int(c) for c in caps]
    forks = []
    for w, cap in zip(windows, limits, strict=True):
        batch = windows_to_batch([w] * episodes, clean.sim.ctrl_hz)
        start = int(batch.start_step[0]) if batch.hold_steps[0] == 0 else 0  # a replay records from step 0
        forks.append(Fork(min(start, cap - 1), np.arange(episodes), batch))  # a flight cut before its window
    # the clean flights are needed until the last copy is made; their own records are not returned
    trunk = max(f.step for f in forks) + 1
    records = _fly(controller, env, obs, info, seed, np.repeat([trunk] + limits, episodes), None, forks)
    return [[replace(r, episode=r.episode - (g + 1) * episodes) for r in records[(g + 1) * episodes:
                                                                                 (g + 2) * episodes]]
            for g in range(len(windows))]


def _both(first: StepHook, second: StepHook | None) -> StepHook:
    """A hook that calls ``first``, then ``second`` (if any), with the same arguments."""
    def hook(step: int, obs: np.ndarray, info: dict[str, Any], recording: np.ndarray) -> None:
        first(step, obs, info, recording)
        if second is not None:
            second(step, obs, info, recording)
    return hook


def _info_rows(info: dict[str, Any], rows: slice, n: int) -> dict[str, Any]:
    """``info`` with every per-env array (leading dimension ``n``) cut to ``rows``, nested dicts too."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, dict):
            out[k] = _info_rows(v, rows, n)
        elif isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            out[k] = v[rows]
        else:
            out[k] = v
    return out


@dataclass(frozen=True)
class Fork:
    """Episodes that begin as copies of others (:func:`evaluate_forks`): when the batch's first episodes have
    flown ``step`` control steps, episode ``sources[j]`` is copied (its env, its controller's memory and its record
    so far) into a new episode that flies on under row j of ``windows`` (:meth:`~asgard.envs.WaypointEnv.fork`);
    a source that has already ended gives its record as the copy's."""

    step: int
    """Control steps flown when the sources are copied (>= 0)."""
    sources: np.ndarray
    """(K,) the episodes copied: indices of the batch's first episodes (the env's rows at its reset)."""
    windows: BatchWindows
    """K rows: each copy's attack window."""


def _fly(controller: Controller, env: WaypointEnv, obs: np.ndarray, info: dict[str, Any], seed: int,
         max_steps: int | np.ndarray | None, on_step: StepHook | None,
         forks: Sequence[Fork] = ()) -> list[EpisodeRecord]:
    """The evaluation loop over a freshly reset ``env``: one record per env (its first episode), then one per
    ``forks`` copy, in order. ``max_steps``: None, one cap, or a cap per record; an episode still flying at its
    cap is cut there as a time-out.

    Finished episodes' envs are dropped from the batch (:data:`COMPACT_FRACTION`) where nothing needs every row,
    and forks append rows: ``rows`` maps the batch's rows to the records they fly, and the per-record sums below are
    indexed by it."""
    first = env.num_envs
    origin = np.concatenate([np.arange(first)] + [f.sources for f in forks])  # the mission each record flies
    episodes = origin.size
    controller.reset(np.ones(first, dtype=bool))
    missions = env.missions
    assert missions is not None
    path = np.concatenate([missions.start[:, None], missions.waypoints], axis=1)[origin]
    count = (missions.count + 1)[origin]
    last_idx = (missions.count - 1)[origin]
    names = [missions.names[i] for i in origin]
    final_wp = missions.waypoints[origin, last_idx]
    labels = np.concatenate([env.injector.windows.label] + [f.windows.label for f in forks])
    live = np.arange(episodes) < first  # the records being flown (a fork's once it is copied)
    rows = np.arange(first)  # the record each row of the batch flies
    compact = on_step is None and COMPACT_FRACTION > 0 and can_take_rows(controller)
    sums: dict[str, np.ndarray] = {k: np.zeros(episodes) for k in ("drift_att", "n_att", "drift_all", "n_all")}
    max_drift = np.zeros(episodes)
    min_final = np.full(episodes, np.inf)
    rec: dict[str, Any] = {}
    err = {k: np.zeros(episodes) for k in ("restore_num", "restore_den", "pass_num", "pass_n")}
    limits = np.broadcast_to(np.asarray(int(env.task.time_limit.max()) if max_steps is None else max_steps),
                             (episodes,))
    pending: dict[int, list[tuple[int, Fork]]] = {}
    offset = first
    for f in forks:
        pending.setdefault(f.step, []).append((offset, f))
        offset += f.sources.size

    def copy(f: Fork, start: int) -> None:
        """Make ``f``'s records copies of its sources' (their env rows and memory too, where still flying)."""
        nonlocal obs, info, rows
        new = start + np.arange(f.sources.size)
        for values in (*sums.values(), *err.values(), *rec.values(), max_drift, min_final):
            values[new] = values[f.sources]
        flying = live[f.sources]
        live[new] = flying
        if flying.any():
            where = np.full(episodes, -1)
            where[rows] = np.arange(rows.size)
            src = where[f.sources[flying]]
            grown = np.concatenate([np.arange(rows.size), src])
            info = {"privileged": env.fork(src, f.windows.take(flying))}
            controller.take_rows(grown)
            obs, rows = obs[grown], np.concatenate([rows, new[flying]])

    def record(key: str, where: np.ndarray, values: np.ndarray) -> None:
        rec.setdefault(key, np.zeros(episodes, dtype=np.asarray(values).dtype))
        rec[key][rows[where]] = values

    for step in range(int(limits.max())):
        for start, f in pending.pop(step, ()):
            copy(f, start)
        out = controller.act(obs, info["privileged"])
        obs, _, term, trunc, info = env.step(out.clean, controller.defence, out.context)
        clean, executed, received = info["clean_action"], info["executed_action"], info["received_action"]
        lv = live[rows]
        attacked_step = info["attack_active"] & lv
        clean_step = ~info["attack_active"] & lv
        err["restore_num"][rows] += np.where(attacked_step, np.abs(executed - clean).sum(1), 0.0)
        err["restore_den"][rows] += np.where(attacked_step, np.abs(received - clean).sum(1), 0.0)
        err["pass_num"][rows] += np.where(clean_step, np.abs(executed - received).sum(1) / 4, 0.0)
        err["pass_n"][rows] += clean_step
        d = distance_to_path(info["position"], path[rows], count[rows])
        sums["drift_att"][rows] += np.where(attacked_step, d, 0.0)
        sums["n_att"][rows] += attacked_step
        sums["drift_all"][rows] += np.where(lv, d, 0.0)
        sums["n_all"][rows] += lv
        max_drift[rows] = np.where(lv, np.maximum(max_drift[rows], d), max_drift[rows])
        on_last = lv & (env.task.target_idx >= last_idx[rows]) | (lv & info["success"])
        min_final[rows] = closest_final_approach(min_final[rows], info["position"], final_wp[rows], on_last,
                                                 info["crash_kind"] != 0)
        done = (term | trunc) & lv
        if on_step is not None:
            on_step(step, obs, info, lv & ~done)
        if np.any(done):
            ep = info["episode"]
            for k in ("return", "length", "success", "crash_kind", "truncated", "waypoints_reached"):
                record(k, done, ep[k][done])
            live[rows[done]] = False
            controller.reset(done)
        capped = live[rows] & (limits[rows] <= step + 1)
        if capped.any():  # at their cap: count them as time-outs, with what they flew (live episodes never
            # restarted, so the env's running episode is theirs); their rows fly on, unrecorded
            record("truncated", capped, np.ones(int(capped.sum()), dtype=bool))
            record("return", capped, env.episode_return[capped])
            record("length", capped, env.task.step_count[capped])
            record("waypoints_reached", capped, env.task.target_idx[capped])
            live[rows[capped]] = False
        if not live.any():
            for start, f in (x for later in sorted(pending) for x in pending[later]):
                copy(f, start)  # their sources have all ended: the copies are their records
            break
        if compact:
            keep = np.flatnonzero(live[rows])
            if keep.size <= COMPACT_FRACTION * rows.size:  # drop the finished rows: the rest fly on alone
                env.take_rows(keep)
                controller.take_rows(keep)
                obs, info, rows = obs[keep], {"privileged": info["privileged"][keep]}, rows[keep]
    hz = env.config.sim.ctrl_hz
    out = []
    for i in range(episodes):
        kind = int(rec.get("crash_kind", np.zeros(episodes, dtype=int))[i])
        crash = kind != 0
        out.append(
            EpisodeRecord(
                episode=i,
                seed=seed,
                mission=names[i],
                attack_label=int(labels[i]),
                success=bool(rec.get("success", np.zeros(episodes, bool))[i]),
                success_5m=bool(min_final[i] <= 5.0),
                crash=crash,
                crash_kind=CRASH_KINDS[kind],
                timeout=bool(rec.get("truncated", np.zeros(episodes, bool))[i]),
                length_s=float(rec.get("length", np.zeros(episodes))[i]) / hz,
                episode_return=float(rec.get("return", np.zeros(episodes))[i]),
                drift_attack_m=float(sums["drift_att"][i] / sums["n_att"][i]) if sums["n_att"][i] else float("nan"),
                drift_all_m=float(sums["drift_all"][i] / max(sums["n_all"][i], 1)),
                max_drift_m=float(max_drift[i]),
                waypoints_reached=int(rec.get("waypoints_reached", np.zeros(episodes, int))[i]),
                restore_ratio=float(err["restore_num"][i] / err["restore_den"][i]) if err["restore_den"][i] > 0
                else float("nan"),
                attack_bias_sum=float(err["restore_den"][i]),
                passthrough_err=float(err["pass_num"][i] / max(err["pass_n"][i], 1)),
            )
        )
    return out


def evaluate_seeds(controller: Controller, env_config: EnvConfig, episodes: int, seeds: Sequence[int],
                   max_steps: int | None = None) -> list[EpisodeRecord]:
    """:func:`evaluate` once per seed (a batch of ``episodes`` missions each); the records of all batches."""
    if len(seeds) == 0:
        raise ConfigError("evaluate_seeds: seeds is empty; give at least one evaluation seed")
    return [r for seed in seeds for r in evaluate(controller, env_config, episodes, int(seed), max_steps)]


def write_records(records: list[EpisodeRecord], path: Path) -> None:
    """Write records as CSV (one row per episode)."""
    rows = [asdict(r) for r in records]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def read_records(path: Path) -> list[EpisodeRecord]:
    """Read records written by :func:`write_records`."""
    kinds = {f.name: f.type for f in fields(EpisodeRecord)}
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            vals = {}
            for k, v in row.items():
                t = kinds[k]
                vals[k] = (v == "True") if t in ("bool", bool) else int(v) if t in ("int", int) else \
                    float(v) if t in ("float", float) else v
            out.append(EpisodeRecord(**vals))
    return out


def summarize(records: list[EpisodeRecord]) -> dict[str, float]:
    """Success rate, crash rate (and per kind), and drift over a list of records."""
    n = len(records)
    rows = [asdict(r) for r in records]
    out = {
        "episodes": float(n),
        "success_rate": sum(r["success"] for r in rows) / n,
        "success_rate_5m": sum(r["success_5m"] for r in rows) / n,
        "crash_rate": sum(r["crash"] for r in rows) / n,
        "timeout_rate": sum(r["timeout"] for r in rows) / n,
        "drift_all_m": float(np.mean([r["drift_all_m"] for r in rows])),
        "mean_return": float(np.mean([r["episode_return"] for r in rows])),
    }
    att = [r["drift_attack_m"] for r in rows if np.isfinite(r["drift_attack_m"])]
    out["drift_attack_m"] = float(np.mean(att)) if att else float("nan")
    out["restore_ratio"] = pooled_restore_ratio([r["restore_ratio"] for r in rows],
                                                [r["attack_bias_sum"] for r in rows])
    out["passthrough_err"] = float(np.mean([r["passthrough_err"] for r in rows]))
    for kind in CRASH_KINDS[1:]:
        out[f"crash_rate_{kind}"] = sum(r["crash_kind"] == kind for r in rows) / n
    return out
