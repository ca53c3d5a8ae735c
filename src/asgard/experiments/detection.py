"""Detection for the report: the detection table and the ROC figure from detection traces, and ``asgard detect``.

A detection row is one (method, attack) at one threshold: :func:`asgard.eval.detection.detection_summary` of the
attack's trace against a clean trace of the same method (the false positives come from the clean trace's
unattacked episodes only). Several seeds or batches are pooled as episodes (:meth:`DetectionTrace.concat`)
before the metrics, not averaged per seed. :func:`run_detection` flies a run's clean cell and one cell per
attack through :func:`~asgard.eval.detector.evaluate_detection` (the evaluator of Table 2, the same evaluation
env as :func:`~asgard.experiments.cells.attack_env`) and writes the traces, records, table and figure.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from asgard.errors import ConfigError
from asgard.eval.detection import DEFAULT_THRESHOLD, detection_roc, detection_summary
from asgard.eval.detector import DetectionTrace
from asgard.experiments.presets import ATTACKS
from asgard.experiments.tables import METHOD_LABELS, write_table_csv
from asgard.provenance import PROVENANCE_KEY, current
from asgard.utils.config import to_plain

__all__ = ["DETECTION_ATTACKS", "DETECTION_META", "HEADS", "detection_rows", "markdown_detection_table", "plot_roc",
           "read_detection", "roc_rows", "run_detection", "write_detection"]

Row = dict[str, Any]

DETECTION_ATTACKS: tuple[str, ...] = ATTACKS
"""The attacks of the detection table by default: Table 2's (pitch, roll, thrust, gain, all)."""
DETECTION_META = "detection.json"
"""The file :func:`run_detection` writes beside the traces: run, method, head, attacks, missions, seed, provenance."""
HEADS: tuple[str, ...] = ("own", "teacher")
"""Which attack-class head scores a run: its own encoder's, or (students) its teacher's on the student latent."""


def _label(method: str) -> str:
    return METHOD_LABELS.get(method, method)


def detection_rows(method: str, clean: DetectionTrace, attacked: Mapping[str, DetectionTrace],
                   threshold: float = DEFAULT_THRESHOLD, head: str = "own", mute_s: float = 0.0) -> list[Row]:
    """One row per attack of ``attacked`` (in its order): the method, the head, the attack, ``mute_s`` and every
    :func:`~asgard.eval.detection.detection_summary` metric against the clean trace ``clean``, the detector muted
    for the first ``mute_s`` seconds of each episode (:meth:`DetectionTrace.muted`; 0: never)."""
    quiet = clean.muted(mute_s)
    return [{"table": "detection", "method": method, "label": _label(method), "head": head, "attack": attack,
             "mute_s": float(mute_s), **detection_summary(trace.muted(mute_s), quiet, threshold)}
            for attack, trace in attacked.items()]


def _pct(v: float) -> str:
    return f"{100 * v:.0f} %" if math.isfinite(v) else "—"


def _num(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}f}" if math.isfinite(v) else "—"


