"""A reproduction's records: what a report folder keeps of its runs and cells, and how a new root reuses them.

The run folders (checkpoints, full metrics) are large and not committed; the records are small and are. A report
copies into ``<out>/records/``: every finished cell's CSV, attitude trace and JSON (worker time), the flights, and
for every finished run its training curve and ``done.json`` (``runs/<run name>/``). :func:`import_records` copies
them back into a reproduction root, so that on a fresh machine a reproduction retrains and re-evaluates only what
its records lack: a cell, a flight or a run is imported only where the root has none of it. Names carry the config
hash, so a record is only ever reused by the job that made it. An imported run has its config and curve but no
checkpoints (its folder holds :data:`asgard.runner.IMPORTED_MARKER`): it counts as finished, and a job that would
need its weights says so.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Sequence
from pathlib import Path

from asgard.experiments.jobs import TrainJob
from asgard.runner import IMPORTED_MARKER

__all__ = ["CURVE_COLUMNS", "IMPORT_LOG", "RUN_FILES", "copy_records", "import_records", "importable",
           "imported"]

CURVE_COLUMNS: tuple[str, ...] = ("iteration", "timesteps", "train/episode_return", "train/episode_length",
                                  "train/episodes")
"""The metrics.csv columns a run's record keeps (what the training curves read)."""
IMPORT_LOG = "imported_records.json"
"""File in a reproduction root listing what was imported from records (see :func:`imported`)."""
RUN_FILES: tuple[str, ...] = ("config.json", "done.json")
"""What a run's record keeps whole besides its curve: the resolved config and the finish record (last, since a
run is finished exactly when its ``done.json`` exists)."""


def _companions(cell: Path) -> list[Path]:
    """A cell CSV's attitude trace and JSON, where they exist."""
    return [p for p in (cell.with_name(f"{cell.stem}_attitude.csv"), cell.with_suffix(".json")) if p.is_file()]


def _json_of(flight: Path) -> list[Path]:
    """A flight CSV's JSON summary, where it exists."""
    return [p for p in (flight.with_suffix(".json"),) if p.is_file()]


def _copy_curve(src: Path, dest: Path) -> None:
    """``src`` metrics.csv with only :data:`CURVE_COLUMNS` to ``dest``."""
    with open(src, newline="") as f:
        reader = csv.DictReader(f)
        keep = [c for c in CURVE_COLUMNS if c in (reader.fieldnames or [])]
        rows = [{c: r[c] for c in keep} for r in reader]
    with open(dest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keep)
        writer.writeheader()
        writer.writerows(rows)


def copy_records(runs: Sequence[TrainJob], cells: Sequence[Path], flights: Sequence[Path], root: Path,
                 dest: Path) -> list[Path]:
    """Copy the finished ``cells`` (with their companions), ``flights`` (CSV and JSON) and ``runs`` (curve and
    ``done.json``) into ``dest``, emptied first so it holds exactly the records of one report; returns the copies."""
    if dest.is_dir():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    copies = [Path(shutil.copy2(p, dest / p.name)) for c in cells for p in (c, *_companions(c))]
    for p in flights:
        (dest / "flights").mkdir(exist_ok=True)
        copies += [Path(shutil.copy2(q, dest / "flights" / q.name)) for q in (p, *_json_of(p))]
    for job in runs:
        run_dir = job.run_dir(root)
        if not job.done(root) or not (run_dir / "metrics.csv").is_file():
            continue
        target = dest / "runs" / run_dir.name
        target.mkdir(parents=True)
        _copy_curve(run_dir / "metrics.csv", target / "metrics.csv")
        copies += [target / "metrics.csv", *(Path(shutil.copy2(run_dir / n, target / n)) for n in RUN_FILES)]
    return copies


def imported(root: Path) -> dict[str, list[str]]:
    """What :func:`import_records` brought into ``root`` so far: file or folder names per kind (runs, cells,
    flights) and the record folders they came from (sources)."""
    log = Path(root) / IMPORT_LOG
    return json.loads(log.read_text()) if log.is_file() else {"sources": [], "runs": [], "cells": [], "flights": []}


def importable(runs: Sequence[TrainJob], cells: Sequence[Path], flights: Sequence[Path], root: Path,
               src: Path) -> list[tuple[str, Path, Path]]:
    """What :func:`import_records` would copy from ``src`` into ``root``: ``(kind, record, target)`` per cell,
    flight (record: its CSV under ``src``) and run (record: its folder under ``src/runs``) that ``root`` lacks."""
    src = Path(src)
    out: list[tuple[str, Path, Path]] = []
    for kind, paths, folder in (("cells", cells, src), ("flights", flights, src / "flights")):
        out += [(kind, folder / p.name, p) for p in paths if not p.is_file() and (folder / p.name).is_file()]
    for job in runs:
        run_dir, record = job.run_dir(root), src / "runs" / job.run_dir(root).name
        # a run folder in the root (even unfinished) is never overwritten
        if not run_dir.exists() and all((record / n).is_file() for n in ("metrics.csv", *RUN_FILES)):
            out.append(("runs", record, run_dir))
    return out


def import_records(runs: Sequence[TrainJob], cells: Sequence[Path], flights: Sequence[Path], root: Path,
                   src: Path) -> dict[str, int]:
    """Copy into ``root`` the records under ``src`` of the given jobs that ``root`` lacks (:func:`importable`);
    returns how many of each kind were imported (and adds their names to ``root``'s :data:`IMPORT_LOG`).
    ``cells`` and ``flights`` are the paths the jobs write under ``root``."""
    log = imported(root)
    new: dict[str, list[str]] = {"runs": [], "cells": [], "flights": []}
    for kind, record, target in importable(runs, cells, flights, root, src):
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "runs":
            target.mkdir()
            (target / IMPORTED_MARKER).write_text(json.dumps({"from": str(record)}))
            for name in ("metrics.csv", *RUN_FILES):  # done.json last: the run counts as finished from there
                shutil.copy2(record / name, target / name)
        else:
            for p in (_companions if kind == "cells" else _json_of)(record):
                shutil.copy2(p, target.parent / p.name)
            shutil.copy2(record, target)  # the CSV last: a cell is done exactly when its CSV exists
        new[kind].append(target.name)
    if any(new.values()):
        for kind, names in new.items():
            log[kind] = sorted({*log[kind], *names})
        log["sources"] = sorted({*log["sources"], str(src)})
        Path(root).mkdir(parents=True, exist_ok=True)
        (Path(root) / IMPORT_LOG).write_text(json.dumps(log, indent=1))
    return {kind: len(names) for kind, names in new.items()}
