"""The ``asgard`` command line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True, help="ASGARD: action-space guard for quadrotor RL.")


@app.callback()
def _root(
    threads: int = typer.Option(1, "--threads", min=1, help="PyTorch threads of this process (torch.set_num_threads; "
                                "a run config's torch_threads still wins for its training). 1 by default: on a small "
                                "machine one thread per process, and parallel processes for more work, is fastest."),
) -> None:
    """ASGARD: train, evaluate and reproduce defences against action-space attacks on quadrotors."""
    import torch

    torch.set_num_threads(threads)


@app.command()
def demo(
    out: Path = typer.Option(Path("results/demo"), help="Folder for the summary JSON and the PNG plots."),
    drones: int = typer.Option(16, min=1, help="Drones flying velocity commands."),
    seconds: float = typer.Option(12.0, min=1.0, help="Flight time of the velocity-command demo, s."),
) -> None:
    """Fly a batch of drones on velocity commands, and the scripted controller on a mission with and
    without the Table 1 pitch attack; print a summary and write PNG plots."""
    from asgard.demo import run_demo

    run_demo(out, drones=drones, seconds=seconds)


def _run_arg(run: Path) -> Path:
    """A RUN argument as a path: itself, or the folder of the pretrained model it names."""
    from asgard.deploy.pretrained import resolve
    from asgard.errors import ConfigError

    try:
        return resolve(run)
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="RUN") from None


def _apply_sets(cfg: Any, sets: list[str]) -> Any:
    """``cfg`` with the ``--set section.field=value`` changes (value: JSON, else a string) through ``with_changes``."""
    import json

    from asgard.errors import ConfigError
    from asgard.utils.config import with_changes

    if not sets:
        return cfg
    changes: dict[str, Any] = {}
    for item in sets:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise typer.BadParameter(f"{item!r}: expected section.field=value, e.g. ppo.lr=1e-4", param_hint="--set")
        try:
            changes[key.strip()] = json.loads(raw)
        except ValueError:
            changes[key.strip()] = raw  # a bare word: a string (an enum's value, a scenario)
    try:
        cfg = with_changes(cfg, changes)
        if any(k.startswith("run.") for k in changes) and "run.run_name" not in changes:
            cfg = replace(cfg, run=replace(cfg.run, run_name=None))  # re-derived from the new seed
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="--set") from None
    return cfg


@app.command()
def train(
    method: str = typer.Argument(..., help="Method to train: baseline-rl, baseline-rl-privcritic, asgard-teacher, "
                                           "armor-teacher, rarl, nr-ppo, pr-ppo, recurrent-ppo, asgard-student, "
                                           "armor-student."),
    scenario: str | None = typer.Option(None, help="Training attacks: nominal, attack-mix, pitch-only, gain-only, zoo, "
                                                   "attack-zoo, attack-search (default: the method's; students: the "
                                                   "teacher's)."),
    seed: int = typer.Option(0, help="Seed of the run."),
    timesteps: int = typer.Option(1_000_000, min=1, help="Training budget, env steps over all envs."),
    out: Path = typer.Option(Path("runs"), help="Parent folder of run directories."),
    num_envs: int = typer.Option(64, min=1, help="Parallel envs."),
    p_attack: float = typer.Option(0.5, help="Probability that a training episode is attacked."),
    privileged_critic: bool = typer.Option(False, help="Give the critic the privileged attack info x_t (default: "
                                                       "the method's)."),
    resume: bool = typer.Option(False, help="Continue the run from its latest checkpoint."),
    progress: bool = typer.Option(True, help="Show a progress bar."),
    teacher: Path | None = typer.Option(None, help="Teacher run directory (students only: asgard-student needs an "
                                                   "asgard-teacher run, armor-student an armor-teacher run)."),
    sets: list[str] = typer.Option([], "--set", metavar="SECTION.FIELD=VALUE",
                                   help="Change any config field (repeatable), e.g. --set ppo.lr=1e-4 --set "
                                        "model.actor_hidden=[128,128] --set env.task.reward.crash=500; the value is "
                                        "JSON (a bare word is a string); names and types are checked."),
) -> None:
    """Train one run; its directory holds the config, metrics, tensorboard logs and checkpoints."""
    from asgard.methods import preset
    from asgard.methods import train as run_training
    from asgard.methods.student import STUDENT_METHODS, student_preset, train_student

    if method in STUDENT_METHODS:
        if teacher is None:
            raise typer.BadParameter(f"{method} distils from a teacher run; pass --teacher RUN", param_hint="--teacher")
        scfg = student_preset(method, teacher, seed=seed, timesteps=timesteps, out_dir=str(out), scenario=scenario,
                              p_attack=p_attack, num_envs=num_envs, resume=resume, progress=progress)
        scfg = _apply_sets(scfg, sets)
        typer.echo(f"run directory: {train_student(scfg)}")
        return
    from asgard.methods.training import TRAIN_PRESETS

    if method not in TRAIN_PRESETS:
        allowed = [*TRAIN_PRESETS, *STUDENT_METHODS]
        raise typer.BadParameter(f"unknown method {method!r}; allowed: {allowed}", param_hint="METHOD")
    if teacher is not None:
        raise typer.BadParameter(f"--teacher is for student methods {list(STUDENT_METHODS)}", param_hint="--teacher")
    cfg = preset(method, scenario, seed=seed, timesteps=timesteps, out_dir=str(out), num_envs=num_envs,
                 resume=resume, progress=progress, privileged_critic=privileged_critic or None)
    cfg = _apply_sets(replace(cfg, p_attack=p_attack), sets)
    run_dir = run_training(cfg)
    typer.echo(f"run directory: {run_dir}")


@app.command("eval")
def evaluate_run(
    run: Path = typer.Argument(..., help="Run directory (from `asgard train`), onboard artifact, or pretrained model "
                                         "name (`asgard models list`)."),
    missions: int = typer.Option(100, min=1, help="Random missions to fly (one batch)."),
    seed: int = typer.Option(12345, help="Seed of the evaluation missions (and attack windows)."),
    attack: str = typer.Option("none", help="Attack during evaluation: a preset (Table 1, stealthy or the zoo's "
                                            "<row>-<profile>, see `asgard attack list`), an attack file (.json, "
                                            "e.g. from `asgard attack search`), or none."),
    out: Path | None = typer.Option(None, help="Write the per-episode records (CSV) and summary (JSON) here."),
    defence: str = typer.Option("own", help="Defence after the attack point: own (the run's), none, clip, own+clip "
                                            "(the run's, its output clipped), recompute, observer, "
                                            "observer-received (asgard.defences.registry)."),
    threat: str | None = typer.Option(None, help="Threat model: paper, paper+echo, blind-monitor, "
                                                 "blind-monitor+echo (default: the run's; docs/threat-models.md)."),
    detect: bool = typer.Option(False, help="Also score every step with the encoder's attack-class head (the "
                                            "same flight and records); print its detection metrics and write "
                                            "detection.npz beside the records."),
) -> None:
    """Evaluate a run's latest policy: success, crash and drift over random missions."""
    import json

    from asgard.attacks.files import attack_settings
    from asgard.defences.registry import fly_under, use_defence
    from asgard.deploy.fly import load_controller
    from asgard.errors import ConfigError
    from asgard.eval import evaluate, summarize, write_records
    from asgard.threat import ThreatModel

    controller, env_cfg, _ = load_controller(_run_arg(run))  # students: the deployed onboard pipeline
    try:
        sampler, window = attack_settings(attack)
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="--attack") from None
    try:
        model = env_cfg.threat if threat is None else ThreatModel.from_label(threat)
        use_defence(fly_under(controller, model), defence, env_cfg.sim, model)
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="--defence/--threat") from None
    env = replace(env_cfg, attack=sampler, attack_window=window, clean_next_state=False, threat=model)
    trace = None
    if detect:
        from asgard.eval.detector import evaluate_detection

        records, trace = evaluate_detection(controller, env, episodes=missions, seed=seed)
    else:
        records = evaluate(controller, env, episodes=missions, seed=seed)
    summary = summarize(records)
    typer.echo(f"{'threat model':>16}: {model.label}\n{'defence':>16}: {defence}")
    keys = ["success_rate", "success_rate_5m", "crash_rate", "timeout_rate", "drift_all_m", "drift_attack_m"]
    if attack != "none":
        keys += ["restore_ratio", "passthrough_err"]
    for k in keys:
        typer.echo(f"{k:>16}: {summary[k]:.3f}")
    kinds = {k[11:]: v for k, v in summary.items() if k.startswith("crash_rate_") and v > 0}
    if kinds:
        typer.echo(f"{'crash kinds':>16}: {kinds}")
    if trace is not None:
        from asgard.eval.detection import detection_summary

        found = detection_summary(trace, trace)  # an eval is all clean or all attacked: TPR or FPR, not both
        names = ["fpr_flight", "fpr_per_min"] if attack == "none" else ["tpr", "delay_mean_s", "class_acc"]
        for k in names:
            typer.echo(f"{'detect ' + k:>16}: {found[k]:.3f}")
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_records(records, out / "records.csv")
        from asgard.provenance import PROVENANCE_KEY, current
        from asgard.utils.config import to_plain

        flown = {"run": str(run), "attack": attack, "missions": missions, "seed": seed, "threat": model.label,
                 "defence": defence}  # what was flown, and the code and machine that flew it
        (out / "summary.json").write_text(json.dumps({**summary, **flown, PROVENANCE_KEY: to_plain(current())},
                                                     indent=2))
        if trace is not None:
            trace.save(out / "detection.npz")