def markdown_detection_table(rows: Sequence[Row]) -> str:
    """The detection table as markdown (one line per row; the threshold is a column, rows may differ in it)."""
    head = ["Attack", "Method", "Head", "Threshold", "Muted first, s", "Flights (attacked / clean)", "TPR",
            "Delay mean (median), s", "Class acc. in window", "FPR per flight", "FPR per minute", "AUC flight (step)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        delay = f"{_num(r['delay_mean_s'])} ({_num(r['delay_median_s'])})" if math.isfinite(r["delay_mean_s"]) else "—"
        cells = [r["attack"], r["label"], r["head"], f"{r['threshold']:g}", f"{r['mute_s']:g}",
                 f"{r['attacked_flights']} / {r['clean_flights']} ({r['clean_minutes']:.1f} min)", _pct(r["tpr"]),
                 delay, _pct(r["class_acc"]), _pct(r["fpr_flight"]), _num(r["fpr_per_min"], 3),
                 f"{_num(r['auc'], 3)} ({_num(r['auc_step'], 3)})"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def roc_rows(method: str, clean: DetectionTrace, attacked: Mapping[str, DetectionTrace],
             head: str = "own", mute_s: float = 0.0) -> list[Row]:
    """The flight-level ROC of each attack as tidy rows (one per threshold): method, head, attack, mute_s,
    threshold, fpr, tpr, auc; attacks without attacked flights, or a clean trace without clean flights, give
    none. Muted as :func:`detection_rows`."""
    rows: list[Row] = []
    quiet = clean.muted(mute_s)
    for attack, trace in attacked.items():
        try:
            roc = detection_roc(trace.muted(mute_s), quiet)
        except ConfigError:
            continue
        rows += [{"method": method, "label": _label(method), "head": head, "attack": attack, "mute_s": float(mute_s),
                  "threshold": float(x), "fpr": float(f), "tpr": float(t), "auc": roc.auc}
                 for x, f, t in zip(roc.thresholds, roc.fpr, roc.tpr, strict=True)]
    return rows


def plot_roc(rows: Sequence[Row], path: Path, title: str = "Attack detection: ROC per attack") -> Path | None:
    """Draw :func:`roc_rows` (one panel per method and head, one curve per attack, AUC in the legend) into the PNG
    ``path``, with the plotted numbers as the CSV beside it; None (and no file) when there is nothing to draw."""
    if not rows:
        return None
    from asgard.experiments.figures import _pyplot

    panels = list(dict.fromkeys((r["method"], r["head"]) for r in rows))
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.0), squeeze=False)
    for ax, (method, head) in zip(axes[0], panels, strict=True):
        mine = [r for r in rows if r["method"] == method and r["head"] == head]
        for attack in dict.fromkeys(r["attack"] for r in mine):
            curve = [r for r in mine if r["attack"] == attack]
            ax.step([r["fpr"] for r in curve], [r["tpr"] for r in curve], where="post",
                    label=f"{attack} (AUC {curve[0]['auc']:.3f})")
        ax.plot([0, 1], [0, 1], ":", color="grey", lw=1, label="chance")
        ax.set(xlim=(-0.02, 1.02), ylim=(-0.02, 1.02), xlabel="false-positive rate (clean flights)",
               ylabel="true-positive rate (attacked flights)", title=f"{mine[0]['label']}, {head} head")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    write_table_csv(list(rows), path.with_suffix(".csv"))
    return path


def _run_method(run: Path) -> str:
    from asgard.deploy.onboard import ONBOARD_STEM
    from asgard.methods.student import is_student_run, load_student_config
    from asgard.methods.training import load_train_config

    if (run / f"{ONBOARD_STEM}.json").is_file():
        from asgard.deploy.onboard import OnboardController

        return OnboardController.load(run).spec.method
    return load_student_config(run).method if is_student_run(run) else load_train_config(run).method


def _teacher_run(run: Path, teacher: Path | None) -> Path:
    """The teacher run of a student run: ``teacher``, else its config's path (as given, else beside the run)."""
    from asgard.methods.student import is_student_run, load_student_config

    if teacher is not None:
        return Path(teacher)
    if not is_student_run(run):
        raise ConfigError(f"head='teacher' reads a student latent with its teacher's head; {run} is not a student "
                          "run (its own head is a teacher's already: use head='own')")
    stored = Path(load_student_config(run).teacher)
    for candidate in (stored, run.parent / stored.name):
        if (candidate / "config.json").is_file():
            return candidate
    raise ConfigError(f"the teacher run {stored} of {run} is not found (nor beside the run); give its directory")


