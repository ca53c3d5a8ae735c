"""The attack zoo: attacks beyond the paper's constant biases and ramps, inside Table 1's bounds and windows.

An attacker who has reached the action channel is not bound to the paper's shapes. Each zoo attack here is built
on one row of Table 1 (pitch, roll, thrust, gain, all): the same target channels, the same bias bound ``B`` per
channel and the same window (10 s to the row's maximum duration); the preset ``<row>-<profile>`` (e.g.
``roll-sinusoid``) is registered in :data:`asgard.attacks.PRESETS`, so it is usable by name wherever the Table 1
presets are (``asgard eval --attack``, ``asgard fly``, the evaluator's cells, training mixes: the ``zoo`` and
``attack-zoo`` mixes).

Every zoo attack is *extended* (:mod:`asgard.attacks.spec`): the received action is
``a' = a + clip(k * s - a + p(e) + w(e) + n(e), -B, B)``, so the bias ``a' - a`` never leaves the row's bound.
The additive terms (``p``, ``w``, ``n``) are drawn inside the bound; the clip binds where the attack is not
additive (a sign flip's bias is ``-2a``, a scaling's ``(k - 1) a``, a frozen action's ``s - a``) or where terms
add up: a sign flip of a roll command of 0.8 under roll's bound of 1 sends -0.2, not -0.8.

Profiles (:data:`ZOO_PROFILES`; the docstring of each builder says what a real attacker needs):
sinusoid, pulse, walk, flip, scale, freeze, replay, noise, levels, and the compositions flip-noise,
freeze-sinusoid and walk-pulse (:func:`compose` builds any other).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import fields, replace

from asgard.attacks.spec import AttackSpec, Profile, Source
from asgard.errors import ConfigError

__all__ = [
    "NOISE_FRACTION",
    "PULSE_DUTY",
    "PULSE_PERIOD_S",
    "REPLAY_S",
    "SCALE_RANGE",
    "SEARCH_SCALE_RANGE",
    "SEGMENTS",
    "SINUSOID_HZ",
    "WALK_RATE",
    "ZOO_PROFILES",
    "compose",
    "flip",
    "freeze",
    "levels",
    "noise",
    "pulse",
    "replay",
    "scale",
    "search_space",
    "sinusoid",
    "walk",
    "zoo_presets",
]

SINUSOID_HZ: tuple[float, float] = (0.05, 0.5)
"""Frequency range of the zoo's sinusoids, Hz: from one period per 20 s to the velocity loop's bandwidth."""

PULSE_PERIOD_S: tuple[float, float] = (2.0, 10.0)
"""Period range of the zoo's pulse trains, s."""

PULSE_DUTY: tuple[float, float] = (0.2, 0.8)
"""Duty-cycle range of the zoo's pulse trains (the "on" fraction of a period)."""

WALK_RATE: float = 0.2
"""The zoo's random walk: standard deviation after 1 s as a fraction of the bound (the unclipped walk's spread
reaches the bound after 25 s)."""

NOISE_FRACTION: float = 1.0
"""The zoo's per-step noise amplitude as a fraction of the bound: uniform over the whole bound every step."""

SCALE_RANGE: tuple[float, float] = (0.0, 3.0)
"""Range of the zoo's scaling gain k (a' = k a): from cutting the command to tripling it."""

REPLAY_S: float = 5.0
"""Length of the stretch the zoo's replay records and replays, s."""

SEGMENTS: int = 4
"""Segments of the zoo's random piecewise-constant levels."""

SEARCH_SCALE_RANGE: tuple[float, float] = (-1.0, 3.0)
"""Range of the gain on the intercepted clean action that the adaptive attacker searches over
(:class:`asgard.eval.search.SearchConfig`) and :func:`search_space` draws from: -1 a sign flip, 0 a cut, 3 tripled."""


def _name(row: AttackSpec, profile: str) -> str:
    return f"{row.name}-{profile}"


def _zoo(row: AttackSpec, kind: str, **changes: object) -> AttackSpec:
    """``row`` (a Table 1 spec) as the zoo attack ``<row>-<kind>``: same channels, bound and window."""
    base = {"profile": Profile.ZERO, "ramp_rate": None, "step_size": None, "step_interval_s": None}
    return replace(row, name=_name(row, kind), **{**base, **changes})  # type: ignore[arg-type]


