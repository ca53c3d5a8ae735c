"""Non-learning controllers (reference rows in tables, test fixtures)."""

from asgard.controllers.scripted import ScriptedController, ScriptedControllerConfig

__all__ = ["ScriptedController", "ScriptedControllerConfig"]