@app.command()
def detect(
    run: Path = typer.Argument(..., help="Run directory (an ASGARD or ARMOR student or teacher)."),
    out: Path = typer.Option(..., help="Folder for the traces, records, detection table and ROC plot."),
    attacks: str = typer.Option("pitch,roll,thrust,gain,all", help="Attack presets, comma-separated (a clean cell "
                                                                   "is always flown for the false positives)."),
    missions: int = typer.Option(32, min=1, help="Missions per cell (one batch each)."),
    seed: int = typer.Option(12345, help="Seed of the evaluation missions and attack windows."),
    threshold: float = typer.Option(0.5, help="Alarm when P(attack) = 1 - P(none) is at least this."),
    head: str = typer.Option("own", help="own (the run's encoder head: the deployed detector) or teacher (a "
                                         "student latent read by its teacher's head)."),
    teacher: Path | None = typer.Option(None, help="Teacher run for --head teacher (default: the student's)."),
    mute_s: float = typer.Option(0.0, min=0.0, help="Mute the detector for the first seconds of every flight in the "
                                                    "table (a fresh recurrent state can alarm at once)."),
    rebuild: bool = typer.Option(False, help="Fly nothing: rebuild the table and ROC at --threshold from the traces "
                                             "an earlier `asgard detect` wrote into --out."),
) -> None:
    """Measure the encoder's attack-class head as an attack detector: true-positive rate and delay per attack,
    false positives on clean flights (per flight and per minute), ROC and AUC."""
    from asgard.errors import ConfigError
    from asgard.experiments.detection import markdown_detection_table, run_detection, write_detection

    try:
        if rebuild:
            rows = write_detection(out, threshold, mute_s)
        else:
            rows = run_detection(run, out, attacks=[a.strip() for a in attacks.split(",") if a.strip()],
                                 missions=missions, seed=seed, threshold=threshold, head=head, teacher=teacher,
                                 mute_s=mute_s, echo=typer.echo)
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from None
    typer.echo(markdown_detection_table(rows))


