"""Small helpers shared across asgard (seeding, ...)."""

from asgard.utils.seeding import RngState, capture_rng_state, restore_rng_state, seed_everything

__all__ = ["RngState", "capture_rng_state", "restore_rng_state", "seed_everything"]