def run_detection(run: Path | str, out: Path | str, attacks: Sequence[str] = DETECTION_ATTACKS, missions: int = 32,
                  seed: int = 12345, threshold: float = DEFAULT_THRESHOLD, head: str = "own",
                  teacher: Path | str | None = None, mute_s: float = 0.0,
                  echo: Callable[[str], Any] | None = None) -> list[Row]:
    """Fly ``run``'s controller on ``missions`` clean missions and ``missions`` missions under each attack
    (seed ``seed``), scoring every step with the attack-class head, and write into ``out``:
    ``<attack>.npz`` traces and ``<attack>_records.csv`` (``none`` for the clean cell), ``detection.json`` (what
    was flown, the code's provenance), ``detection.csv`` and ``detection.md`` (the table at ``threshold``;
    :func:`write_detection` rebuilds them at another), ``roc.png`` and ``roc.csv``. Returns the table's rows.

    Args:
        head: ``own`` (the controller's encoder head: the deployed detector) or ``teacher`` (a student run's
            teacher head on the student latent; ``teacher`` overrides the teacher run the student's config names).
        mute_s: the table's detector is muted for this long at each episode's start (the traces keep every step).
    """
    from asgard.deploy.fly import load_controller
    from asgard.errors import check_choice
    from asgard.eval import write_records
    from asgard.eval.detector import evaluate_detection, teacher_attack_head
    from asgard.experiments.cells import attack_env

    check_choice("head", head, HEADS)
    if "none" in attacks:
        raise ConfigError("attacks: 'none' is the clean cell, flown always; list attack presets only")
    run, out = Path(run), Path(out)
    controller, env, _ = load_controller(run)
    method = _run_method(run)
    classifier = teacher_attack_head(_teacher_run(run, None if teacher is None else Path(teacher))) \
        if head == "teacher" else None
    traces: dict[str, DetectionTrace] = {}
    for attack in ("none", *attacks):
        records, trace = evaluate_detection(controller, attack_env(env, attack), missions, seed=seed, head=classifier)
        out.mkdir(parents=True, exist_ok=True)
        write_records(records, out / f"{attack}_records.csv")
        trace.save(out / f"{attack}.npz")
        traces[attack] = trace
        if echo is not None:
            echo(f"{attack}: {missions} missions flown")
    meta = {"run": str(run), "method": method, "head": head, "attacks": list(attacks), "missions": missions,
            "seed": seed, PROVENANCE_KEY: to_plain(current())}
    (out / DETECTION_META).write_text(json.dumps(meta, indent=2))
    return write_detection(out, threshold, mute_s)


def read_detection(folder: Path | str) -> tuple[dict[str, Any], DetectionTrace, dict[str, DetectionTrace]]:
    """What :func:`run_detection` wrote into ``folder``: its metadata, the clean trace and each attack's trace."""
    folder = Path(folder)
    if not (folder / DETECTION_META).is_file():
        raise ConfigError(f"{folder} holds no {DETECTION_META}; write it with run_detection (asgard detect)")
    meta = json.loads((folder / DETECTION_META).read_text())
    clean = DetectionTrace.load(folder / "none.npz")
    return meta, clean, {a: DetectionTrace.load(folder / f"{a}.npz") for a in meta["attacks"]}


def write_detection(folder: Path | str, threshold: float = DEFAULT_THRESHOLD, mute_s: float = 0.0) -> list[Row]:
    """Rebuild the detection table (``detection.csv``, ``detection.md``) at ``threshold`` and the ROC figure
    (``roc.png``, ``roc.csv``) from the traces in ``folder`` (no flight), the detector muted for the first
    ``mute_s`` seconds of each episode; returns the table's rows."""
    folder = Path(folder)
    meta, clean, traces = read_detection(folder)
    method, head = meta["method"], meta["head"]
    rows = detection_rows(method, clean, traces, threshold, head, mute_s)
    write_table_csv(rows, folder / "detection.csv")
    (folder / "detection.md").write_text(markdown_detection_table(rows))
    muted = f", muted for the first {mute_s:g} s" if mute_s else ""
    plot_roc(roc_rows(method, clean, traces, head, mute_s), folder / "roc.png",
             f"Attack detection of {_label(method)} ({head} head{muted}): ROC per attack, "
             f"{meta['missions']} missions each")
    return rows