@app.command()
def reproduce(
    preset: str = typer.Option("quick", help="quick (every table and figure of the paper, reduced scale, 11-28 min on "
                                             "2 cores) or paper (the paper's timesteps, 5 seeds, 100 episodes per "
                                             "cell, and the robust-RL baselines)."),
    workers: int = typer.Option(2, min=1, help="Parallel worker processes (one torch thread each)."),
    backend: str = typer.Option("local", help="local (process pool) or ray (pip install 'asgard[ray]')."),
    address: str | None = typer.Option(None, help="Ray cluster address (backend ray; default: a local Ray)."),
    only: list[str] | None = typer.Option(None, help="Experiments to run (repeat): table2, zeroshot-pitch, "
                                                     "zeroshot-gain, stealthy, fig3a, fig3b, fig4, fig5, "
                                                     "baselines, robustness, threat-models, monitor-ablation, "
                                                     "xy-ablation "
                                                     "(default: the preset's set)."),
    add: list[str] | None = typer.Option(None, help="Experiments to run beside the preset's set (repeat), e.g. "
                                                    "baselines for the quick preset, robustness for either "
                                                    "(docs/robustness.md)."),
    seeds: int | None = typer.Option(None, min=1, help="Seeds per method (default: the preset's)."),
    episodes: int | None = typer.Option(None, min=1, help="Missions per cell (default: the preset's)."),
    root: Path | None = typer.Option(None, help="Runs and records folder (default runs/reproduce/PRESET)."),
    out: Path | None = typer.Option(None, help="Report folder (default results/reproduce/PRESET)."),
    progress: bool = typer.Option(True, help="Show one progress bar over the whole reproduction."),
    report_only: bool = typer.Option(False, help="Only write the report from the runs and cells that exist."),
    records: Path | None = typer.Option(None, help="A report's records/ folder (e.g. results/reproduce/paper/"
                                                   "records): reuse its cells, flights and run curves, so only what "
                                                   "it lacks is trained and evaluated."),
    allow_stale: bool = typer.Option(False, help="Reuse runs, cells and records of another results version than "
                                                 "this code's (asgard.provenance.RESULTS_VERSION; legacy records "
                                                 "are version 0) instead of refusing; the report marks them."),
) -> None:
    """Reproduce the paper's tables and figures: train what is missing (cached by config hash), evaluate every
    cell, and write a Markdown report with the paper's numbers beside ours. Resumable: rerun to continue. Refuses
    to mix results of different code versions (see --allow-stale)."""
    from asgard.errors import ConfigError
    from asgard.experiments.presets import get_scale
    from asgard.experiments.reproduce import reproduce as run_reproduction
    from asgard.experiments.versions import StaleResultsError

    try:
        chosen = tuple(only) if only else get_scale(preset).experiments
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="--preset") from None
    chosen = (*chosen, *(e for e in (add or []) if e not in chosen))
    try:
        run_reproduction(preset, root=root, out=out, workers=workers, backend=backend, address=address,
                         experiments=chosen, seeds=seeds, episodes=episodes,
                         progress=progress, report_only=report_only, records=records, allow_stale=allow_stale,
                         echo=typer.echo)
    except StaleResultsError as err:
        typer.echo(f"asgard reproduce: {err}", err=True)
        raise typer.Exit(2) from None


