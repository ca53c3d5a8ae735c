"""The batched-env contract every trainer in asgard is written against.

One object steps ``num_envs`` independent copies of a task with one array operation. Arrays put the env
dimension first. Episodes reset themselves where they end ("masked auto-reset"): the observation returned for
a finished env is already the first observation of its next episode, and the last observation of the episode
that ended is in ``info["final_obs"]``. A crash is ``terminated`` (no bootstrap), a time limit is
``truncated`` (the trainer bootstraps from ``info["final_obs"]``).

``info`` returned by :meth:`BatchedEnv.step` holds at least:

- ``"final_obs"``: ``(N, obs_dim)`` float32, the observation at the end of the finished episode (valid where
  ``terminated | truncated``, anything elsewhere);
- ``"privileged"``: ``(N, priv_dim)`` float32, privileged information for the returned ``obs``;
- ``"final_privileged"``: ``(N, priv_dim)`` float32, privileged information for ``"final_obs"``;
- ``"episode"``: a dict of ``(N,)`` arrays about the episodes that ended at this step, at least ``"return"``
  (undiscounted sum of rewards), ``"length"`` (steps) and the mask ``"done"`` (bool) saying which entries are
  valid. Further keys (e.g. named reward terms summed over the episode) are logged as ``episode/<key>``.

``reset`` returns ``info`` with at least ``"privileged"``.

An env that can also report and restore its complete state (:class:`StatefulEnv`) can be resumed exactly from
a checkpoint; the runner falls back to a fresh ``reset`` (and says so) for an env that cannot.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from asgard.defences.protocol import Defence, DefenceContext

EnvState = Mapping[str, Any]
"""An env's complete state: a nested mapping whose leaves are numpy arrays or JSON values (int, float, str,
bool, None, lists of those). Arrays are stored bit-exactly in the checkpoint's safetensors file, everything
else in its JSON file (Python's json keeps integers of any size, e.g. a PCG64 state)."""


@runtime_checkable
class BatchedEnv(Protocol):
    """``num_envs`` copies of a task stepped together; see the module docstring for ``info``."""

    num_envs: int
    """Number of parallel envs N."""
    obs_dim: int
    """Size of the policy observation (float32)."""
    act_dim: int
    """Size of the action (4 for the quadrotor); the policy's actions lie in [-1, 1]."""
    priv_dim: int
    """Size of ``info["privileged"]`` (0 if the env has none)."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; return ``obs`` ``(N, obs_dim)`` float32 and ``info`` (with ``"privileged"``)."""
        ...

    def step(
        self, clean: np.ndarray, defence: Defence | None = None, context: DefenceContext | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply the clean action ``(N, act_dim)`` through the env's attack point (if any) and ``defence`` (if
        given; see :mod:`asgard.defences.protocol`); return obs, reward (N,) float32, terminated (N,) bool,
        truncated (N,) bool and info."""
        ...


@runtime_checkable
class StatefulEnv(Protocol):
    """Optional: an env whose whole state (RNG included) can be saved and restored for an exact resume."""

    def state_dict(self) -> EnvState:
        """Everything needed to continue exactly from here (see :data:`EnvState`)."""
        ...

    def load_state_dict(self, state: EnvState) -> None:
        """Restore a state returned by :meth:`state_dict`."""
        ...
