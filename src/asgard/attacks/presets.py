"""Named attacks: Table 1 of the paper, the two stealthy roll attacks, and the training mixes.

Table 1 ("tab:attack-types") gives, per target action, a bias range and a maximum duration:

=======  ==========  ============
preset   bias range  max duration
=======  ==========  ============
pitch    +-4         90 s
roll     +-1         90 s
thrust   +-5         120 s
gain     +-15        150 s
all      +-1 each    60 s
=======  ==========  ============

All five use the constant profile: the drawn bias is applied in full for the whole window. The paper gives
only a maximum duration; we draw durations uniformly in [10 s, max] (10 s keeps a drawn attack long enough
to matter). In "all" each of the four channels' biases is drawn independently.

The stealthy attacks (section "Stealthy attacks") adapt ARMOR's two gradual profiles to the roll channel,
inside roll's Table 1 range +-1 and 90 s maximum:

* ``roll-ramp``: the bias magnitude grows at 1/30 per s, so the largest bias (|b| = 1) is reached 30 s into
  the window and a typical one (|b| ~ 0.5) after 15 s;
* ``roll-step``: increments of 0.1 every 3 s (the first at the window's first step), so |b| = 1 is reached
  after 9 intervals, 27 s into the window.

Both draw durations in [45 s, 90 s], so the ramp or staircase always completes within the first two thirds of
the shortest window and the full bias then holds for the rest of it.

The attack zoo (:mod:`asgard.attacks.zoo`) adds ``<row>-<profile>`` for every Table 1 row and every zoo profile
(``pitch-sinusoid``, ``roll-flip``, ``all-replay``, ...), inside the row's bound and window; the ``zoo`` mix draws
from all of them, ``attack-zoo`` from them and Table 1's five. ``<row>-search-space`` draws the adaptive
attacker's search space of a row at random; the ``attack-search`` mix (adversarial training) draws from those and
Table 1's five.
"""

from __future__ import annotations

from asgard.attacks.spec import AttackSpec, Profile
from asgard.attacks.zoo import ZOO_PROFILES, search_space, zoo_presets
from asgard.errors import ConfigError

__all__ = [
    "MIXES",
    "MIX_NAMES",
    "PRESETS",
    "PRESET_NAMES",
    "SEARCH_SPACE_PRESET_NAMES",
    "STEALTHY_MIN_DURATION_S",
    "TABLE1",
    "TABLE1_MIN_DURATION_S",
    "ZOO_PRESET_NAMES",
    "describe_presets",
    "get_mix",
    "get_preset",
]

TABLE1_MIN_DURATION_S: float = 10.0
"""Shortest window of the Table 1 presets, s (our choice: the paper gives only maximum durations)."""

STEALTHY_MIN_DURATION_S: float = 45.0
"""Shortest window of the stealthy presets, s: longer than the 30 s the slowest ramp needs to complete."""

ROLL_RAMP_RATE: float = 1.0 / 30.0
"""Growth rate of the roll-ramp bias magnitude, action units per s (reaches |b| = 1 after 30 s)."""

ROLL_STEP_SIZE: float = 0.1
"""Increment of the roll-step bias, action units."""

ROLL_STEP_INTERVAL_S: float = 3.0
"""Time between roll-step increments, s."""


def _table1(name: str, channels: tuple[str, ...], bound: float, max_duration_s: float) -> AttackSpec:
    return AttackSpec(
        name=name,
        channels=channels,
        bias_range=((-bound, bound),) * len(channels),
        max_duration_s=max_duration_s,
        min_duration_s=TABLE1_MIN_DURATION_S,
        profile=Profile.CONSTANT,
    )


TABLE1: dict[str, AttackSpec] = {
    "pitch": _table1("pitch", ("pitch",), 4.0, 90.0),
    "roll": _table1("roll", ("roll",), 1.0, 90.0),
    "thrust": _table1("thrust", ("thrust",), 5.0, 120.0),
    "gain": _table1("gain", ("gain",), 15.0, 150.0),
    "all": _table1("all", ("pitch", "roll", "thrust", "gain"), 1.0, 60.0),
}
"""Table 1's five rows (constant profile), by name."""

