"""Defences by name, so any controller can fly with any of them (``asgard eval --defence``, evaluation cells).

* ``own``: the controller's own defence (the ASGARD monitor, a blind student's blind monitor, none for the rest);
* ``none``: no defence (the received action executes);
* ``clip``: :class:`~asgard.defences.clip.ClipDefence`, ``clip(received, -1, 1)``, the policy's box (reads only the
  received command: every threat model);
* ``own+clip``: :class:`~asgard.defences.clip.ClippedDefence`, the controller's own defence with its output cut to
  the box (reads what the own one reads; for a controller without one, as ``clip``);
* ``recompute``: :class:`~asgard.defences.recompute.RecomputeDefence`, ``clip(pi(l_t))`` (needs the policy's
  latent: ``paper`` only);
* ``observer``: :class:`~asgard.defences.observer.DisturbanceObserver` on the pipeline's stored previous command
  (``paper``; echo blinds it);
* ``observer-received``: the same observer on the received command (all it may read under ``blind-monitor``).

:func:`use_defence` puts one into a controller, :func:`fly_under` sets the threat model a controller's memory
follows (the onboard pipeline's history); the env applies the rest of the threat model itself.
"""

from __future__ import annotations

from typing import Any

from asgard.defences.protocol import Defence
from asgard.errors import ConfigError
from asgard.sim.simulator import SimConfig
from asgard.threat import ThreatModel

__all__ = ["DEFENCE_NAMES", "fly_under", "make_defence", "use_defence"]

DEFENCE_NAMES: tuple[str, ...] = ("own", "none", "clip", "own+clip", "recompute", "observer", "observer-received")
"""Names :func:`make_defence` knows (see the module docstring)."""
NEEDS_PAPER: tuple[str, ...] = ("recompute", "observer")
"""Defences that read what ``blind-monitor`` hides (the latent; the stored previous command)."""


def _actor(controller: Any) -> Any:
    """The policy head ``latent -> action mean`` of a trained controller, or a ConfigError."""
    pipeline = getattr(controller, "pipeline", None)
    if pipeline is not None and hasattr(pipeline, "actor"):  # the onboard pipeline
        return pipeline.actor
    model = getattr(controller, "model", None)
    if model is not None and hasattr(model, "actor"):  # a PolicyController / TeacherController
        return model.actor
    raise ConfigError(f"defence 'recompute' re-runs the policy on its latent; {type(controller).__name__} has no "
                      "policy network (the scripted controller has no latent)")


def make_defence(name: str, controller: Any, sim: SimConfig | None = None,
                 threat: ThreatModel | None = None) -> Defence | None:
    """The defence called ``name`` for ``controller`` (``own``: its current one), flying ``sim`` under ``threat``
    (default ``paper``).

    Raises:
        ConfigError: an unknown name (listing the allowed ones), ``recompute`` for a controller without a policy,
            or a defence that reads what ``blind-monitor`` hides under it.
    """
    from asgard.defences.observer import DisturbanceObserver, ObserverConfig

    if name not in DEFENCE_NAMES:
        raise ConfigError(f"defence {name!r} is unknown; allowed: {list(DEFENCE_NAMES)}")
    if threat is not None and threat.blind and name in NEEDS_PAPER:
        allowed = [n for n in DEFENCE_NAMES if n not in NEEDS_PAPER]
        raise ConfigError(f"defence {name!r} reads the latent or the stored previous command, which the "
                          f"blind-monitor threat model hides from a defence; allowed under it: {allowed}")
    if name == "own":
        return getattr(controller, "inner_defence", getattr(controller, "defence", None))
    if name == "none":
        return None
    if name == "clip":
        from asgard.defences.clip import ClipDefence

        return ClipDefence()
    if name == "own+clip":
        from asgard.defences.clip import ClipDefence, ClippedDefence

        own = make_defence("own", controller, sim, threat)
        return ClipDefence() if own is None else ClippedDefence(own)
    if name == "recompute":
        from asgard.defences.recompute import RecomputeDefence

        return RecomputeDefence(_actor(controller))
    reference = "stored" if name == "observer" else "received"
    return DisturbanceObserver(ObserverConfig(reference=reference), sim)


def use_defence(controller: Any, name: str, sim: SimConfig | None = None, threat: ThreatModel | None = None) -> Any:
    """``controller`` (changed in place, and returned) flying with the defence called ``name`` (:func:`make_defence`).

    The onboard pipeline keeps recording its history around the new defence (its ``inner_defence`` changes);
    any other controller's ``defence`` is replaced.
    """
    defence = make_defence(name, controller, sim, threat)
    if hasattr(controller, "inner_defence"):
        controller.inner_defence = defence
    else:
        controller.defence = defence
    return controller


def fly_under(controller: Any, threat: ThreatModel) -> Any:
    """``controller`` (changed in place, and returned) with its memory following ``threat``: the onboard
    pipeline's history records :meth:`~asgard.threat.ThreatModel.history_action`; controllers without such memory
    are unchanged (the env applies the rest of the threat model)."""
    if hasattr(controller, "threat"):
        controller.threat = threat
    return controller
