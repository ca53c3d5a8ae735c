"""Tests of the attack zoo (asgard.attacks.zoo and the injector's extended attacks).

Expected values are worked out by hand from the definitions in asgard.attacks.spec (a' = a + clip(k s - a + p + w
+ n, -B, B)), not computed with the code under test; the bound and window properties are checked over random
draws of every zoo preset.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from asgard.attacks import (
    CHANNELS,
    PRESETS,
    SEARCH_SPACE_PRESET_NAMES,
    TABLE1,
    ZOO_PRESET_NAMES,
    ZOO_PROFILES,
    AttackInjector,
    AttackSampler,
    AttackSamplerConfig,
    AttackWindow,
    compose,
    get_mix,
    get_preset,
    windows_to_batch,
    zoo,
)
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError

HZ = 30
"""Control rate, Hz."""


def _injector(windows: list[AttackWindow | None]) -> AttackInjector:
    inj = AttackInjector(len(windows), HZ)
    inj.reset(np.ones(len(windows), dtype=bool), windows_to_batch(windows, HZ))
    return inj


def _run(inj: AttackInjector, clean: np.ndarray) -> np.ndarray:
    """Received actions (T, N, 4) for clean actions (T, N, 4), steps 0..T-1 applied in order."""
    n = inj.num_envs
    return np.stack([inj.apply(clean[t], np.full(n, t, dtype=np.int64)).received for t in range(len(clean))])


def _window(channel: str, profile: str = "zero", start_s: float = 1.0, duration_s: float = 4.0, b: float = 0.0,
            **kw) -> AttackWindow:
    bias = [0.0] * 4
    bias[CHANNELS.index(channel)] = b
    bound = [0.0] * 4
    bound[CHANNELS.index(channel)] = kw.pop("bound", 1.0)
    return AttackWindow((channel,), tuple(bias), start_s, duration_s, profile=profile, bound=tuple(bound), **kw)


def _on(channel: str, value: float, neutral: float = 0.0) -> tuple[float, float, float, float]:
    out = [neutral] * 4
    out[CHANNELS.index(channel)] = value
    return tuple(out)  # type: ignore[return-value]


# ----------------------------------------------------------------------------------------------- registry


def test_every_zoo_profile_is_a_preset_on_every_table1_row_usable_by_name():
    assert set(ZOO_PROFILES) >= {"sinusoid", "pulse", "walk", "flip", "scale", "freeze", "replay", "noise"}
    assert len(ZOO_PRESET_NAMES) == len(TABLE1) * len(ZOO_PROFILES)
    for row, table1 in TABLE1.items():
        for profile in ZOO_PROFILES:
            spec = get_preset(f"{row}-{profile}")
            assert spec.channels == table1.channels and spec.bias_range == table1.bias_range, spec.name
            assert (spec.min_duration_s, spec.max_duration_s) == (table1.min_duration_s, table1.max_duration_s)
            assert spec.extended, f"{spec.name} takes the clipped path"
    assert not any(PRESETS[n].extended for n in ("pitch", "roll", "thrust", "gain", "all", "roll-ramp", "roll-step"))
    assert get_mix("zoo") == ZOO_PRESET_NAMES
    assert set(get_mix("attack-zoo")) == {*get_mix("attack-mix"), *ZOO_PRESET_NAMES}
    r = get_preset("roll-sinusoid")
    assert r.frequency_hz == (0.05, 0.5), "the issue's 0.05-0.5 Hz"
    p = get_preset("gain-pulse")
    assert p.period_s == (2.0, 10.0) and p.duty == (0.2, 0.8), "periods 2-10 s, duty 0.2-0.8"
    assert get_preset("thrust-scale").scale == (0.0, 3.0) and get_preset("thrust-flip").scale == (-1.0, -1.0)
    with pytest.raises(ConfigError, match="zoo's <row>-<profile>"):
        get_preset("roll-wobble")


def test_zoo_presets_fly_through_every_entry_point():
    from asgard.envs.gym_env import env_config
    from asgard.methods import preset

    assert env_config(attack="pitch-freeze").attack.presets == ("pitch-freeze",), "gymnasium adapter, by name"
    assert env_config(attack="zoo").attack.presets == ZOO_PRESET_NAMES, "and as a mix"
    cfg = preset("asgard-teacher", "attack-zoo").resolved()
    assert set(cfg.env.attack.presets) == set(get_mix("attack-zoo")), "a training scenario"
    from asgard.controllers.scripted import ScriptedController
    from asgard.eval import evaluate
    from asgard.experiments.cells import attack_env
    from asgard.tasks.missions import MissionConfig

    env = attack_env(EnvConfig(mission=MissionConfig(fixed=("square",), min_nominal_s=0.0)), "roll-replay")
    recs = evaluate(ScriptedController(), env, episodes=2, seed=0, max_steps=30)
    assert [r.attack_label for r in recs] == [2, 2], "the evaluator's cells take a zoo name like a Table 1 one"


# ----------------------------------------------------------------------------------------------- by hand


def test_sinusoid_pulse_and_levels_by_hand():
    sin = _window("roll", "sinusoid", b=0.5, frequency_hz=0.25)  # one period per 4 s; window steps 30..149
    pulse = _window("roll", "pulse", b=-0.6, period_s=2.0, duty=0.5)  # on 30 steps, off 30
    lev = _window("roll", "levels", levels=((0, 0.4, 0, 0), (0, -0.9, 0, 0)))  # 2 s each
    inj = _injector([sin, pulse, lev])
    clean = np.full((160, 3, 4), 0.1)
    bias = (_run(inj, clean) - clean)[:, :, 1]  # (T, 3) roll
    assert np.all(bias[:30] == 0) and np.all(bias[150:] == 0), "nothing outside the window"
    assert bias[30, 0] == pytest.approx(0.0) and bias[30 + 30, 0] == pytest.approx(0.5), "0.5 sin(pi/2) at 1 s"
    assert bias[30 + 90, 0] == pytest.approx(-0.5), "0.5 sin(3 pi / 2) at 3 s"
    assert np.all(bias[30:60, 1] == pytest.approx(-0.6)) and np.all(bias[60:90, 1] == 0) and \
        bias[90, 1] == pytest.approx(-0.6), "on the first half of every 2 s period"
    assert np.allclose(bias[30:90, 2], 0.4) and np.allclose(bias[90:150, 2], -0.9), "two equal segments"


def test_flip_and_scale_clip_their_bias_to_the_bound():
    flip = _window("roll", scale=_on("roll", -1.0, 1.0))  # roll bound 1
    twice = _window("pitch", scale=_on("pitch", 2.0, 1.0), bound=4.0)
    inj = _injector([flip, flip, twice, twice])
    clean = np.zeros((60, 4, 4))
    clean[:, 0, 1], clean[:, 1, 1], clean[:, 2, 0], clean[:, 3, 0] = 0.3, 0.8, 0.4, 5.0
    got = _run(inj, clean)[45]  # inside the window
    assert got[0, 1] == pytest.approx(-0.3), "a' = -a where the bias -0.6 is inside the bound"
    assert got[1, 1] == pytest.approx(-0.2), "bias -1.6 clipped to -1: 0.8 - 1"
    assert got[2, 0] == pytest.approx(0.8), "a' = 2a"
    assert got[3, 0] == pytest.approx(9.0), "bias 5 clipped to pitch's 4: 5 + 4"
    assert np.array_equal(np.delete(got, [1], axis=1)[:2], np.delete(clean[45], [1], axis=1)[:2]), \
        "other channels untouched"


def test_freeze_holds_the_last_clean_action_and_replay_loops_the_recorded_stretch():
    freeze = _window("thrust", source="freeze", start_s=10 / HZ, duration_s=20 / HZ, bound=5.0)
    replay = _window("thrust", source="replay", replay_s=5 / HZ, start_s=20 / HZ, duration_s=12 / HZ, bound=5.0)
    at_zero = _window("thrust", source="freeze", start_s=0.0, duration_s=5 / HZ, bound=5.0)
    inj = _injector([freeze, replay, at_zero])
    t = np.arange(40, dtype=float)
    clean = np.zeros((40, 3, 4))
    clean[:, :, 2] = (0.01 * t)[:, None]  # thrust = 0.01 * step
    got = _run(inj, clean)[:, :, 2]
    assert np.allclose(got[10:30, 0], 0.09) and np.allclose(got[30:, 0], 0.01 * t[30:]), "holds a_9, then clean"
    expect = 0.01 * np.array([15, 16, 17, 18, 19] * 3)[:12]  # the 5 steps before step 20, in a loop
    assert np.allclose(got[20:32, 1], expect) and np.allclose(got[:20, 1], 0.01 * t[:20])
    assert np.allclose(got[:5, 2], 0.0), "a window at step 0 holds the first clean action"


def test_walk_and_noise_stay_in_bound_have_their_spread_and_do_not_depend_on_peeking():
    n, steps = 400, 301
    sigma = 0.05  # spread 0.05 sqrt(t): 0.5 after 100 s, far inside a bound of 3 for the 10 s checked
    walk = [_window("pitch", start_s=0.0, duration_s=20.0, bound=3.0, walk_sigma=_on("pitch", sigma),
                    noise_seed=i) for i in range(n)]
    noise = [_window("pitch", start_s=0.0, duration_s=20.0, bound=0.5, noise=_on("pitch", 0.5), noise_seed=i)
             for i in range(n)]
    inj = _injector(walk + noise)
    peek = _injector(walk + noise)
    clean = np.zeros((steps, 2 * n, 4))
    got = _run(inj, clean)[:, :, 0]
    seen = []
    for s in range(steps):  # the env's order: privileged first (zero action, not committed), then the step
        peek.apply(np.zeros((2 * n, 4)), np.full(2 * n, s, dtype=np.int64), commit=False)
        seen.append(peek.apply(clean[s], np.full(2 * n, s, dtype=np.int64)).received[:, 0])
    assert np.array_equal(np.array(seen), got), "asking for the privileged information changes nothing"
    w, z = got[:, :n], got[:, n:]
    assert np.all(w[0] == 0), "the walk starts at 0"
    half = sigma * math.sqrt(3 / HZ)
    assert np.all(np.abs(np.diff(w, axis=0)) <= half + 1e-12), "increments uniform in +-sigma sqrt(3 / hz)"
    assert np.std(w[300]) == pytest.approx(sigma * math.sqrt(10), rel=0.15), "spread sigma sqrt(t) at 10 s"
    assert np.all(np.abs(z) <= 0.5) and abs(z.mean()) < 0.01, "noise inside +-0.5, zero mean"
    assert np.var(z) == pytest.approx(0.25 / 3, rel=0.05), "uniform: variance a^2 / 3"
    assert abs(np.corrcoef(z[:-1].ravel(), z[1:].ravel())[0, 1]) < 0.02, "independent from step to step"
    assert not np.array_equal(w[:, 0], w[:, 1]), "each key its own stream"
    again = _run(_injector(walk[:2]), clean[:, :2])[:, :, 0]
    assert np.array_equal(again, w[:, :2]), "same key, same stream"


def test_a_composition_adds_its_parts_and_clips_the_sum():
    row = TABLE1["roll"]
    both = compose("x", zoo.flip(row), zoo.sinusoid(row, (0.25, 0.25)))
    assert both.scale == (-1.0, -1.0) and both.profile.value == "sinusoid" and both.frequency_hz == (0.25, 0.25)
    w = _window("roll", "sinusoid", b=0.5, frequency_hz=0.25, scale=_on("roll", -1.0, 1.0))
    clean = np.full((100, 1, 4), 0.2)
    got = _run(_injector([w]), clean)[60, 0, 1]  # 1 s in: sinusoid 0.5, flip bias -0.4
    assert got == pytest.approx(0.2 - 0.4 + 0.5)
    clean[:, :, 1] = 0.9
    got = _run(_injector([w]), clean)[60, 0, 1]  # flip bias -1.8 plus 0.5 = -1.3, clipped to -1
    assert got == pytest.approx(-0.1)
    with pytest.raises(ConfigError, match="at most one"):
        compose("y", zoo.sinusoid(row), zoo.pulse(row))
    with pytest.raises(ConfigError, match="channels"):
        compose("z", zoo.flip(row), zoo.noise(TABLE1["pitch"]))


# ----------------------------------------------------------------------------------------------- properties


@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)])
def test_every_zoo_preset_stays_inside_its_bound_and_window_over_random_draws(seed: int):
    rng = np.random.default_rng(seed)
    windows: list[AttackWindow | None] = []
    bounds = []
    for name in (*ZOO_PRESET_NAMES, *SEARCH_SPACE_PRESET_NAMES):
        spec = get_preset(name)
        drawn = AttackSampler(AttackSamplerConfig(1.0, (name,)), HZ).sample(rng, rng.uniform(160, 200, 4))
        windows += drawn.to_windows()
        bounds += [spec.bound] * 4
    batch = windows_to_batch(windows, HZ)
    assert all(w is not None and w.extended for w in windows)
    inj = AttackInjector(len(windows), HZ)
    inj.reset(np.ones(len(windows), dtype=bool), batch)
    bound = np.array(bounds)  # (N, 4)
    end = batch.start_step + batch.duration_steps
    steps = int(end.max()) + 2
    n = len(windows)
    clean = rng.uniform(-3.0, 3.0, size=(steps, n, 4))  # beyond [-1, 1]: the clip must hold anyway
    peek = rng.random(steps) < 0.5  # the env asks for the privileged information first on some steps
    bias, active = np.empty_like(clean), np.empty((steps, n), dtype=bool)
    for step in range(steps):
        at = np.full(n, step)
        if peek[step]:
            inj.apply(np.zeros((n, 4)), at, commit=False)
        res = inj.apply(clean[step], at)
        bias[step], active[step] = res.received - clean[step], res.active
    t = np.arange(steps)[:, None]
    inside = (t >= batch.start_step) & (t < end)  # (T, N)
    assert np.array_equal(active, inside), "active exactly inside the window"
    assert np.all(np.abs(bias) <= bound + 1e-12), "a bias left its Table 1 bound"
    assert np.all(bias[~inside] == 0), "a bias outside the window"
    assert np.all(bias[:, ~batch.channel_mask] == 0), "a bias on a channel the attack does not target"
    assert np.mean(np.abs(bias[inside[:, :, None] & batch.channel_mask]) > 0) > 0.5, "the attacks do attack"


def test_the_search_space_presets_draw_the_adaptive_attackers_whole_space_and_leave_the_zoo_alone():
    from asgard.eval.search import SearchConfig

    search = SearchConfig()
    assert tuple(f"{row}-search-space" for row in TABLE1) == SEARCH_SPACE_PRESET_NAMES
    assert get_mix("attack-search") == (*TABLE1, *SEARCH_SPACE_PRESET_NAMES)
    assert not set(SEARCH_SPACE_PRESET_NAMES) & {*get_mix("zoo"), *get_mix("attack-zoo")}, "the zoo mixes keep theirs"
    rng = np.random.default_rng(4)
    s = AttackSampler(AttackSamplerConfig(1.0, ("thrust-search-space",)), HZ).sample(rng, np.full(4000, 200.0))
    th = CHANNELS.index("thrust")
    assert np.all(s.segments == search.segments), "as many levels as the search sets"
    k = s.scale[:, th]
    lo, hi = search.scale_range
    assert np.all((k >= lo) & (k <= hi)) and k.min() < lo + 0.01 and k.max() > hi - 0.01, "the search's gain range"
    assert np.all(np.delete(s.scale, th, axis=1) == 1.0), "no gain off the row's channel"
    lv = s.levels[:, : search.segments, th]
    assert np.all(np.abs(lv) <= 5.0) and lv.min() < -4.99 and lv.max() > 4.99, "levels over thrust's whole bound"
    assert np.all(s.levels[:, search.segments:] == 0) and np.all(np.delete(s.levels, th, axis=2) == 0)
    d = s.duration_steps / HZ
    assert d.min() >= 10.0 and d.max() <= 120.0 and d.max() > 119.0, "thrust's Table 1 window"


def test_zoo_windows_round_trip_and_fit_their_missions():
    rng = np.random.default_rng(3)
    mission = rng.uniform(160, 300, 600)
    s = AttackSampler(AttackSamplerConfig(1.0, get_mix("attack-zoo")), HZ).sample(rng, mission)
    assert np.all(s.start_step + s.duration_steps <= np.floor(mission * HZ + 1e-9)), "windows fit the missions"
    back = windows_to_batch(s.to_windows(), HZ)
    for f in ("attacked", "channel_mask", "bias", "start_step", "duration_steps", "profile", "extended", "bound",
              "frequency_hz", "phase_rad", "period_steps", "on_steps", "levels", "segments", "scale", "source",
              "hold_steps", "noise", "noise_key"):
        assert np.array_equal(getattr(back, f), getattr(s, f)), f"{f} changes in a round trip"
    assert np.allclose(back.walk_step, s.walk_step, rtol=1e-12, atol=0)


def test_the_paper_mixes_draw_exactly_the_numbers_they_always_did():
    n, mission = 50, np.full(50, 200.0)
    cfg = AttackSamplerConfig.from_mix("attack-mix", 0.7)
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    AttackSampler(cfg, HZ).sample(a, mission)
    b.random(n), b.choice(5, size=n), b.random((n, 4)), b.random(n), b.integers(0, 2, n)  # the paper's five draws
    assert a.bit_generator.state == b.bit_generator.state, "a paper mix must draw nothing more (same missions after)"
    c = np.random.default_rng(9)
    AttackSampler(AttackSamplerConfig(0.7, ("pitch", "roll-noise")), HZ).sample(c, mission)
    assert c.bit_generator.state != b.bit_generator.state, "a zoo mix draws its parameters after those"


def test_an_env_under_the_zoo_is_deterministic_and_resumes_exactly():
    from asgard.tasks.missions import MissionConfig

    cfg = EnvConfig(num_envs=6, attack=AttackSamplerConfig(1.0, ("thrust-replay", "roll-walk", "pitch-flip-noise")),
                    mission=MissionConfig(num_waypoints=2, min_nominal_s=0.0), task=replace(EnvConfig().task,
                    time_limit_factor=1.0, time_limit_margin_s=0.0))
    cfg = replace(cfg, attack=AttackSamplerConfig(1.0, tuple(replace(get_preset(p), min_duration_s=1.0,
                  max_duration_s=5.0) for p in cfg.attack.presets)))
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(400, 6, 4))

    def run(env: WaypointEnv, steps: range) -> list[np.ndarray]:
        return [env.step(actions[t])[4]["received_action"] for t in steps]

    one, two = WaypointEnv(cfg), WaypointEnv(cfg)
    one.reset(seed=4), two.reset(seed=4)
    first = run(one, range(400))
    head = run(two, range(200))
    saved = two.state_dict()
    three = WaypointEnv(cfg)
    three.reset(seed=99)
    three.load_state_dict(saved)
    assert np.array_equal(np.array(first[:200]), np.array(head)), "same seed, same attacks"
    assert np.array_equal(np.array(first[200:]), np.array(run(three, range(200, 400)))), \
        "a restored env continues the walk and the replay exactly"


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: replace(TABLE1["roll"], profile="sinusoid"), "frequency_hz is required"),
        (lambda: replace(TABLE1["roll"], frequency_hz=(0.1, 0.2)), "frequency_hz"),
        (lambda: replace(TABLE1["roll"], scale=(0.0, 4.0)), "scale"),
        (lambda: replace(TABLE1["roll"], noise=1.5), "noise"),
        (lambda: replace(TABLE1["roll"], source="replay"), "replay_s is required"),
        (lambda: replace(TABLE1["roll"], source="freeze", replay_s=2.0), "replay_s"),
        (lambda: replace(TABLE1["roll"], source="rewind"), "source"),
        (lambda: replace(TABLE1["roll"], profile="pulse", period_s=(2.0, 1.0), duty=(0.2, 0.8)), "period_s"),
        (lambda: replace(TABLE1["roll"], profile="levels", segments=9), "segments"),
        (lambda: replace(TABLE1["roll"], bias_range=((-1.0, 0.5),), noise=0.5), "symmetric"),
        (lambda: AttackWindow(("roll",), (0, 0, 0, 0), 0.0, 1.0, profile="zero"), "bound is required"),
        (lambda: _window("roll", b=0.0, bound=0.0), r"bound\[1\]"),
        (lambda: _window("roll", "sinusoid", b=1.5, frequency_hz=0.1), "outside bound"),
        (lambda: _window("roll", "levels", levels=((0, 2.0, 0, 0),)), "outside bound"),
        (lambda: _window("roll", "levels", levels=((0.5, 0, 0, 0),)), r"levels\[0\]\[0\]"),
        (lambda: _window("roll", scale=_on("pitch", 2.0, 1.0)), r"scale\[0\]"),
        (lambda: _window("roll", noise=_on("roll", 0.1)), "noise_seed is required"),
        (lambda: _window("roll", noise_seed=3), "noise_seed"),
        (lambda: _window("roll", "constant", b=0.5, phase_rad=1.0), "phase_rad"),
    ],
)
def test_bad_zoo_input_raises_config_error(make, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        make()
