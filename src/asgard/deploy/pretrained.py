"""Pretrained models: trained runs saved as small self-contained folders, usable by name wherever a run is.

A model is a folder ``<models>/<name>/`` holding ``model.json`` (its card: what it is, the run and code version
that made it, how to make it again) and what its controller loads:

* a student (ASGARD, ARMOR) or Recurrent PPO run: its onboard artifact (``onboard.safetensors`` +
  ``onboard.json``, :mod:`asgard.deploy.onboard`), the deployed pipeline itself, plus ``env.json``, the env it was
  trained in (an artifact alone carries none), so ``asgard eval`` flies it exactly as it flies the run;
* any other run (Baseline-RL, a teacher): a trimmed run directory, ``config.json`` and its latest checkpoint.

:func:`resolve` turns a CLI argument into a path: an existing path is itself; otherwise a model name is looked up
in the models folders (:func:`models_dirs`: ``$ASGARD_MODELS``, then ``./models``, then the source checkout's
``models/``). ``asgard eval``, ``asgard fly``, ``asgard export``, ``asgard detect`` and ``asgard attack search``
all take names. ``asgard models save RUN --name NAME`` writes a model; ``asgard models list`` lists them.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from asgard.errors import ConfigError
from asgard.provenance import PROVENANCE_KEY, current
from asgard.utils.config import from_plain, to_plain

__all__ = ["ENV_FILE", "MODEL_CARD", "ModelCard", "list_models", "models_dirs", "resolve", "save_model"]

MODEL_CARD = "model.json"
"""The card's file name inside a model folder."""
ENV_FILE = "env.json"
"""The env config beside an onboard artifact (:class:`asgard.envs.EnvConfig` as plain data)."""
MAX_MODEL_BYTES = 5_000_000
"""A committed model stays under this size, bytes."""


@dataclass(frozen=True)
class ModelCard:
    """What ``model.json`` says about a model."""

    name: str
    """The model's name (its folder's)."""
    method: str
    """The method trained (``asgard.methods.METHODS`` or a student method)."""
    scenario: str
    """Its training attacks (``asgard.methods.SCENARIOS``)."""
    seed: int
    """Its training seed."""
    timesteps: int
    """Its training (or distillation) budget, env steps."""
    source_run: str
    """The run directory's name it was saved from (``<label>_<hash8>``, the reproduction's cache key)."""
    made_by: str
    """The command that trains the run (a reproduction preset or ``asgard train``)."""
    num_parameters: int
    """Learned parameters of what the model's controller runs."""
    bytes: int
    """Size of the model folder, bytes."""
    kind: str
    """``onboard`` (an onboard artifact + env) or ``run`` (a trimmed run directory)."""
    notes: str = ""
    """Free text: what was measured with it, where."""


def models_dirs() -> list[Path]:
    """Where model names are looked up, in order: ``$ASGARD_MODELS`` (if set), ``./models``, and the ``models/`` of
    the source checkout this package runs from (when installed editable)."""
    out = []
    if os.environ.get("ASGARD_MODELS"):
        out.append(Path(os.environ["ASGARD_MODELS"]))
    out.append(Path.cwd() / "models")
    checkout = Path(__file__).resolve().parents[3] / "models"
    if checkout.resolve() not in [p.resolve() for p in out]:
        out.append(checkout)
    return out


def list_models() -> dict[str, Path]:
    """Every model found in :func:`models_dirs` by name (the first folder wins)."""
    found: dict[str, Path] = {}
    for d in models_dirs():
        if d.is_dir():
            for card in sorted(d.glob(f"*/{MODEL_CARD}")):
                found.setdefault(card.parent.name, card.parent)
    return found


def resolve(run: Path | str) -> Path:
    """``run`` itself if it exists, else the folder of the model named ``run``; a ConfigError naming the known
    models if neither."""
    p = Path(run)
    if p.exists():
        return p
    known = list_models()
    if str(run) in known:
        return known[str(run)]
    raise ConfigError(f"run={str(run)!r} is neither an existing path nor a model name; known models: {sorted(known)} "
                      f"(looked in {[str(d) for d in models_dirs()]})")


