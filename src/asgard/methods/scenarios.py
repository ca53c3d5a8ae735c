"""Training scenarios shared by every method: which attacks training episodes get."""

from __future__ import annotations

from asgard.attacks import AttackSamplerConfig, get_mix
from asgard.errors import ConfigError

SCENARIOS: tuple[str, ...] = ("nominal", "attack-mix", "pitch-only", "gain-only", "zoo", "attack-zoo", "attack-search")
"""nominal: no attacks; attack-mix: Table 1's five; pitch-only / gain-only: the zero-shot training sets; zoo: the
attack zoo (:mod:`asgard.attacks.zoo`); attack-zoo: the zoo and Table 1's five; attack-search: Table 1's five and
the adaptive attacker's search space of every row drawn at random (adversarial training against the search)."""


def scenario_attacks(scenario: str, p_attack: float) -> AttackSamplerConfig:
    """The attack sampler of a training scenario (``p_attack`` is ignored for ``nominal``)."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario={scenario!r} is unknown; allowed: {list(SCENARIOS)}")
    if scenario == "nominal":
        return AttackSamplerConfig(p_attack=0.0, presets=())
    return AttackSamplerConfig(p_attack=p_attack, presets=get_mix(scenario))
