"""Rename a reproduction root (or a records folder) made before ``TaskConfig.observe_xy`` defaulted to False.

Run keys did not move with the default: a run trained with the absolute x, y shown has the key it always had, now
the key of ``TrainJob(observe_xy=True)``, labelled ``_absxy``; a run trained with x, y hidden (the xy-ablation's,
labelled ``_relxy``) has the key of today's default job, with no tag. Only the names moved, so this renames, in
every file and folder name under ROOT, and in the ``method`` column / field of each cell's CSV and JSON:

* ``<method>_<scenario>[_tags]_relxy_seed<S>_<hash>`` -> ``<method>_<scenario>[_tags]_seed<S>_<hash>``, method
  ``<name>/relxy`` -> ``<name>``;
* ``<method>_<scenario>[_tags]_seed<S>_<hash>`` -> ``<method>_<scenario>[_tags]_absxy_seed<S>_<hash>``, method
  ``<name>`` -> ``<name>/absxy`` (every trained method; the scripted controller reads no observation and keeps
  its name).

It writes ``ROOT/.observe_xy_migrated`` and refuses a root that has one (a second pass would tag the migrated
default runs as shown). Usage: ``python scripts/migrate_observe_xy.py ROOT [--dry-run]``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
from pathlib import Path

from asgard.experiments.jobs import BASE_METHODS, STUDENT_METHODS

MARKER = ".observe_xy_migrated"
RUN = re.compile(rf"(?P<head>(?:{'|'.join(map(re.escape, (*BASE_METHODS, *STUDENT_METHODS)))})_[a-z-]+"
                 r"(?:_[A-Za-z0-9+-]+)*?)(?P<relxy>_relxy)?(?P<tail>_seed\d+_[0-9a-f]{8})")
"""A run name (``TrainJob.label`` + ``_<hash8>``) of any trained method, the ``_relxy`` tag apart."""


def new_name(name: str) -> str:
    """``name`` with its run part renamed (unchanged if it holds no run name or is already tagged shown)."""
    def sub(m: re.Match[str]) -> str:
        if m.group("head").endswith("_absxy"):
            raise SystemExit(f"{name}: already tagged _absxy; is this root migrated already?")
        return m.group("head") + ("" if m.group("relxy") else "_absxy") + m.group("tail")
    return RUN.sub(sub, name, count=1)


def new_method(method: str) -> str:
    """A cell's method as today's tables name it."""
    if method == "scripted":
        return method
    return method.removesuffix("/relxy") if method.endswith("/relxy") else f"{method}/absxy"


def _rewrite_cell(path: Path, dry: bool) -> None:
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        if isinstance(data, dict) and isinstance(data.get("method"), str):
            data["method"] = new_method(data["method"])
            if not dry:
                path.write_text(json.dumps(data, indent=2))
    elif path.suffix == ".csv":
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        if rows and "method" in rows[0]:
            for r in rows:
                r["method"] = new_method(r["method"])
            out = io.StringIO()
            writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
            if not dry:
                path.write_text(out.getvalue())


def migrate(root: Path, dry: bool) -> int:
    """Rename everything under ``root``; returns how many names changed."""
    if (root / MARKER).exists():
        raise SystemExit(f"{root}: already migrated ({MARKER} exists)")
    moved = 0
    for path in sorted(root.rglob("*"), key=lambda p: len(p.parts), reverse=True):  # deepest first
        if path.is_file() and RUN.search(path.name) and "__" in path.name:
            _rewrite_cell(path, dry)  # a cell or flight of a run (curve files under runs/ keep their columns)
        renamed = new_name(path.name)
        if renamed != path.name:
            moved += 1
            print(f"{path.relative_to(root)} -> {renamed}")
            if not dry:
                path.rename(path.with_name(renamed))
    if not dry:
        (root / MARKER).write_text("renamed by scripts/migrate_observe_xy.py\n")
    return moved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--dry-run", action="store_true")
    args = parser.parse_args(argv)
    print(f"{migrate(args.root, args.dry_run)} names changed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
