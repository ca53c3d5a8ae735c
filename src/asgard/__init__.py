"""asgard: resilience of RL-controlled quadrotors to action-space attacks (the ASGARD paper, reproduced)."""

from asgard.errors import ConfigError

__all__ = ["ConfigError", "__version__"]
__version__ = "0.1.0"
