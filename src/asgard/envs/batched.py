"""The batched waypoint env: N drones, one call per control step, masked auto-reset.

Per step (the action path of :mod:`asgard.defences.protocol`): the clean action -> the attack injector (the
received action) -> an optional :class:`~asgard.defences.Defence` (the executed action) -> velocity PID and
physics -> task (reward terms, episode ends). ``EnvConfig.threat`` (:mod:`asgard.threat`) decides what the
defence may read (``blind-monitor``: the sensed state only, no latent) and what the next observation shows as the
previous command (``echo``: the received action). Where an episode ends the returned
observation is already the next episode's first; the finished one's is in ``info["final_obs"]``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from asgard.attacks import PRIVILEGED_DIM, AttackInjector, AttackSampler, BatchWindows, windows_to_batch
from asgard.defences.protocol import Defence, DefenceContext, apply_defence
from asgard.envs.config import EnvConfig
from asgard.errors import ConfigError, check_rows
from asgard.sim.simulator import Simulator
from asgard.sim.state import SimState
from asgard.tasks.missions import MissionBatch, MissionGenerator
from asgard.tasks.waypoint import CRASH_KINDS, OBS_DIM, REWARD_TERMS, WaypointTask

_TASK_ARRAYS = ("target_idx", "step_count", "time_limit", "prev_pos", "prev_action", "remaining", "prev_togo",
                "prev_observed")
_MISSION_ARRAYS = ("start", "waypoints", "count", "volume_low", "volume_high", "nominal_s")

class WaypointEnv:
    """Batched waypoint-following env under action-space attacks (see the module docstring)."""

    act_dim = 4
    obs_dim = OBS_DIM
    priv_dim = PRIVILEGED_DIM
    episode_keys: tuple[str, ...] = (
        "done", "return", "length", "success", "crash", "truncated", "waypoints_reached", "attacked",
        *(f"crash/{k}" for k in CRASH_KINDS[1:]), *(f"reward/{k}" for k in REWARD_TERMS), "crash_kind",
    )
    """Keys of ``info["episode"]`` (arrays (N,), valid where ``done``)."""

    def __init__(self, config: EnvConfig | None = None, injector: AttackInjector | None = None) -> None:
        """``injector``: the attack point (default: a plain :class:`AttackInjector` for the config's windows; a
        :class:`~asgard.attacks.learned.LearnedAttackInjector` adds a learned adversary), for ``num_envs`` envs
        at the config's control rate."""
        self.config = cfg = config or EnvConfig()
        self.num_envs = n = cfg.num_envs
        self.sim = Simulator(cfg.sim)
        self.generator = MissionGenerator(cfg.mission, cfg.missions or None)
        self.task = WaypointTask(cfg.task, n, cfg.sim.ctrl_hz)
        self.sampler = AttackSampler(cfg.attack, cfg.sim.ctrl_hz)
        self.injector = AttackInjector(n, cfg.sim.ctrl_hz) if injector is None else injector
        if (self.injector.num_envs, self.injector.ctrl_hz) != (n, cfg.sim.ctrl_hz):
            raise ConfigError(f"injector is for {self.injector.num_envs} envs at {self.injector.ctrl_hz} Hz; the env "
                              f"has {n} envs at {cfg.sim.ctrl_hz} Hz")
        self.rng = np.random.default_rng()
        self.state: SimState | None = None
        self.missions: MissionBatch | None = None
        self._ep_return = np.zeros(n)
        self._ep_terms = {k: np.zeros(n) for k in REWARD_TERMS}
        self._episode_index = np.zeros(n, dtype=np.int64)

    @property
    def episode_return(self) -> np.ndarray:
        """(N,) the sum of rewards of each env's running episode so far (a copy)."""
        return self._ep_return.copy()

    # ---- episode starts ----
    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in every env; ``seed`` reseeds the env's generator (same seed, same episodes)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return self._begin(self.generator.sample(self.rng, self.num_envs))

    def reset_given(self, seed: int, missions: MissionBatch,
                    windows: BatchWindows) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in every env with the given missions and attack windows (N rows each), as if
        :meth:`reset` had drawn them; ``seed`` seeds the generator later restarts draw from.

        The evaluator flies several cells in one batch this way (:func:`asgard.eval.evaluate_cells`): each
        cell's missions and windows are what its own env drew, so its episodes are the ones it flies alone.
        """
        n = self.num_envs
        if missions.start.shape[0] != n or windows.num_envs != n:
            raise ConfigError(f"reset_given: {missions.start.shape[0]} missions and {windows.num_envs} windows for "
                              f"{n} envs; give one of each per env")
        self.rng = np.random.default_rng(seed)
        return self._begin(missions, windows)

    def _begin(self, missions: MissionBatch,
               windows: BatchWindows | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Every env starts its first episode on ``missions``, hovering at the start (windows drawn unless given)."""
        self.missions = missions
        self.state = self.sim.hover_state(missions.start)
        self._episode_index[:] = 0
        self._start(np.ones(self.num_envs, dtype=bool), windows)
        obs = self.task.observe(self.state)
        return obs, {"privileged": self._privileged(), "reference": self.task.target()}

    def _start(self, mask: np.ndarray, windows: BatchWindows | None = None) -> None:
        """(Re)start the episodes in ``mask``: missions and state must already be in place for them; their attack
        windows are drawn unless given."""
        assert self.missions is not None and self.state is not None
        self.task.reset(mask, self.missions, self.state)
        self.injector.reset(mask, self._windows(mask) if windows is None else windows)
        self._ep_return[mask] = 0.0
        for v in self._ep_terms.values():
            v[mask] = 0.0

    def _windows(self, mask: np.ndarray) -> BatchWindows:
        assert self.missions is not None
        k = int(mask.sum())
        if self.config.attack_window is not None:
            return windows_to_batch([self.config.attack_window] * k, self.config.sim.ctrl_hz)
        return self.sampler.sample(self.rng, self.missions.nominal_s[mask])

    def _restart(self, mask: np.ndarray) -> None:
        assert self.missions is not None and self.state is not None
        k = int(mask.sum())
        fresh = self.generator.sample(self.rng, k)
        self.missions.set(mask, fresh)
        self.state.reset(mask, self.sim.hover_state(fresh.start))
        self._episode_index[mask] += 1
        self._start(mask)

    def _privileged(self) -> np.ndarray:
        """(N, PRIVILEGED_DIM) privileged attack info x_t for the step about to be taken."""
        return self.injector.apply(np.zeros((self.num_envs, 4)), self.task.step_count, commit=False).privileged

    # ---- stepping ----
    def step(
        self, clean: np.ndarray, defence: Defence | None = None, context: DefenceContext | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every env by one control step.

        Args:
            clean: (N, 4) the policy's clean actions [pitch, roll, thrust, gain]. A NaN/inf row ends that
                episode as a numerical crash; the other envs are unaffected.
            defence: optional defence applied to the received (possibly attacked) action; its output executes.
            context: what the defence may read this step (the controller's ``PolicyOutput.context``); required
                with a defence.

        Returns:
            obs (N, 20) float32, reward (N,) float32, terminated (N,), truncated (N,), info (``clean_action``,
            ``received_action``, ``executed_action`` (N, 4), the attack's ``attack_active``, ``attack_bias``,
            ``attack_label``, ...).
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        n = self.num_envs
        action = np.asarray(clean, dtype=np.float64)
        if action.shape != (n, 4):
            raise ConfigError(f"clean action has shape {action.shape}; expected ({n}, 4)")
        bad = ~np.all(np.isfinite(action), axis=1)
        inj = self.injector.apply(np.where(bad[:, None], 0.0, action), self.task.step_count)
        threat = self.config.threat
        executed = inj.received if defence is None else \
            apply_defence(defence, inj.received, threat.defence_context(context))
        info: dict[str, Any] = {}
        if self.config.clean_next_state:
            info["state_before"] = self.state.kinematics().astype(np.float32)
            # the clean counterfactual (the policy's own action) and the real step, as one batch of 2N
            # independent drones: one simulator pass instead of two, the same numbers (tested)
            both = SimState.stack((self.state, self.state))
            faults = self.sim.step(both, np.concatenate([np.where(bad[:, None], 0.0, action), executed]),
                                   on_nonfinite="flag")
            info["clean_next_state"] = both.kinematics()[:n].astype(np.float32)
            self.state = both.select(np.s_[n:])
            fault = faults[n:] | bad
        else:
            fault = self.sim.step(self.state, executed, on_nonfinite="flag") | bad
        out = self.task.evaluate(self.state, action, fault, observed=threat.observed_prev_action(action, inj.received))
        self._ep_return += out.reward
        for k, v in out.terms.items():
            self._ep_terms[k] += v
        obs = self.task.observe(self.state)
        done = out.terminated | out.truncated
        info.update(
            clean_action=action,
            received_action=inj.received,
            executed_action=executed,
            attack_active=inj.active,
            attack_bias=inj.bias_now,
            attack_label=inj.label,
            step_privileged=inj.privileged,
            tracking_error=out.tracking_error,
            crash_kind=out.crash,
            success=out.success,
            position=self.state.pos.copy(),
            reference=self.task.target(),
            reward_terms=out.terms,
        )
        if np.any(done):
            info["final_obs"] = obs.copy()
            info["final_privileged"] = self._privileged()
            info["episode"] = {
                "done": done,
                "return": self._ep_return.copy(),
                "length": self.task.step_count.copy(),
                "success": out.success.copy(),
                "crash": out.crash != 0,
                "truncated": out.truncated.copy(),
                "waypoints_reached": self.task.target_idx + out.success,
                "attacked": self.injector.windows.attacked.copy(),
                **{f"crash/{k}": out.crash == code for code, k in enumerate(CRASH_KINDS) if code},
                **{f"reward/{k}": v.copy() for k, v in self._ep_terms.items()},
                "crash_kind": out.crash.copy(),
            }
            self._restart(done)
            obs[done] = self.task.observe(self.state)[done]
        info["privileged"] = self._privileged()
        return obs, out.reward, out.terminated, out.truncated, info

    # ---- exact save/restore (for resumable training) ----
    def state_dict(self) -> dict[str, Any]:
        """Everything that determines the future of the env: arrays and JSON values only (no pickle)."""
        if self.state is None or self.missions is None:
            raise RuntimeError("call reset() before state_dict()")
        w = self.injector.windows
        return {
            "sim": {f.name: getattr(self.state, f.name).copy() for f in dataclasses.fields(self.state)},
            "task": {k: getattr(self.task, k).copy() for k in _TASK_ARRAYS},
            "missions": {**{k: getattr(self.missions, k).copy() for k in _MISSION_ARRAYS},
                         "names": list(self.missions.names)},
            "windows": {f.name: np.array(getattr(w, f.name)) for f in dataclasses.fields(w) if f.name != "ctrl_hz"},
            "attack_memory": self.injector.state_dict(),
            "episode": {"return": self._ep_return.copy(), "index": self._episode_index.copy(),
                        **{f"term/{k}": v.copy() for k, v in self._ep_terms.items()}},
            "rng": self.get_rng_state(),
            "generator_next": self.generator._next,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (shapes must match this env's ``num_envs``)."""
        n = self.num_envs
        if np.asarray(state["sim"]["pos"]).shape != (n, 3):
            raise ConfigError(f"env state holds {np.asarray(state['sim']['pos']).shape[0]} envs; this env has {n}")
        sim = {k: np.array(v) for k, v in state["sim"].items()}
        if "quat_prev" not in sim:  # saved before SimState.quat_prev; only the reference force timing reads it
            if self.config.sim.reference_force_timing:
                raise ConfigError("env state has no sim.quat_prev (saved before it existed), which "
                                  "sim.reference_force_timing=True needs; resume it with reference_force_timing=False")
            sim["quat_prev"] = sim["quat"].copy()
        self.state = SimState(**sim)
        for k in _TASK_ARRAYS:
            # a state saved before the echo threat model has no prev_observed: its observations showed prev_action
            saved = state["task"].get(k, state["task"]["prev_action"]) if k == "prev_observed" else state["task"][k]
            setattr(self.task, k, np.array(saved))
        m = state["missions"]
        self.missions = MissionBatch(**{k: np.array(m[k]) for k in _MISSION_ARRAYS}, names=list(m["names"]))
        self.task.missions = self.missions
        self.injector.windows = BatchWindows(ctrl_hz=self.config.sim.ctrl_hz,
                                             **{k: np.array(v) for k, v in state["windows"].items()})
        if "attack_memory" in state:  # absent from states saved before the zoo (no attack there has memory)
            self.injector.load_state_dict(state["attack_memory"])
        ep = state["episode"]
        self._ep_return[:] = ep["return"]
        self._episode_index[:] = ep["index"]
        for k, v in self._ep_terms.items():
            v[:] = ep[f"term/{k}"]
        self.set_rng_state(state["rng"])
        self.generator._next = int(state["generator_next"])

    # ---- dropping envs (the evaluator's finished episodes) ----
    def take_rows(self, rows: np.ndarray) -> None:
        """Keep only the envs ``rows`` (int indices; a repeated one is copied), in that order, and drop the others:
        env i goes on exactly as env ``rows[i]`` would have (its simulator, task, mission, attack window and attack
        memory, bitwise), and :attr:`num_envs` becomes ``len(rows)``. The generator is kept, so later restarts
        draw from the stream they would have drawn from (not the same missions: fewer envs draw fewer).

        The evaluator flies a finished episode's env no further this way (:func:`asgard.eval.evaluate`); only a
        plain :class:`~asgard.attacks.AttackInjector` can drop envs (a learned adversary holds state of its own).

        Raises:
            ConfigError: ``rows`` empty, out of range, or not integers; another injector.
        """
        rows = check_rows("WaypointEnv.take_rows", rows, self.num_envs)
        if type(self.injector) is not AttackInjector:
            raise ConfigError(f"WaypointEnv.take_rows: the env's injector is a {type(self.injector).__name__}; "
                              "only a plain AttackInjector can drop envs")
        state = self.state_dict()
        kept = {
            group: {k: (v[rows] if isinstance(v, np.ndarray) else [v[i] for i in rows]) for k, v in values.items()}
            for group, values in state.items() if group in ("sim", "task", "missions", "windows", "attack_memory",
                                                            "episode")
        }
        k, hz = len(rows), self.config.sim.ctrl_hz
        self.num_envs = k
        self.task = WaypointTask(self.config.task, k, hz)
        self.injector = AttackInjector(k, hz)
        self._ep_return = np.zeros(k)
        self._ep_terms = {name: np.zeros(k) for name in REWARD_TERMS}
        self._episode_index = np.zeros(k, dtype=np.int64)
        self.load_state_dict({**state, **kept})

    # ---- forking envs (the adaptive attacker's candidates share their clean start) ----
    def fork(self, sources: np.ndarray, windows: BatchWindows) -> np.ndarray:
        """Append ``len(sources)`` envs: env ``num_envs + j`` is a copy of env ``sources[j]`` so far (as
        :meth:`take_rows` copies a row) whose attack window is row j of ``windows`` from now on. Returns the
        privileged information x_t of every env for the step about to be taken (the new envs' from their windows).

        A copy flies exactly as an env given that window at its episode's start would have (bitwise), because no
        window has acted yet: the source's window has not started, the new window starts at or after the current
        step, and a new window that replays recorded commands (which it records before its start) is only forked
        at the episode's first step. The adaptive attacker flies its candidates this way
        (:func:`asgard.eval.evaluate_forks`): the flight before a window is flown once, not once per candidate.

        Raises:
            ConfigError: bad ``sources``; ``windows`` of another count or control rate; a fork that would not be
                exact (named); another injector than a plain :class:`~asgard.attacks.AttackInjector`.
        """
        sources = check_rows("WaypointEnv.fork", sources, self.num_envs)
        k, n = sources.size, self.num_envs
        if windows.num_envs != k or windows.ctrl_hz != self.config.sim.ctrl_hz:
            raise ConfigError(f"WaypointEnv.fork: {windows.num_envs} windows at {windows.ctrl_hz} Hz for {k} sources "
                              f"at {self.config.sim.ctrl_hz} Hz; give one window per source at the env's rate")
        step = self.task.step_count[sources]
        own = self.injector.windows.take(sources)
        checks = {
            "the source's attack window has already started": own.attacked & (own.start_step < step),
            "the new window starts before the source's current step": windows.attacked & (windows.start_step < step),
            "the new window replays commands recorded before its start, and the source is past its first step":
                windows.attacked & (windows.hold_steps > 0) & (step > 0),
        }
        for why, bad in checks.items():
            if bad.any():
                raise ConfigError(f"WaypointEnv.fork: source envs {sources[bad][:8].tolist()} cannot be forked "
                                  f"exactly: {why}")
        self.take_rows(np.concatenate([np.arange(n), sources]))
        self.injector.reset(np.arange(n + k) >= n, windows)
        return self._privileged()

    def get_rng_state(self) -> dict[str, Any]:
        """The env generator's state (JSON-serialisable)."""
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restore the env generator's state."""
        self.rng.bit_generator.state = state
