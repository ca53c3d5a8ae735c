"""Fly one named mission with a deployed pipeline under an attack preset, and draw it (``asgard fly``).

Any run flies: a student run (or an onboard artifact) as the deployed onboard pipeline
(:class:`~asgard.deploy.onboard.OnboardBatchController`), a teacher or baseline run through
:func:`~asgard.methods.policy.load_policy`. The drone flies through the batched env with one env, so the
attack enters at the env's attack point exactly as in evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from asgard.attacks.files import attack_settings
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval.evaluate import Controller
from asgard.eval.metrics import closest_final_approach, distance_to_path
from asgard.tasks import CRASH_KINDS, FIXED_MISSIONS

__all__ = ["Flight", "fly_mission", "load_controller", "plot_flight"]


@dataclass
class Flight:
    """One flown mission."""

    mission: str
    """Mission name (``asgard.tasks.FIXED_MISSIONS``)."""
    attack: str
    """Attack preset, or ``none``."""
    path: np.ndarray
    """``(W + 1, 3)`` the mission polyline (start, waypoints), m."""
    positions: np.ndarray
    """``(T + 1, 3)`` the flown positions, m (start included)."""
    attack_active: np.ndarray
    """``(T,)`` bool: step t (from ``positions[t]`` to ``positions[t + 1]``) was attacked."""
    outcome: str
    """``success``, ``crash (<kind>)`` or ``timeout``."""
    length_s: float
    """Flight time, s."""
    waypoints_reached: int
    """Waypoints reached (the final one included on success)."""
    window_s: tuple[float, float] | None
    """(start, duration) of the attack window, s (None: no attack)."""
    closest_final_m: float = float("nan")
    """Closest approach to the final waypoint while it was the target, before any crash, m (NaN: never the
    target). The paper's success is this within its epsilon = 5 m."""

    def drift(self) -> dict[str, float]:
        """Mean distance to the mission path over the attacked steps and overall, and the largest, m."""
        pos = self.positions[1:]
        d = distance_to_path(pos, np.broadcast_to(self.path, (len(pos), *self.path.shape)))
        att = self.attack_active
        return {"drift_attack_m": float(d[att].mean()) if att.any() else float("nan"),
                "drift_all_m": float(d.mean()) if len(d) else float("nan"),
                "max_drift_m": float(d.max()) if len(d) else float("nan")}

    def summary(self) -> dict[str, Any]:
        """Outcome, time, waypoints, attack window and drift."""
        out: dict[str, Any] = {"mission": self.mission, "attack": self.attack, "outcome": self.outcome,
                               "length_s": self.length_s, "waypoints_reached": self.waypoints_reached,
                               "closest_final_m": self.closest_final_m,
                               "success_5m": bool(self.closest_final_m <= 5.0)}
        if self.window_s is not None:
            out["attack_start_s"], out["attack_duration_s"] = self.window_s
        out.update(self.drift())
        return out


def load_controller(run: Path | str) -> tuple[Controller, EnvConfig, str]:
    """A batched controller for any run, the env it was trained in, and a label.

    ``run`` may be a pretrained model's name (:func:`asgard.deploy.pretrained.resolve`). Student runs and onboard
    artifacts give the deployed onboard pipeline (an artifact flies in the env saved beside it by
    :func:`~asgard.deploy.pretrained.save_model`, else in the default :class:`EnvConfig`); teacher and baseline
    runs their :func:`load_policy` controller, which for a recurrent-ppo run is its deployed pipeline
    (:mod:`asgard.deploy.recurrent`).
    """
    from asgard.deploy.onboard import ONBOARD_STEM, OnboardController, load_onboard
    from asgard.deploy.pretrained import model_env, resolve
    from asgard.methods.policy import load_policy
    from asgard.methods.student import is_student_run, load_student_config

    run = resolve(run)
    if (run / f"{ONBOARD_STEM}.json").is_file() or run.suffix in (".json", ".safetensors"):
        ctrl = load_onboard(run)  # a student's or Recurrent PPO's, by its kind
        env = model_env(run if run.is_dir() else run.parent)
        return ctrl.batched(), env or EnvConfig(), f"{ctrl.spec.method} (onboard artifact)"
    if is_student_run(run):
        scfg = load_student_config(run)
        return OnboardController.from_run(run).batched(), scfg.env, f"{scfg.method} (onboard)"
    controller, cfg = load_policy(run)
    return controller, cfg.env, cfg.method


