"""Which code version made each run, cell, flight and search of a plan, and the refusal to mix versions.

A result's version is the :class:`~asgard.provenance.Provenance` in its JSON: a finished run's ``done.json``
(an unfinished one's :data:`~asgard.experiments.jobs.STARTED_FILE`), the JSON beside a cell's or flight's CSV, an
attack file's ``meta`` (the adaptive attacker's searches). Where there is none (written before versions were
recorded), it is the legacy version. A result is *stale* when its results version is not this code's
:data:`~asgard.provenance.RESULTS_VERSION`, and a cell also counts as stale when the run it flies (or that run's
teacher, or the search whose attack it flies) is. :func:`check_versions` refuses stale results unless told to allow
them; the report then marks them (:func:`cell_versions`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from asgard.errors import ConfigError
from asgard.experiments.jobs import EvalJob, FlightJob, TrainJob, started_provenance
from asgard.experiments.presets import Plan
from asgard.experiments.records import importable
from asgard.provenance import RESULTS_VERSION, Provenance, current, describe_version, read_provenance

__all__ = ["Made", "StaleResultsError", "cell_versions", "check_versions", "in_records", "in_root", "stale"]

_SHOWN = 4
"""Names listed per kind and version in the refusal (the rest are counted)."""


class StaleResultsError(ConfigError):
    """Results of another code version than this one would be reused or mixed into a report."""


@dataclass(frozen=True)
class Made:
    """One existing result and the code that made it."""

    kind: str
    """runs, cells, flights or attacks."""
    name: str
    """Run folder or CSV file name."""
    provenance: Provenance
    """Its code version."""
    where: str
    """The folder it is in (a reproduction root or a records folder)."""


def _json(path: Path) -> Provenance:
    """The provenance in the JSON at ``path`` (legacy where there is no such file)."""
    return read_provenance(json.loads(path.read_text()) if path.is_file() else {}, str(path))


def _attack_json(path: Path) -> Provenance:
    """The provenance in an attack file's ``meta`` (legacy where it has none)."""
    meta = json.loads(path.read_text()).get("meta", {}) if path.is_file() else {}
    return read_provenance(meta if isinstance(meta, dict) else {}, str(path))


def run_provenance(run_dir: Path) -> Provenance:
    """The code version of a run folder: its ``done.json``'s, or who started it while unfinished."""
    done = Path(run_dir) / "done.json"
    return _json(done) if done.is_file() else started_provenance(run_dir)


def in_root(plan: Plan, root: Path) -> list[Made]:
    """The plan's runs (finished or under way), cells and flights that exist under ``root``, with versions."""
    root = Path(root)
    out = [Made("runs", j.run_dir(root).name, run_provenance(j.run_dir(root)), str(root))
           for j in plan.train if j.run_dir(root).is_dir()]
    for kind, jobs in (("cells", plan.evals), ("flights", plan.flights)):
        out += [Made(kind, j.path(root).name, _json(j.path(root).with_suffix(".json")), str(root))
                for j in jobs if j.done(root)]
    out += [Made("attacks", j.path(root).name, _attack_json(j.path(root)), str(root))
            for j in plan.searches if j.done(root)]
    return out


def in_records(plan: Plan, root: Path, records: Path) -> list[Made]:
    """What ``asgard reproduce --records`` would import from ``records`` into ``root``, with versions."""
    found = importable(plan.train, [j.path(root) for j in plan.evals], [j.path(root) for j in plan.flights],
                       root, records, [j.path(root) for j in plan.searches])
    made = {"runs": run_provenance, "attacks": _attack_json}
    return [Made(kind, target.name, made[kind](record) if kind in made else _json(record.with_suffix(".json")),
                 str(records)) for kind, record, target in found]


def stale(made: Sequence[Made]) -> list[Made]:
    """The results of another results version than this code's."""
    return [m for m in made if m.provenance.results_version != RESULTS_VERSION]


def _names(items: Sequence[Made]) -> str:
    names = sorted(m.name for m in items)
    more = f" and {len(names) - _SHOWN} more" if len(names) > _SHOWN else ""
    return ", ".join(names[:_SHOWN]) + more


def describe_stale(bad: Sequence[Made]) -> list[str]:
    """One line per (folder, version) of ``bad``: the version, its commits and the results, by kind."""
    lines = []
    for where, version in sorted({(m.where, m.provenance.results_version) for m in bad}):
        mine = [m for m in bad if (m.where, m.provenance.results_version) == (where, version)]
        commits = sorted({m.provenance.short for m in mine})
        kinds = "; ".join(f"{len(of)} {kind} ({_names(of)})" for kind in ("runs", "cells", "flights", "attacks")
                          if (of := [m for m in mine if m.kind == kind]))
        lines.append(f"{where}: {describe_version(version)}, commit(s) {', '.join(commits)}: {kinds}")
    return lines


def check_versions(made: Sequence[Made], allow_stale: bool) -> list[Made]:
    """The stale results among ``made``; refuses them unless ``allow_stale``.

    Raises:
        StaleResultsError: some result is of another results version than this code's, and not ``allow_stale``;
            the message names both versions and the results.
    """
    bad = stale(made)
    if bad and not allow_stale:
        now = current()
        raise StaleResultsError(
            f"refusing to mix results of different code versions: this code makes {describe_version(RESULTS_VERSION)}"
            f" (asgard.provenance.RESULTS_VERSION; commit {now.short}), but these were made by another:\n  - "
            + "\n  - ".join(describe_stale(bad)) + "\nRuns, cells and records written before versions were recorded "
            "(such as the committed results/reproduce/*/records) are legacy, version 0, and are reused only with "
            "--allow-stale. Rerun into a fresh --root (or delete the stale ones), or pass --allow-stale to reuse "
            "them anyway: the report then marks every stale run, cell and flight and the version it came from.")
    return bad


def cell_versions(job: EvalJob | FlightJob, root: Path) -> set[int]:
    """The results versions a finished cell or flight rests on: its own and those of the runs it flies (a
    student's teacher too) and of the search whose attack it flies, where they exist under ``root``."""
    versions = {_json(job.path(root).with_suffix(".json")).results_version}
    search = job.search if isinstance(job, EvalJob) else None
    if search is not None and search.done(root):
        versions.add(_attack_json(search.path(root)).results_version)
    run: TrainJob | None = job.run
    while run is not None:
        if run.run_dir(root).is_dir():
            versions.add(run_provenance(run.run_dir(root)).results_version)
        run = run.teacher
    return versions