_ZOO = zoo_presets(TABLE1)
_SEARCH_SPACE = {spec.name: spec for spec in (search_space(row) for row in TABLE1.values())}

PRESETS: dict[str, AttackSpec] = {
    **TABLE1,
    "roll-ramp": AttackSpec(
        name="roll-ramp",
        channels=("roll",),
        bias_range=((-1.0, 1.0),),
        max_duration_s=90.0,
        min_duration_s=STEALTHY_MIN_DURATION_S,
        profile=Profile.RAMP,
        ramp_rate=ROLL_RAMP_RATE,
    ),
    "roll-step": AttackSpec(
        name="roll-step",
        channels=("roll",),
        bias_range=((-1.0, 1.0),),
        max_duration_s=90.0,
        min_duration_s=STEALTHY_MIN_DURATION_S,
        profile=Profile.STEP,
        step_size=ROLL_STEP_SIZE,
        step_interval_s=ROLL_STEP_INTERVAL_S,
    ),
    **_ZOO,
    **_SEARCH_SPACE,
}
"""Every named attack: Table 1's five (constant profile), the two stealthy roll attacks, the zoo's
``<row>-<profile>`` attacks (:mod:`asgard.attacks.zoo`) and the adaptive attacker's search space of every row
drawn at random, ``<row>-search-space`` (:func:`asgard.attacks.zoo.search_space`)."""

PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
"""Names of the presets, in registry order."""

ZOO_PRESET_NAMES: tuple[str, ...] = tuple(_ZOO)
"""Names of the zoo's presets: every Table 1 row (outer) with every zoo profile (inner)."""
SEARCH_SPACE_PRESET_NAMES: tuple[str, ...] = tuple(_SEARCH_SPACE)
"""Names of the search-space presets, ``<row>-search-space`` for every Table 1 row."""

MIXES: dict[str, tuple[str, ...]] = {
    "attack-mix": ("pitch", "roll", "thrust", "gain", "all"),
    "pitch-only": ("pitch",),
    "gain-only": ("gain",),
    "nominal": (),
    "zoo": ZOO_PRESET_NAMES,
    "attack-zoo": ("pitch", "roll", "thrust", "gain", "all", *ZOO_PRESET_NAMES),
    "attack-search": ("pitch", "roll", "thrust", "gain", "all", *SEARCH_SPACE_PRESET_NAMES),
}
"""Training mixes: the presets an attacked episode draws from (uniformly unless weighted). "attack-mix" is
Table 1's five; "pitch-only" / "gain-only" are the zero-shot training sets; "nominal" has no attacks (use it
with ``p_attack = 0``); "zoo" is the attack zoo, "attack-zoo" the zoo and Table 1's five; "attack-search" Table 1's
five and the adaptive attacker's search space of every row (adversarial training against the search)."""

MIX_NAMES: tuple[str, ...] = tuple(MIXES)
"""Names of the mixes."""


def get_preset(name: str) -> AttackSpec:
    """Return the preset called ``name``.

    Raises:
        ConfigError: ``name`` is not a preset; the message lists the allowed names.
    """
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"attack preset {name!r} is unknown; allowed presets are {describe_presets()}")
    return PRESETS[name]


def describe_presets() -> str:
    """The preset names, the zoo's as a pattern (for error messages)."""
    paper = [n for n in PRESET_NAMES if n not in _ZOO and n not in _SEARCH_SPACE]
    return (f"{paper}, the zoo's <row>-<profile> for rows {list(TABLE1)} and profiles {list(ZOO_PROFILES)}, and "
            "<row>-search-space for every row")


def get_mix(name: str) -> tuple[str, ...]:
    """Return the preset names of the mix called ``name``.

    Raises:
        ConfigError: ``name`` is not a mix; the message lists the allowed names.
    """
    if not isinstance(name, str) or name not in MIXES:
        raise ConfigError(f"attack mix {name!r} is unknown; allowed mixes are {list(MIX_NAMES)}")
    return MIXES[name]