def fly_mission(controller: Controller, env_config: EnvConfig, mission: str, attack: str = "none",
                seed: int = 0, max_s: float | None = None) -> Flight:
    """Fly ``mission`` once under ``attack`` (a preset name, an attack file or ``none``; a preset's window is drawn
    from ``seed``).

    ``max_s`` caps the flight time (s; default: the task's time limit); a capped flight is a ``timeout``.
    """
    if mission not in FIXED_MISSIONS:
        raise ConfigError(f"unknown mission {mission!r}; allowed: {list(FIXED_MISSIONS)}")
    sampler, window = attack_settings(attack)
    cfg = replace(env_config, num_envs=1, mission=replace(env_config.mission, fixed=(mission,)), missions=(),
                  attack=sampler, attack_window=window)
    env = WaypointEnv(cfg)
    obs, info = env.reset(seed=seed)
    controller.reset(np.ones(1, dtype=bool))
    w = env.injector.windows
    hz = cfg.sim.ctrl_hz
    window = (float(w.start_step[0]) / hz, float(w.duration_steps[0]) / hz) if w.attacked[0] else None
    positions, active = [env.state.pos[0].copy()], []
    outcome, length, reached = "timeout", 0, 0
    final, last = np.asarray(env.missions.waypoints[0, env.missions.count[0] - 1]), int(env.missions.count[0]) - 1
    closest = np.full(1, np.inf)
    steps = int(env.task.time_limit[0])
    if max_s is not None:
        steps = min(steps, max(1, round(max_s * hz)))
    for _ in range(steps):
        out = controller.act(obs, info["privileged"])
        obs, _, term, trunc, info = env.step(out.clean, controller.defence, out.context)
        positions.append(info["position"][0].copy())
        active.append(bool(info["attack_active"][0]))
        closest = closest_final_approach(closest, info["position"], final[None], on_final=info["success"]
                                         | (env.task.target_idx >= last), crashed=info["crash_kind"] != 0)
        if term[0] or trunc[0]:
            ep = info["episode"]
            kind = int(ep["crash_kind"][0])
            outcome = "success" if ep["success"][0] else (f"crash ({CRASH_KINDS[kind]})" if kind else "timeout")
            length, reached = int(ep["length"][0]), int(ep["waypoints_reached"][0])
            break
    else:  # cut by max_s: what it flew until then
        length, reached = len(active), int(env.task.target_idx[0])
    return Flight(mission=mission, attack=attack, path=FIXED_MISSIONS[mission].path(), positions=np.array(positions),
                  attack_active=np.array(active, dtype=bool), outcome=outcome, length_s=length / hz,
                  waypoints_reached=reached, window_s=window,
                  closest_final_m=float(closest[0]) if np.isfinite(closest[0]) else float("nan"))


def plot_flight(flight: Flight, out: Path | str, title: str | None = None) -> Path:
    """Draw the flown 3-D path (attacked steps in red) against the mission path; returns the PNG's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    m, p = flight.path, flight.positions
    ax.plot(m[:, 0], m[:, 1], m[:, 2], "k--", lw=1.2, label="mission path")
    ax.scatter(m[1:, 0], m[1:, 1], m[1:, 2], c="k", s=18, marker="o", label="waypoints")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="tab:blue", lw=1.5, label="flown path")
    att = flight.attack_active
    if att.any():
        ends = np.zeros(len(p), dtype=bool)  # both end points of every attacked step
        ends[:-1] |= att
        ends[1:] |= att
        seg = np.where(ends[:, None], p, np.nan)  # NaN breaks the red line outside the attack
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color="tab:red", lw=2.5, label="attack active")
        first = p[np.flatnonzero(att)[0]]
        ax.scatter(*first, c="tab:red", s=40, marker="x")
    ax.scatter(*p[0], c="tab:green", s=40, marker="^", label="start")
    s = flight.summary()
    window = "" if flight.window_s is None else \
        f", attack {flight.window_s[0]:.0f}-{sum(flight.window_s):.0f} s"
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)",
           title=title or f"{flight.mission}, {flight.attack}{window}: {flight.outcome} in {flight.length_s:.0f} s, "
                          f"drift {s['drift_attack_m']:.2f} m under attack")
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out