@app.command()
def curves(
    group: list[str] = typer.Option(..., help="LABEL=RUN_DIR[,RUN_DIR...] (seeds of one curve); repeat per curve."),
    out: Path = typer.Option(..., help="Output prefix: writes PREFIX.csv, PREFIX.png and PREFIX.json."),
    title: str = typer.Option("training curves", help="Plot title."),
    column: str = typer.Option("train/episode_return", help="metrics.csv column to plot."),
) -> None:
    """Learning curves over seeds (mean and spread), plateaus, and timesteps to 90 % of the plateau."""
    import json

    from asgard.report import load_curve, plateau, plot_curves, timesteps_to_fraction, write_curve_csv

    built = []
    for g in group:
        if "=" not in g:
            raise typer.BadParameter(f"{g!r} is not LABEL=RUN_DIR[,RUN_DIR...]", param_hint="--group")
        label, dirs = g.split("=", 1)
        built.append(load_curve(label, [Path(d) for d in dirs.split(",") if d], column=column))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_curve_csv(built, out.with_suffix(".csv"))
    plot_curves(built, out.with_suffix(".png"), title)
    summary = {}
    for c in built:
        mean, std = plateau(c)
        summary[c.label] = {"seeds": len(c.runs), "plateau_mean": mean, "plateau_std": std,
                            "timesteps_to_90pct_plateau": timesteps_to_fraction(c, 0.9), "runs": c.runs}
        typer.echo(f"{c.label}: plateau {mean:.1f} +- {std:.1f} over {len(c.runs)} seeds; "
                   f"90 % of it at {summary[c.label]['timesteps_to_90pct_plateau']:.3g} timesteps")
    out.with_suffix(".json").write_text(json.dumps(summary, indent=2))


