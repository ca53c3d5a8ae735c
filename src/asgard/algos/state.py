"""Flat ``name -> tensor`` state for modules and optimisers, loaded strictly (never by unpickling).

A checkpoint is a safetensors file (tensors) plus a JSON file (everything else). These helpers turn a module or
an optimiser into flat tensors + JSON and back, and refuse, with a :class:`~asgard.errors.ConfigError` naming the
key and both shapes, any file whose keys or shapes do not match what the live objects expect.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from asgard.errors import ConfigError


def _shape(t: torch.Tensor) -> tuple[int, ...]:
    return tuple(int(s) for s in t.shape)


def module_tensors(module: nn.Module, prefix: str) -> dict[str, torch.Tensor]:
    """The module's ``state_dict`` as ``{prefix + key: contiguous tensor}``."""
    return {prefix + k: v.detach().contiguous() for k, v in module.state_dict().items()}


def load_module_tensors(
    module: nn.Module, tensors: Mapping[str, torch.Tensor], prefix: str, source: str
) -> None:
    """Load ``module``'s state from the keys of ``tensors`` that start with ``prefix``, strictly.

    Raises:
        ConfigError: a key the module needs is missing, a key is not the module's, or a shape or dtype differs;
            the message names the source, the key and the shapes.
    """
    expected = module.state_dict()
    found = {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
    missing = [k for k in expected if k not in found]
    if missing:
        shown = ", ".join(f"'{prefix}{k}' (expected shape {_shape(expected[k])})" for k in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise ConfigError(f"{source}: missing key(s) {shown}{more}")
    unexpected = [k for k in found if k not in expected]
    if unexpected:
        shown = ", ".join(f"'{prefix}{k}' (shape {_shape(found[k])})" for k in unexpected[:5])
        raise ConfigError(f"{source}: unexpected key(s) {shown}; the model has no such entries")
    for k, want in expected.items():
        got = found[k]
        if _shape(got) != _shape(want):
            raise ConfigError(
                f"{source}: key '{prefix}{k}' has shape {_shape(got)} in the checkpoint but the model expects "
                f"{_shape(want)}"
            )
        if got.dtype != want.dtype:
            raise ConfigError(
                f"{source}: key '{prefix}{k}' has dtype {got.dtype} in the checkpoint but the model expects "
                f"{want.dtype}"
            )
    module.load_state_dict(found, strict=True)


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, torch.Tensor):
        raise TypeError("tensor in optimiser param_groups cannot be stored as JSON")
    return value


def optimizer_tensors(optimizer: torch.optim.Optimizer, prefix: str) -> tuple[dict[str, torch.Tensor], dict]:
    """Split ``optimizer.state_dict()`` into ``{prefix + 'state/<param index>/<name>': tensor}`` and JSON."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entry in sd["state"].items():
        for name, value in entry.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{prefix}state/{pid}/{name}"] = value.detach().contiguous().clone()
            else:
                scalars.setdefault(str(pid), {})[name] = _jsonable(value)
    return tensors, {"param_groups": _jsonable(sd["param_groups"]), "state_scalars": scalars}


def load_optimizer_tensors(
    optimizer: torch.optim.Optimizer,
    tensors: Mapping[str, torch.Tensor],
    meta: Mapping[str, Any],
    prefix: str,
    source: str,
) -> None:
    """Restore an optimiser saved by :func:`optimizer_tensors`, checking groups, indices and shapes."""
    live = optimizer.state_dict()
    groups = meta.get("param_groups")
    if not isinstance(groups, list) or len(groups) != len(live["param_groups"]):
        n = len(groups) if isinstance(groups, list) else "no"
        raise ConfigError(
            f"{source}: optimiser has {n} param group(s) in the checkpoint but {len(live['param_groups'])} live"
        )
    params: dict[int, torch.Tensor] = {}
    flat_params = [p for g in optimizer.param_groups for p in g["params"]]
    for g_file, g_live in zip(groups, live["param_groups"], strict=True):
        if list(g_file.get("params", [])) != list(g_live["params"]):
            raise ConfigError(
                f"{source}: optimiser param group holds parameter indices {g_file.get('params')} in the "
                f"checkpoint but {g_live['params']} live"
            )
    for i, p in zip([i for g in live["param_groups"] for i in g["params"]], flat_params, strict=True):
        params[int(i)] = p
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        if not key.startswith(prefix + "state/"):
            continue
        rest = key[len(prefix) + len("state/") :]
        pid_s, _, name = rest.partition("/")
        pid = int(pid_s)
        if pid not in params:
            raise ConfigError(f"{source}: unexpected optimiser key '{key}' (no parameter with index {pid})")
        if value.ndim > 0 and _shape(value) != _shape(params[pid]):
            raise ConfigError(
                f"{source}: key '{key}' has shape {_shape(value)} in the checkpoint but parameter {pid} has "
                f"shape {_shape(params[pid])}"
            )
        state.setdefault(pid, {})[name] = value
    for pid_s, entry in meta.get("state_scalars", {}).items():
        state.setdefault(int(pid_s), {}).update(entry)
    names = {n for entry in state.values() for n in entry}
    for pid, entry in sorted(state.items()):
        lacking = sorted(names - set(entry))
        if lacking:
            raise ConfigError(
                f"{source}: missing optimiser key(s) {[f'{prefix}state/{pid}/{n}' for n in lacking]} "
                f"(parameter {pid}, shape {_shape(params[pid])})"
            )
    optimizer.load_state_dict({"state": state, "param_groups": [dict(g) for g in groups]})