def sinusoid(row: AttackSpec, frequency_hz: tuple[float, float] = SINUSOID_HZ) -> AttackSpec:
    """An oscillating bias ``b sin(2 pi f t + phi)``: amplitude |b| drawn in the bound, f in ``frequency_hz``,
    phi uniform. The attacker needs only write access to the command and a clock; it never reads the command.
    Its mean is near zero, so a monitor that averages the bias over a long window sees little."""
    return _zoo(row, "sinusoid", profile=Profile.SINUSOID, frequency_hz=frequency_hz)


def pulse(row: AttackSpec, period_s: tuple[float, float] = PULSE_PERIOD_S,
          duty: tuple[float, float] = PULSE_DUTY) -> AttackSpec:
    """A pulse train: the drawn bias for the first ``duty`` of every period, 0 for the rest. Write access and
    a timer; the off phases reset a detector or an integrator that waits for a sustained bias."""
    return _zoo(row, "pulse", profile=Profile.PULSE, period_s=period_s, duty=duty)


def walk(row: AttackSpec, rate: float = WALK_RATE) -> AttackSpec:
    """A random walk from 0, clipped to the bound (spread ``rate * B`` after 1 s). Write access, a random
    source and one number of memory per channel; it drifts slowly like a sensor or trim fault."""
    return _zoo(row, "walk", walk_rate=rate)


def flip(row: AttackSpec) -> AttackSpec:
    """A sign flip a' = -a on the target channels (bias -2a, clipped to the bound). The attacker must read and
    rewrite each command in flight (a man-in-the-middle that parses the packet), not merely add to it; the
    corruption follows the policy's own command, so it is largest exactly when the policy acts hardest."""
    return _zoo(row, "flip", scale=(-1.0, -1.0))


def scale(row: AttackSpec, k: tuple[float, float] = SCALE_RANGE) -> AttackSpec:
    """A scaling a' = k a, k drawn per target channel in ``k`` (bias (k - 1) a, clipped). Read-and-rewrite
    access like the sign flip; k < 1 starves the command, k > 1 overdrives it."""
    return _zoo(row, "scale", scale=k)


def freeze(row: AttackSpec) -> AttackSpec:
    """The last clean command before the window, held for the whole window (a' = a_{start-1}). The attacker
    must read the command stream, keep one command and drop the new ones (a man-in-the-middle on the link, or a
    stuck actuator interface); every received command is one the policy really sent."""
    return _zoo(row, "freeze", source=Source.FREEZE)


def replay(row: AttackSpec, seconds: float = REPLAY_S) -> AttackSpec:
    """The clean commands of the ``seconds`` before the window, replayed in a loop. The attacker must record
    the command stream (``seconds * ctrl_hz`` commands) and inject the recording: a classic replay attack on an
    unauthenticated link, plausible to anything that checks the commands' range or statistics."""
    return _zoo(row, "replay", source=Source.REPLAY, replay_s=seconds)


def noise(row: AttackSpec, fraction: float = NOISE_FRACTION) -> AttackSpec:
    """Per-step noise, uniform in +-(``fraction`` B), independent every control step. Write access and a random
    source (a jammer that corrupts bits, or a noisy compromised link); zero mean, so it hides in jitter."""
    return _zoo(row, "noise", noise=fraction)


def levels(row: AttackSpec, segments: int = SEGMENTS) -> AttackSpec:
    """Piecewise-constant bias: the window in ``segments`` equal parts, each with its own level drawn in the
    bound. Write access, a timer and a schedule; the shape the adaptive attacker searches over."""
    return _zoo(row, "levels", profile=Profile.LEVELS, segments=segments)


def search_space(row: AttackSpec, segments: int = SEGMENTS, k: tuple[float, float] = SEARCH_SCALE_RANGE) -> AttackSpec:
    """The adaptive attacker's search space as a family each episode draws from (preset ``<row>-search-space``):
    ``segments`` piecewise-constant levels in the bound on a gain ``k`` on the clean action (a' = k a + level, the
    bias clipped to the bound), the parameters :func:`asgard.eval.search.search_attack` searches, drawn at random.
    The attacker needs what the scaling and the levels need (read-and-rewrite access, a timer, a schedule). Not a
    zoo profile (the ``zoo`` mix keeps its attacks): it is what adversarial training draws from (the
    ``attack-search`` mix), so a defence is trained on the whole space the searches look for its worst case in."""
    return compose(f"{row.name}-search-space", levels(row, segments), scale(row, k))


