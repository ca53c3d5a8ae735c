"""A reproduction's records: what a report folder keeps of its runs and cells, and how a new root reuses them.

The run folders (checkpoints, full metrics) are large and not committed; the records are small and are. A report
copies into ``<out>/records/``: every finished cell's CSV, attitude trace and JSON (worker time), the flights, and
for every finished run its training curve and ``done.json`` (``runs/<run name>/``), and the adaptive attacker's
attack files (``attacks/``, so the cells that fly them can be flown again). :func:`import_records` copies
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

from asgard.experiments.jobs import DETECTION_SUFFIX, TrainJob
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
    """A cell CSV's attitude trace, detection trace and JSON, where they exist."""
    return [p for p in (cell.with_name(f"{cell.stem}_attitude.csv"), cell.with_name(f"{cell.stem}{DETECTION_SUFFIX}"),
                        cell.with_suffix(".json")) if p.is_file()]


def _json_of(flight: Path) -> list[Path]:
    """A flight CSV's JSON summary, where it exists."""
    return [p for p in (flight.with_suffix(".json"),) if p.is_file()]


def _extras(kind: str, record: Path) -> list[Path]:
    """The files that travel with a record of ``kind``: a cell's companions, a flight's JSON (an attack file has
    none)."""
    return _companions(record) if kind == "cells" else _json_of(record) if kind == "flights" else []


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
                 dest: Path, attacks: Sequence[Path] = ()) -> list[Path]:
    """Copy the finished ``cells`` (with their companions), ``flights`` (CSV and JSON), ``runs`` (curve and
    ``done.json``) and ``attacks`` (attack files) into ``dest``, emptied first so it holds exactly the records of one
    report; returns the copies."""
    if dest.is_dir():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    copies = [Path(shutil.copy2(p, dest / p.name)) for c in cells for p in (c, *_companions(c))]
    for folder, paths in (("flights", flights), ("attacks", attacks)):
        for p in paths:
            (dest / folder).mkdir(exist_ok=True)
            copies += [Path(shutil.copy2(q, dest / folder / q.name)) for q in (p, *_extras(folder, p))]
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
    flights, attacks) and the record folders they came from (sources)."""
    log = Path(root) / IMPORT_LOG
    empty: dict[str, list[str]] = {"sources": [], "runs": [], "cells": [], "flights": [], "attacks": []}
    return {**empty, **json.loads(log.read_text())} if log.is_file() else empty


def importable(runs: Sequence[TrainJob], cells: Sequence[Path], flights: Sequence[Path], root: Path,
               src: Path, attacks: Sequence[Path] = ()) -> list[tuple[str, Path, Path]]:
    """What :func:`import_records` would copy from ``src`` into ``root``: ``(kind, record, target)`` per cell,
    flight, attack file (record: its file under ``src``) and run (record: its folder under ``src/runs``) that
    ``root`` lacks."""
    src = Path(src)
    out: list[tuple[str, Path, Path]] = []
    for kind, paths, folder in (("cells", cells, src), ("flights", flights, src / "flights"),
                                ("attacks", attacks, src / "attacks")):
        out += [(kind, folder / p.name, p) for p in paths if not p.is_file() and (folder / p.name).is_file()]
    for job in runs:
        run_dir, record = job.run_dir(root), src / "runs" / job.run_dir(root).name
        # a run folder in the root (even unfinished) is never overwritten
        if not run_dir.exists() and all((record / n).is_file() for n in ("metrics.csv", *RUN_FILES)):
            out.append(("runs", record, run_dir))
    return out


def import_records(runs: Sequence[TrainJob], cells: Sequence[Path], flights: Sequence[Path], root: Path,
                   src: Path, attacks: Sequence[Path] = ()) -> dict[str, int]:
    """Copy into ``root`` the records under ``src`` of the given jobs that ``root`` lacks (:func:`importable`);
    returns how many of each kind were imported (attack files only where ``attacks`` are given) and adds their
    names to ``root``'s :data:`IMPORT_LOG`. ``cells``, ``flights`` and ``attacks`` are the paths the jobs write
    under ``root``."""
    log = imported(root)
    new: dict[str, list[str]] = {"runs": [], "cells": [], "flights": [], **({"attacks": []} if attacks else {})}
    for kind, record, target in importable(runs, cells, flights, root, src, attacks):
        target.parent.mkdir(parents=True, exist_ok=True)
        if kind == "runs":
            target.mkdir()
            (target / IMPORTED_MARKER).write_text(json.dumps({"from": str(record)}))
            for name in ("metrics.csv", *RUN_FILES):  # done.json last: the run counts as finished from there
                shutil.copy2(record / name, target / name)
        else:
            for p in _extras(kind, record):
                shutil.copy2(p, target.parent / p.name)
            shutil.copy2(record, target)  # the CSV (attack file) last: a job is done exactly when it exists
        new[kind].append(target.name)
    if any(new.values()):
        for kind, names in new.items():
            log[kind] = sorted({*log[kind], *names})
        log["sources"] = sorted({*log["sources"], str(src)})
        Path(root).mkdir(parents=True, exist_ok=True)
        (Path(root) / IMPORT_LOG).write_text(json.dumps(log, indent=1))
    return {kind: len(names) for kind, names in new.items()}