@app.command()
def export(
    run: Path = typer.Argument(..., help="Student or recurrent-ppo run directory, an onboard artifact folder, or a "
                                         "pretrained model name (`asgard models list`)."),
    onnx: Path | None = typer.Option(None, help="Write the onboard step as ONNX (opset 17) to this file."),
    artifact: Path | None = typer.Option(None, help="Write the onboard artifact (onboard.safetensors + .json) here."),
    c: Path | None = typer.Option(None, "--c", help="Write the onboard step as C99 (asgard_onboard.h/.c, no "
                                                    "runtime, weights inlined) into this folder."),
) -> None:
    """Export the deployed onboard pipeline (student encoder -> policy -> student monitor; Recurrent PPO: its
    LSTM policy)."""
    from asgard.deploy import export_onnx, load_onboard

    if onnx is None and artifact is None and c is None:
        raise typer.BadParameter("give --onnx FILE, --artifact DIR and/or --c DIR", param_hint="--onnx")
    from asgard.errors import ConfigError

    try:
        controller = load_onboard(_run_arg(run))
    except ConfigError as err:
        raise typer.BadParameter(f"{err} (export writes the onboard pipelines of students and recurrent-ppo; "
                                 "other runs are evaluated and flown as they are)", param_hint="RUN") from None
    typer.echo(f"{controller.spec.method}: {controller.num_parameters} parameters, {controller.weight_bytes} bytes")
    if artifact is not None:
        typer.echo(f"artifact: {controller.save(artifact)}")
    if onnx is not None:
        typer.echo(f"onnx: {export_onnx(controller, onnx)}")
    if c is not None:
        from asgard.deploy.c_export import export_c

        header, source = export_c(controller, c)
        typer.echo(f"c: {header}, {source}")


@app.command()
def fly(
    run: Path = typer.Argument(..., help="Run directory (student, teacher or baseline), onboard artifact, or "
                                         "pretrained model name (`asgard models list`)."),
    mission: str = typer.Option("straight-then-right", help="Mission name (asgard.tasks.FIXED_MISSIONS)."),
    attack: str = typer.Option("none", help="Attack preset (e.g. pitch, roll, thrust, gain, all, or the zoo's "
                                            "<row>-<profile>), an attack file (.json), or none."),
    seed: int = typer.Option(0, help="Seed of the attack window."),
    plot: Path | None = typer.Option(None, help="Draw the 3-D path against the mission path into this PNG."),
    seconds: float | None = typer.Option(None, min=0.1, help="Cap the flight time, s (default: the time limit)."),
) -> None:
    """Fly one mission with the deployed pipeline, print the outcome, and optionally plot it."""
    from asgard.deploy.fly import fly_mission, load_controller, plot_flight

    controller, env, label = load_controller(_run_arg(run))
    flight = fly_mission(controller, env, mission, attack, seed=seed, max_s=seconds)
    typer.echo(f"{label}: {mission} under {attack}")
    for k, v in flight.summary().items():
        typer.echo(f"{k:>18}: {v:.3f}" if isinstance(v, float) else f"{k:>18}: {v}")
    if plot is not None:
        typer.echo(f"plot: {plot_flight(flight, plot, title=None)}")


attack_app = typer.Typer(no_args_is_help=True, help="Attacks beyond Table 1: the zoo, and the adaptive attacker.")
app.add_typer(attack_app, name="attack")


@attack_app.command("list")
def attack_list() -> None:
    """List the attack presets: Table 1's, the stealthy ones and the zoo's (docs/attacks.md)."""
    from asgard.attacks import PRESETS, TABLE1, ZOO_PRESET_NAMES, ZOO_PROFILES

    paper = [n for n in PRESETS if n not in ZOO_PRESET_NAMES]
    typer.echo(f"paper: {', '.join(paper)}")
    typer.echo(f"zoo: <row>-<profile> for rows {', '.join(TABLE1)} and profiles {', '.join(ZOO_PROFILES)}")
    for name in ZOO_PRESET_NAMES:
        spec = PRESETS[name]
        bound = ", ".join(f"{c} +-{hi:g}" for c, (_, hi) in zip(spec.channels, spec.bias_range, strict=True))
        typer.echo(f"  {name}: bound {bound}, {spec.min_duration_s:g}-{spec.max_duration_s:g} s")