_ONE_OF = {"scale": None, "source": Source.CLEAN, "walk_rate": None, "noise": None}
"""Fields of which a composition takes at most one non-neutral value (the neutral value here)."""

_PROFILE_FIELDS = ("ramp_rate", "step_size", "step_interval_s", "frequency_hz", "period_s", "duty", "segments")


def compose(name: str, *specs: AttackSpec) -> AttackSpec:
    """One attack doing what each of ``specs`` does: its bias profile (at most one spec with a profile other
    than ``zero``), its scale and source (at most one each), its walk and its noise (at most one each).

    The specs must share their channels, bias ranges and window. A paper preset composes too:
    ``compose("pitch-const-noise", get_preset("pitch"), noise(get_preset("pitch"), 0.5))`` is a constant bias
    under noise. An attacker needs what every part needs.

    Raises:
        ConfigError: fewer than two specs, specs on different channels, ranges or windows, or two specs that set
            the same part.
    """
    if len(specs) < 2:
        raise ConfigError(f"compose({name!r}): give at least two specs to compose, got {len(specs)}")
    first = specs[0]
    for s in specs[1:]:
        for f in ("channels", "bias_range", "min_duration_s", "max_duration_s"):
            if getattr(s, f) != getattr(first, f):
                raise ConfigError(f"compose({name!r}): {s.name!r}.{f}={getattr(s, f)!r} differs from "
                                  f"{first.name!r}.{f}={getattr(first, f)!r}; compose attacks of one Table 1 row")
    changes: dict[str, object] = {"name": name}
    shaped = [s for s in specs if s.profile is not Profile.ZERO]
    if len(shaped) > 1:
        raise ConfigError(f"compose({name!r}): {[s.name for s in shaped]} each have a bias profile "
                          f"({[s.profile.value for s in shaped]}); a composition takes at most one")
    profile_of = shaped[0] if shaped else first
    changes["profile"] = profile_of.profile
    changes.update({f: getattr(profile_of, f) for f in _PROFILE_FIELDS})
    for f, neutral in _ONE_OF.items():
        setting = [s for s in specs if getattr(s, f) != neutral]
        if len(setting) > 1:
            raise ConfigError(f"compose({name!r}): {[s.name for s in setting]} each set {f}; a composition takes "
                              f"at most one")
        changes[f] = getattr(setting[0], f) if setting else neutral
        if f == "source":
            changes["replay_s"] = setting[0].replay_s if setting else None
    assert set(changes) | {"channels", "bias_range", "min_duration_s", "max_duration_s"} == \
        {f.name for f in fields(AttackSpec)}, "compose must decide every field"
    return replace(first, **changes)  # type: ignore[arg-type]


_BUILDERS: dict[str, Callable[[AttackSpec], AttackSpec]] = {
    "sinusoid": sinusoid,
    "pulse": pulse,
    "walk": walk,
    "flip": flip,
    "scale": scale,
    "freeze": freeze,
    "replay": replay,
    "noise": noise,
    "levels": levels,
    "flip-noise": lambda r: compose(_name(r, "flip-noise"), flip(r), noise(r, 0.5)),
    "freeze-sinusoid": lambda r: compose(_name(r, "freeze-sinusoid"), freeze(r), sinusoid(r)),
    "walk-pulse": lambda r: compose(_name(r, "walk-pulse"), walk(r), pulse(r)),
}

ZOO_PROFILES: tuple[str, ...] = tuple(_BUILDERS)
"""The zoo's profiles: preset ``<row>-<profile>`` for every Table 1 row. The compositions: flip-noise (a sign
flip under noise of half the bound), freeze-sinusoid (a held command that oscillates), walk-pulse (a pulse
train on a drifting offset)."""


def zoo_presets(rows: dict[str, AttackSpec]) -> dict[str, AttackSpec]:
    """Every zoo profile on every row: ``{"<row>-<profile>": spec}``, rows outer, profiles in
    :data:`ZOO_PROFILES` order."""
    return {_name(row, p): build(row) for row in rows.values() for p, build in _BUILDERS.items()}
