"""Which code made a result: the results version and the git commit, stamped on every run, cell and report, with
the machine that ran it.

A reproduction caches its runs and cells by config hash (:mod:`asgard.experiments.jobs`), and the hash does not
know the code: a change that alters numbers would reuse old cells beside new ones. So every finished run
(``done.json``), every cell and flight (the JSON beside its CSV) and every report carries a :class:`Provenance`:
:data:`RESULTS_VERSION` and the commit (with a dirty flag) of the asgard sources that made it, and
``asgard reproduce`` refuses to mix results of different versions (:mod:`asgard.experiments.versions`).
What was written before versions were recorded reads as :data:`LEGACY_VERSION`, commit unknown.

The machine (:func:`machine`: the CPU model and the torch build) is recorded beside the code because the same
code, config and seed do not make the same numbers on another CPU: torch's float kernels differ between
processors at rounding, and attacked training amplifies it into another run (docs/benchmarks.md, 2026-12-25).
So a retrained run of a lost checkpoint is the same run only on the same machine, and a report says which
machines made what it rests on. What was written before machines were recorded reads as machine None.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from asgard.errors import ConfigError

__all__ = ["CHANGELOG", "LEGACY_VERSION", "PROVENANCE_KEY", "RESULTS_VERSION", "Provenance", "current",
           "describe_version", "machine", "read_provenance"]

RESULTS_VERSION = 3
"""The version of the numbers this code makes. BUMP IT (and add a :data:`CHANGELOG` line) in the commit that
changes results on purpose: a training, evaluation or metric change that moves any run's or cell's numbers for
the same config. ``asgard reproduce`` then refuses to reuse the runs and cells of the older version beside new
ones (unless ``--allow-stale``), instead of silently mixing two codes in one report. Do not bump it for changes
that keep every number (refactors, new options off by default, docs): the commit already tells those apart. A
config change needs no bump either: the config hash already renames the runs it changes."""

LEGACY_VERSION = 0
"""The version of what was written before versions were recorded (no ``provenance`` in its JSON)."""

CHANGELOG: dict[int, str] = {
    0: "legacy: runs, cells and flights written before asgard recorded a version (up to commit 8dc60f7); the "
       "code that made them is not recorded, and records of that time are known to mix code versions (ARMOR's "
       "paper-scale Table 2 cells and Fig. 3b curves, results/README.md)",
    1: "the first recorded version: the numbers of the code at 8dc60f7 (no change of results)",
    2: "batch-invariant evaluation: controllers run their networks in fixed-size row chunks "
       "(asgard.nets.invariant), so every cell's flights change at float32 rounding, amplified by the closed loop; "
       "episodes cut off by the evaluator's step cap record the length, return and waypoints they flew. Training "
       "is unchanged (the action-path refactor of the same change was checked bit-identical on a tiny teacher, "
       "student and Baseline-RL, their curves and their evaluation records)",
    3: "stateful students: the student encoder takes one LSTM step per control step from its carried state (zeroed "
       "at episode ends) in rollouts, evaluation and deployment instead of rerunning an 80-step window from zeros, "
       "and is trained by truncated BPTT over stored 80-step rollouts (DistillConfig.n_steps 64 -> 80, minibatches of "
       "envs, 8 epochs x 8 minibatches on 64 envs); the onboard controllers' invariant chunk is 64 rows (was 16); "
       "the quick preset's Table 2 budgets grew to converged ones (4.1e6 / 1e6 steps, 32 missions). Every student "
       "run and student cell "
       "changes (their run keys move too: encoder.history_len is gone, n_steps is 80); teacher and Baseline-RL "
       "numbers are unchanged",
}
"""Every results version and what changed in it (one entry per bump)."""

PROVENANCE_KEY = "provenance"
"""The key of the provenance in a ``done.json``, a cell's or flight's JSON and a report's ``provenance.json``."""


@dataclass(frozen=True)
class Provenance:
    """The code that made a result."""

    results_version: int
    """:data:`RESULTS_VERSION` of that code (:data:`LEGACY_VERSION`: not recorded)."""
    commit: str | None
    """Git commit of the asgard sources (None: not known, e.g. outside a repository or legacy)."""
    dirty: bool | None
    """Whether the sources differed from the commit (None: not known)."""
    machine: str | None = None
    """The CPU model and torch build that ran it (:func:`machine`; None: not recorded, made before machines were)."""

    @property
    def short(self) -> str:
        """``<commit[:7]>`` (``+dirty`` when dirty), or ``unknown``."""
        if self.commit is None:
            return "unknown"
        return f"{self.commit[:7]}{'+dirty' if self.dirty else ''}"

    @property
    def legacy(self) -> bool:
        """Whether this is a result from before versions were recorded."""
        return self.results_version == LEGACY_VERSION


def describe_version(version: int) -> str:
    """``results version N``, with what it means when it is the legacy version or unknown to this code."""
    if version == LEGACY_VERSION:
        return f"results version {version} (legacy: made before asgard recorded versions, commit unknown)"
    if version not in CHANGELOG:
        return f"results version {version} (not in this code's asgard.provenance.CHANGELOG: newer code made it)"
    return f"results version {version}"


def _cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``'s first ``model name``, else :func:`platform.processor`)."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name") and ":" in line:
                    return " ".join(line.split(":", 1)[1].split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


@functools.cache
def machine() -> str:
    """This machine as provenance records it: ``<CPU model>, torch <version>`` (e.g. ``AMD EPYC, torch
    2.13.0+cpu``)."""
    import torch

    return f"{_cpu_model()}, torch {torch.__version__}"


def current() -> Provenance:
    """The provenance of results this process makes now: :data:`RESULTS_VERSION`, the sources' commit and
    :func:`machine`."""
    from asgard.runner.logger import git_info

    info, _ = git_info()
    if not info.get("available"):
        return Provenance(RESULTS_VERSION, None, None, machine())
    return Provenance(RESULTS_VERSION, str(info["commit"]), bool(info["dirty"]), machine())


def read_provenance(meta: Mapping[str, Any], where: str) -> Provenance:
    """The provenance in a result's JSON ``meta`` (a ``done.json``, a cell's JSON), or the legacy one when it has
    none. ``where`` names the file in errors.

    Raises:
        ConfigError: the provenance is malformed.
    """
    raw = meta.get(PROVENANCE_KEY)
    if raw is None:
        return Provenance(LEGACY_VERSION, None, None)
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: {PROVENANCE_KEY}={raw!r} must be an object with results_version, commit, dirty")
    version, commit, dirty = raw.get("results_version"), raw.get("commit"), raw.get("dirty")
    if isinstance(version, bool) or not isinstance(version, int) or version < 0:
        raise ConfigError(f"{where}: {PROVENANCE_KEY}.results_version={version!r} must be an integer >= 0")
    if commit is not None and not isinstance(commit, str):
        raise ConfigError(f"{where}: {PROVENANCE_KEY}.commit={commit!r} must be a string or null")
    if dirty is not None and not isinstance(dirty, bool):
        raise ConfigError(f"{where}: {PROVENANCE_KEY}.dirty={dirty!r} must be true, false or null")
    host = raw.get("machine")
    if host is not None and not isinstance(host, str):
        raise ConfigError(f"{where}: {PROVENANCE_KEY}.machine={host!r} must be a string or null")
    return Provenance(version, commit, dirty, host)