@attack_app.command("search")
def attack_search(
    run: Path = typer.Argument(..., help="Run directory (student, teacher or baseline), onboard artifact, or "
                                         "pretrained model name to attack."),
    budget: int = typer.Option(64, min=1, help="Candidate attacks to evaluate, each on every search mission."),
    row: str = typer.Option("all", help="Table 1 row whose bound and window the attack keeps: pitch, roll, thrust, "
                                        "gain or all."),
    missions: int = typer.Option(100, min=1, help="Search missions (disjoint from the evaluation missions)."),
    seed: int = typer.Option(2024, help="Seed of the search missions and the search."),
    eval_seed: list[int] = typer.Option([12345], help="Evaluation seeds the search missions must not share "
                                                      "(repeatable; Table 2's is 12345)."),
    population: int = typer.Option(8, min=2, help="Candidates per generation (cross-entropy method)."),
    segments: int = typer.Option(4, min=1, help="Piecewise-constant bias levels per channel."),
    out: Path | None = typer.Option(None, help="Attack file to write (default results/attacks/<run>__<row>_b<budget>"
                                               "_s<seed>.json)."),
    progress: bool = typer.Option(True, help="Print every candidate."),
    checkpoint: Path | None = typer.Option(None, help="Save the search's state here after every generation and "
                                                      "resume from it if it exists (same run, row and settings)."),
) -> None:
    """Search the worst attack inside one Table 1 row's bound and window against a run (black box, cross-entropy
    method; objective: crash rate + 0.01 x mean drift in m), and save it as an attack file that
    `asgard eval RUN --attack FILE` replays."""
    from asgard.attacks import TABLE1
    from asgard.attacks.files import save_attack
    from asgard.deploy.fly import load_controller
    from asgard.errors import ConfigError
    from asgard.eval.search import SearchConfig, search_attack, search_env

    if row not in TABLE1:
        raise typer.BadParameter(f"unknown row {row!r}; allowed: {list(TABLE1)}", param_hint="--row")
    try:
        cfg = SearchConfig(budget=budget, population=population, missions=missions, seed=seed,
                           eval_seeds=tuple(eval_seed), segments=segments)
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from None
    controller, env_cfg, label = load_controller(_run_arg(run))
    env = search_env(env_cfg)

    def show(c: Any) -> None:
        if progress:
            typer.echo(f"[{c.index + 1}/{budget}] generation {c.generation}: objective {c.objective:.3f} (crash "
                       f"{c.crash_rate:.0%}, drift {c.drift_attack_m:.2f} m, within 5 m {c.success_rate_5m:.0%})")

    try:
        result = search_attack(controller, env, TABLE1[row], cfg, progress=show, checkpoint=checkpoint)
    except ConfigError as err:
        raise typer.BadParameter(str(err), param_hint="--checkpoint") from None
    path = out or Path("results") / "attacks" / f"{Path(run).name}__{row}_b{budget}_s{seed}.json"
    save_attack(path, result.best.window, {**result.meta(), "run": str(run), "controller": label})
    b, null = result.best, result.candidates[0]
    typer.echo(f"{label}, row {row}: best objective {b.objective:.3f} (crash {b.crash_rate:.0%}, drift "
               f"{b.drift_attack_m:.2f} m) against {null.objective:.3f} unattacked, {len(result.candidates)} "
               f"candidates x {missions} missions in {result.wall_s:.0f} s")
    typer.echo(f"attack file: {path}  (replay: asgard eval {run} --attack {path})")


models_app = typer.Typer(no_args_is_help=True, help="Pretrained models: small saved runs usable by name.")
app.add_typer(models_app, name="models")


@models_app.command("list")
def models_list() -> None:
    """List the pretrained models found (``$ASGARD_MODELS``, ./models, the checkout's models/)."""
    from asgard.deploy.pretrained import list_models, read_card

    found = list_models()
    if not found:
        typer.echo("no models found")
    for name, folder in found.items():
        c = read_card(folder)
        typer.echo(f"{name}: {c.method} ({c.scenario}, seed {c.seed}, {c.timesteps:,} steps), {c.num_parameters:,} "
                   f"parameters, {c.bytes / 1e6:.2f} MB [{folder}]")


@models_app.command("save")
def models_save(
    run: Path = typer.Argument(..., help="A finished run directory."),
    name: str = typer.Option(..., help="The model's name (its folder under --out)."),
    out: Path = typer.Option(Path("models"), help="Parent folder of models."),
    made_by: str = typer.Option(..., help="The command that trains the run (recorded in the card)."),
    notes: str = typer.Option("", help="Free text for the card."),
) -> None:
    """Save a finished run as a pretrained model (students: the onboard artifact and its env; other runs: the
    config and latest checkpoint)."""
    from asgard.deploy.pretrained import save_model
    from asgard.errors import ConfigError

    try:
        folder = save_model(run, name, out, made_by=made_by, notes=notes)
    except ConfigError as err:
        raise typer.BadParameter(str(err)) from None
    typer.echo(f"model: {folder}")


def main() -> None:
    """Entry point."""
    app()


if __name__ == "__main__":
    main()
