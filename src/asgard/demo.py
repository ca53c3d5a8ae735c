"""`asgard demo`: a short flight of the simulator and the env, with a summary and plots."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from asgard.sim import Simulator


def fly_velocity_commands(drones: int, seconds: float, seed: int = 0) -> dict[str, np.ndarray]:
    """Fly ``drones`` drones, each on its own piecewise-constant velocity command (changed every 3 s)."""
    sim = Simulator()
    rng = np.random.default_rng(seed)
    start = np.zeros((drones, 3))
    start[:, 0] = np.arange(drones) % 4 * 1.0
    start[:, 1] = np.arange(drones) // 4 * 1.0
    start[:, 2] = 1.0
    state = sim.hover_state(start)
    steps = round(seconds * sim.config.ctrl_hz)
    hold = 3 * sim.config.ctrl_hz
    path = np.empty((steps + 1, drones, 3))
    path[0] = state.pos
    cmd_speed = np.empty((steps, drones))
    action = np.zeros((drones, 4))
    for t in range(steps):
        if t % hold == 0:
            action[:, :3] = rng.uniform(-1, 1, (drones, 3))
            action[:, 2] *= 0.5
            action[:, 3] = rng.uniform(0.3, 1.0, drones)
        sim.step(state, action)
        path[t + 1] = state.pos
        cmd_speed[t] = sim.config.params.speed_limit * np.abs(action[:, 3])
    speed = np.linalg.norm(np.diff(path, axis=0), axis=2) * sim.config.ctrl_hz
    return {"path": path, "speed": speed, "cmd_speed": cmd_speed}


def run_demo(out: Path, drones: int = 16, seconds: float = 12.0) -> dict[str, float]:
    """Run the demo, write ``summary.json`` and PNGs into ``out``, print a table, return the summary."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    t0 = time.perf_counter()
    res = fly_velocity_commands(drones, seconds)
    wall = time.perf_counter() - t0
    # speed tracking after the PID settles (skip the first second of every 3 s hold)
    settle = np.arange(res["speed"].shape[0]) % 90 >= 30
    err = np.abs(res["speed"][settle] - res["cmd_speed"][settle])
    summary = {
        "drones": drones,
        "seconds": seconds,
        "mean_abs_speed_error_mps": float(err.mean()),
        "max_altitude_m": float(res["path"][..., 2].max()),
        "min_altitude_m": float(res["path"][..., 2].min()),
        "wall_s": wall,
    }
    summary.update(_mission_demo(out, plt))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for i in range(drones):
        p = res["path"][:, i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1)
        ax.scatter(*p[0], s=6, c="k")
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)", title=f"{drones} CF2X drones on velocity commands")
    fig.savefig(out / "velocity_paths.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    table = Table(title="asgard demo")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for k, v in summary.items():
        table.add_row(k, f"{v:.3f}" if isinstance(v, float) else str(v))
    console.print(table)
    console.print(f"plots and summary in {out}/")
    return summary


def _mission_demo(out: Path, plt: object) -> dict[str, float]:
    """Scripted controller on the straight-then-right mission, clean and under the Table 1 pitch attack."""
    from asgard.attacks import AttackWindow
    from asgard.controllers import ScriptedController
    from asgard.envs import EnvConfig, WaypointEnv
    from asgard.tasks import FIXED_MISSIONS, MissionConfig

    mission = FIXED_MISSIONS["straight-then-right"]
    pitch = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=20.0, duration_s=60.0)
    ctrl = ScriptedController()
    res: dict[str, float] = {}
    fig, ax = plt.subplots(figsize=(6, 5))  # type: ignore[attr-defined]
    path = mission.path()
    ax.plot(path[:, 0], path[:, 1], "k--", label="mission")
    for label, window in (("clean", None), ("pitch attack", pitch)):
        env = WaypointEnv(EnvConfig(num_envs=1, mission=MissionConfig(fixed=(mission.name,)), attack_window=window))
        obs, _ = env.reset(seed=0)
        xy, outcome = [env.state.pos[0, :2].copy()], "timeout"
        while True:
            obs, _, term, trunc, info = env.step(ctrl.act(obs).clean)
            if term[0] or trunc[0]:
                ep = info["episode"]
                outcome = "success" if ep["success"][0] else ("crash" if term[0] else "timeout")
                res[f"{label.replace(' ', '_')}_time_s"] = float(ep["length"][0] / env.config.sim.ctrl_hz)
                break
            xy.append(info["position"][0, :2].copy())
        xy_arr = np.array(xy)
        ax.plot(xy_arr[:, 0], xy_arr[:, 1], label=f"{label}: {outcome}")
        res[f"{label.replace(' ', '_')}_success"] = float(outcome == "success")
    ax.set(xlabel="x (m)", ylabel="y (m)", title="scripted controller, straight-then-right")
    ax.axis("equal")
    ax.legend()
    fig.savefig(out / "mission_paths.png", dpi=120, bbox_inches="tight")
    plt.close(fig)  # type: ignore[attr-defined]
    return res
