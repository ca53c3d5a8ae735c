"""Checkpoint files: ``<stem>.safetensors`` (every tensor) + ``<stem>.json`` (everything else).

Nothing is ever unpickled: tensors are read with safetensors, metadata with json. Both files are written
atomically (temporary file, then ``os.replace``); the JSON is written last and records the SHA-256 of the
tensor file, so a checkpoint counts as complete exactly when its JSON exists and the hash matches.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.numpy
import torch
from torch import nn

from asgard.algos.state import load_module_tensors
from asgard.errors import ConfigError

FORMAT = "asgard-checkpoint/1"
"""Value of the ``format`` field of every checkpoint's JSON."""

IMPORTED_MARKER = "imported.json"
"""File in a run folder rebuilt from a report's records (config, curve, ``done.json``; no checkpoints)."""

_STEM_RE = re.compile(r"^iter_(\d+)$")


def checkpoint_stem(checkpoint_dir: Path, iteration: int) -> Path:
    """Path stem (no suffix) of the checkpoint taken after ``iteration`` completed iterations."""
    return Path(checkpoint_dir) / f"iter_{iteration:06d}"


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    _atomic_write(Path(path), (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def write_checkpoint(stem: Path, tensors: Mapping[str, torch.Tensor | np.ndarray], meta: Mapping[str, Any]) -> Path:
    """Write ``stem.safetensors``, then ``stem.json`` (``format``, file name and hash added); return the JSON path."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        k: (v.detach().cpu().contiguous().numpy() if isinstance(v, torch.Tensor) else np.ascontiguousarray(v))
        for k, v in tensors.items()
    }
    blob = safetensors.numpy.save(arrays)
    st_path = stem.with_suffix(".safetensors")
    _atomic_write(st_path, blob)
    full_meta = {"format": FORMAT, "tensors_file": st_path.name, "sha256": hashlib.sha256(blob).hexdigest(), **meta}
    json_path = stem.with_suffix(".json")
    write_json_atomic(json_path, full_meta)
    return json_path


def read_checkpoint(path: Path | str) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read a checkpoint given its ``.json``, ``.safetensors`` or stem path.

    Returns:
        ``(tensors, meta)``: every tensor (as torch tensors) and the JSON metadata.

    Raises:
        ConfigError: missing files, an unknown format, or a tensor file whose hash does not match.
    """
    path = Path(path)
    stem = path.with_suffix("") if path.suffix in (".json", ".safetensors") else path
    json_path = stem.with_suffix(".json")
    if not json_path.is_file():
        raise ConfigError(f"checkpoint {json_path} does not exist")
    meta = json.loads(json_path.read_text())
    if meta.get("format") != FORMAT:
        raise ConfigError(f"checkpoint {json_path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    st_path = json_path.with_name(meta["tensors_file"])
    if not st_path.is_file():
        raise ConfigError(f"checkpoint {json_path}: tensor file {st_path} is missing")
    blob = st_path.read_bytes()
    if hashlib.sha256(blob).hexdigest() != meta.get("sha256"):
        raise ConfigError(f"checkpoint {json_path}: {st_path.name} does not match the SHA-256 recorded in the JSON")
    tensors = {k: torch.from_numpy(v) for k, v in safetensors.numpy.load(blob).items()}
    return tensors, meta


def latest_checkpoint(checkpoint_dir: Path | str) -> Path | None:
    """The JSON path of the complete checkpoint with the most iterations in ``checkpoint_dir`` (None if none)."""
    d = Path(checkpoint_dir)
    if not d.is_dir():
        return None
    best: tuple[int, Path] | None = None
    for p in d.glob("iter_*.json"):
        m = _STEM_RE.match(p.stem)
        if m and p.with_suffix(".safetensors").is_file():
            it = int(m.group(1))
            if best is None or it > best[0]:
                best = (it, p)
    return None if best is None else best[1]


def load_model_weights(path: Path | str, module: nn.Module, prefix: str = "model/") -> dict[str, Any]:
    """Load only the model part (``prefix`` keys) of a checkpoint into ``module``, strictly; return the metadata."""
    tensors, meta = read_checkpoint(path)
    load_module_tensors(module, tensors, prefix, str(path))
    return meta


# ---- env state (nested mapping of arrays and JSON values) ----
def flatten_env_state(state: Mapping[str, Any], prefix: str = "env/") -> tuple[dict[str, np.ndarray], Any]:
    """Split an env state into ``{prefix + path: array}`` and a JSON tree with ``{"__tensor__": key}`` leaves."""
    arrays: dict[str, np.ndarray] = {}

    def walk(node: Any, path: str) -> Any:
        if isinstance(node, np.ndarray):
            key = prefix + path
            arrays[key] = np.ascontiguousarray(node)
            return {"__tensor__": key}
        if isinstance(node, Mapping):
            return {"__dict__": {str(k): walk(v, f"{path}/{k}" if path else str(k)) for k, v in node.items()}}
        if isinstance(node, np.generic):
            return node.item()
        if isinstance(node, tuple | list):
            return [walk(v, f"{path}/{i}") for i, v in enumerate(node)]
        if node is None or isinstance(node, bool | int | float | str):
            return node
        raise ConfigError(f"env state entry {path!r} has type {type(node).__name__}; use arrays or JSON values")

    return arrays, walk(state, "")


def unflatten_env_state(tree: Any, tensors: Mapping[str, torch.Tensor]) -> Any:
    """Inverse of :func:`flatten_env_state` (arrays come back as NumPy arrays of their saved dtype)."""
    if isinstance(tree, dict) and "__tensor__" in tree:
        key = tree["__tensor__"]
        if key not in tensors:
            raise ConfigError(f"checkpoint: env state key {key!r} is missing from the tensor file")
        return tensors[key].numpy().copy()
    if isinstance(tree, dict) and "__dict__" in tree:
        return {k: unflatten_env_state(v, tensors) for k, v in tree["__dict__"].items()}
    if isinstance(tree, list):
        return [unflatten_env_state(v, tensors) for v in tree]
    return tree