def read_card(model_dir: Path | str) -> ModelCard:
    """The card of a model folder."""
    path = Path(model_dir) / MODEL_CARD
    if not path.is_file():
        raise ConfigError(f"{model_dir} is not a model folder (no {MODEL_CARD})")
    data = json.loads(path.read_text())
    data.pop(PROVENANCE_KEY, None)
    return from_plain(ModelCard, data, where=str(path))


def _folder_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def save_model(run_dir: Path | str, name: str, out_root: Path | str, made_by: str, notes: str = "") -> Path:
    """Save a trained run as the model ``out_root/name`` (replacing one of that name) and return its folder.

    Students and Recurrent PPO are saved as their onboard artifact with their env; every other run as its
    ``config.json`` and latest checkpoint. The card records the run, its code version (the provenance of the run
    and of this save) and ``made_by``, the command that trains it. Raises a ConfigError if the run's latest
    checkpoint is not its last iteration or the folder would exceed :data:`MAX_MODEL_BYTES`.
    """
    from asgard.deploy.onboard import load_onboard
    from asgard.deploy.recurrent import is_recurrent_run
    from asgard.methods.policy import checkpoint_of, load_policy
    from asgard.methods.student import is_student_run, load_student_config
    from asgard.methods.training import load_train_config

    run_dir = Path(run_dir)
    if not name or "/" in name or name.startswith("."):
        raise ConfigError(f"name={name!r} must be a plain folder name")
    ckpt = checkpoint_of(run_dir)
    meta = json.loads(ckpt.read_text())
    if meta["iteration"] < meta["num_iterations"]:
        raise ConfigError(f"{run_dir}: the run has not finished (checkpoint at iteration {meta['iteration']} of "
                          f"{meta['num_iterations']}); a model is a finished run")
    student = is_student_run(run_dir)
    onboard = student or is_recurrent_run(run_dir)
    cfg = load_student_config(run_dir) if student else load_train_config(run_dir)
    prov = run_dir / "provenance.json"
    folder = Path(out_root) / name
    tmp = folder.with_name(f".{name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    if onboard:
        controller = load_onboard(run_dir)
        controller.save(tmp)
        (tmp / ENV_FILE).write_text(json.dumps(to_plain(cfg.env), indent=1))
        kind, params = "onboard", controller.num_parameters
    else:
        shutil.copy2(run_dir / "config.json", tmp / "config.json")
        (tmp / "checkpoints").mkdir()
        for f in (ckpt, ckpt.with_suffix(".safetensors")):
            shutil.copy2(f, tmp / "checkpoints" / f.name)
        if prov.is_file():
            shutil.copy2(prov, tmp / prov.name)
        controller, _ = load_policy(tmp)  # the trimmed copy loads
        kind = "run"
        params = sum(p.numel() for n, p in controller.model.named_parameters() if not n.startswith("critic"))
    card: dict[str, Any] = {
        "name": name, "method": cfg.method, "scenario": cfg.scenario, "seed": int(cfg.run.seed),
        "timesteps": int(meta["timesteps"]), "source_run": run_dir.name, "made_by": made_by,
        "num_parameters": int(params), "bytes": 0, "kind": kind, "notes": notes,
        PROVENANCE_KEY: {"run": json.loads(prov.read_text()).get(PROVENANCE_KEY) if prov.is_file() else None,
                         "saved_by": to_plain(current())},
    }
    card["bytes"] = _folder_bytes(tmp) + len(json.dumps(card, indent=1)) + 16
    if card["bytes"] > MAX_MODEL_BYTES:
        shutil.rmtree(tmp)
        raise ConfigError(f"{run_dir}: the model would take {card['bytes']} bytes, over {MAX_MODEL_BYTES}")
    (tmp / MODEL_CARD).write_text(json.dumps(card, indent=1))
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)
    return folder


def model_env(model_dir: Path) -> Any | None:
    """The :class:`~asgard.envs.EnvConfig` saved beside an onboard artifact, or None if there is none."""
    from asgard.envs import EnvConfig

    path = Path(model_dir) / ENV_FILE
    return from_plain(EnvConfig, json.loads(path.read_text()), where=str(path)) if path.is_file() else None
