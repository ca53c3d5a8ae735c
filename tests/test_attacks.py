"""Tests of asgard.attacks: channels, specs/presets, the sampler and the injector.

Expected values are written out by hand from the paper's Table 1 and from the profile definitions
(constant / ramp / step), not computed with the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from asgard.attacks import (
    CHANNELS,
    PRESETS,
    PRIVILEGED_DIM,
    PRIVILEGED_FIELDS,
    AttackInjector,
    AttackSampler,
    AttackSamplerConfig,
    AttackSpec,
    AttackWindow,
    BatchWindows,
    attack_class,
    get_mix,
    get_preset,
    parse_channels,
    windows_to_batch,
)
from asgard.errors import ConfigError

HZ = 30
"""Control rate used throughout, Hz."""


def _clean(n: int, seed: int = 0) -> np.ndarray:
    """(n, 4) policy-like actions in [-1, 1]."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, 4))


def _injector(windows: list[AttackWindow | None]) -> AttackInjector:
    inj = AttackInjector(len(windows), HZ)
    inj.reset(np.ones(len(windows), dtype=bool), windows_to_batch(windows, HZ))
    return inj


def _at(inj: AttackInjector, step: int, clean: np.ndarray):
    return inj.apply(clean, np.full(inj.num_envs, step, dtype=np.int64))


# ----------------------------------------------------------------------------------------------- channels


def test_channels_and_classes() -> None:
    assert CHANNELS == ("pitch", "roll", "thrust", "gain"), f"channel order is the paper's action: {CHANNELS}"
    assert parse_channels("roll,pitch") == ("pitch", "roll"), "channel sets come back in action order"
    assert parse_channels("all") == CHANNELS, "'all' names all four channels"
    masks = np.array(
        [
            [False, False, False, False],
            [True, False, False, False],
            [False, True, False, False],
            [False, False, True, False],
            [False, False, False, True],
            [True, True, False, False],
            [True, True, True, True],
        ]
    )
    labels = attack_class(masks)
    assert labels.tolist() == [0, 1, 2, 3, 4, 5, 5], f"labels none/pitch/roll/thrust/gain/multi, got {labels}"


def test_presets_match_table1() -> None:
    table1 = {  # name: (channels, bound, max duration s), from the paper's Table 1
        "pitch": (("pitch",), 4.0, 90.0),
        "roll": (("roll",), 1.0, 90.0),
        "thrust": (("thrust",), 5.0, 120.0),
        "gain": (("gain",), 15.0, 150.0),
        "all": (("pitch", "roll", "thrust", "gain"), 1.0, 60.0),
    }
    for name, (channels, bound, max_s) in table1.items():
        spec = get_preset(name)
        assert spec.channels == channels, f"{name}: channels {spec.channels} != {channels}"
        assert spec.bias_range == ((-bound, bound),) * len(channels), f"{name}: range {spec.bias_range}"
        assert spec.max_duration_s == max_s, f"{name}: max duration {spec.max_duration_s} != {max_s}"
        assert spec.profile == "constant", f"{name}: Table 1 attacks are constant, got {spec.profile}"
    for name in ("roll-ramp", "roll-step"):
        spec = get_preset(name)
        assert spec.channels == ("roll",), f"{name} attacks roll"
        assert spec.bias_range == ((-1.0, 1.0),), f"{name} stays inside roll's Table 1 range"
        assert spec.max_duration_s == 90.0, f"{name} keeps roll's 90 s maximum"
    assert get_preset("roll-ramp").ramp_rate == pytest.approx(1 / 30), "roll-ramp grows at 1/30 per s"
    assert get_preset("roll-step").step_size == 0.1, "roll-step increments are 0.1"
    assert get_preset("roll-step").step_interval_s == 3.0, "roll-step increments every 3 s"
    assert get_mix("attack-mix") == ("pitch", "roll", "thrust", "gain", "all"), "attack-mix is Table 1's five"
    assert get_mix("nominal") == (), "nominal has no attacks"


# ----------------------------------------------------------------------------------------------- injector


def test_no_attack_leaves_action_exactly() -> None:
    n = 16
    inj = AttackInjector(n, HZ)
    clean = _clean(n)
    for step in (0, 1, 100, 5000):
        res = _at(inj, step, clean)
        assert np.array_equal(res.received, clean), f"no attack must leave the action unchanged (step {step})"
        assert np.array_equal(res.clean, clean), "clean is a copy of the input"
        assert res.clean is not clean, "clean must be a copy, not the caller's array"
        assert not res.active.any(), "no env is active without an attack"
        assert np.all(res.label == 0), "label is 0 (none) without an attack"
        assert np.all(res.privileged == 0), "privileged info is all zeros without an attack"
        assert res.privileged.shape == (n, PRIVILEGED_DIM), f"privileged shape {res.privileged.shape}"
        assert res.privileged.dtype == np.float32, "privileged is float32"


@pytest.mark.parametrize("c", range(4))
def test_single_channel_attack_changes_only_that_channel(c: int) -> None:
    name = CHANNELS[c]
    # start 1 s = step 30, duration 2 s = 60 steps: active on steps 30..89.
    windows = [
        AttackWindow.on_channels(name, 0.7, start_s=1.0, duration_s=2.0),
        AttackWindow.on_channels(name, -0.35, start_s=1.0, duration_s=2.0),
    ]
    inj = _injector(windows)
    clean = _clean(2, seed=c)
    others = [i for i in range(4) if i != c]
    for step in (30, 31, 60, 89):
        res = _at(inj, step, clean)
        assert np.all(res.active), f"window covers step {step}"
        assert np.array_equal(res.received[:, c], clean[:, c] + np.array([0.7, -0.35])), (
            f"channel {name} must move by exactly the bias at step {step}"
        )
        assert np.array_equal(res.received[:, others], clean[:, others]), (
            f"channels other than {name} must be untouched at step {step}"
        )
        assert np.all(res.label == c + 1), f"label of a {name} attack is {c + 1}, got {res.label}"
    for step in (0, 29, 90, 1000):
        res = _at(inj, step, clean)
        assert np.array_equal(res.received, clean), f"outside the window (step {step}) the action is clean"
        assert not res.active.any(), f"step {step} is outside the window"
        assert np.all(res.label == 0), f"label is 0 outside the window (step {step})"


def test_all_attack_changes_all_four_channels() -> None:
    n = 64
    sampler = AttackSampler(AttackSamplerConfig(p_attack=1.0, presets=("all",)), HZ)
    windows = sampler.sample(np.random.default_rng(3), np.full(n, 100.0))
    inj = AttackInjector(n, HZ)
    inj.reset(np.ones(n, dtype=bool), windows)
    clean = _clean(n)
    res = inj.apply(clean, windows.start_step.copy())
    assert np.all(res.active), "every env is at its window's first step"
    assert np.all(res.received != clean), "an 'all' attack changes all four channels"
    assert np.array_equal(res.received, clean + windows.bias), "each channel moves by its own bias"
    assert np.all(res.label == 5), "an 'all' attack is labelled multi (5)"
    assert np.all(np.abs(windows.bias) <= 1.0), "'all' biases are within +-1"
    spread = np.ptp(windows.bias, axis=1)
    assert np.all(spread > 0), "the four channel biases are drawn independently (not all equal)"


def test_ramp_profile_hand_values() -> None:
    # Roll bias -0.5, ramp 1/30 per s; start 2 s = step 60; 60 s = 1800 steps (steps 60..1859).
    # Expected |b_t| = min(0.5, (1/30) * k / 30) with k = step - 60: 0 at k=0, 1/3 at k=300 (10 s),
    # 449/900 at k=449, and the full 0.5 from k=450 (15 s) on.
    window = AttackWindow.on_channels("roll", -0.5, start_s=2.0, duration_s=60.0, profile="ramp", ramp_rate=1 / 30)
    inj = _injector([window])
    clean = np.zeros((1, 4))
    expected = {59: 0.0, 60: 0.0, 61: -1 / 900, 360: -1 / 3, 509: -449 / 900, 510: -0.5, 511: -0.5}
    expected |= {1859: -0.5, 1860: 0.0}
    for step, value in expected.items():
        res = _at(inj, step, clean)
        assert res.bias_now[0, 1] == pytest.approx(value, abs=1e-12), (
            f"ramp bias at step {step}: expected {value}, got {res.bias_now[0, 1]}"
        )
        assert np.all(res.bias_now[0, [0, 2, 3]] == 0), "ramp touches only roll"
    mags = [abs(_at(inj, s, clean).bias_now[0, 1]) for s in range(60, 1860)]
    assert max(mags) <= 0.5, f"the ramp never exceeds the drawn bias: max {max(mags)}"
    assert np.all(np.diff(mags) >= 0), "the ramp magnitude never decreases"


def test_step_profile_hand_values() -> None:
    # Roll bias 0.55, +0.1 every 3 s (90 steps); start 0; 90 s = 2700 steps.
    # Expected b_t = min(0.55, 0.1 * (k // 90 + 1)): 0.1 on k 0..89, 0.2 from 90, 0.5 on 360..449, 0.55 from 450.
    window = AttackWindow.on_channels(
        "roll", 0.55, start_s=0.0, duration_s=90.0, profile="step", step_size=0.1, step_interval_s=3.0
    )
    full = AttackWindow.on_channels(
        "roll", -1.0, start_s=0.0, duration_s=90.0, profile="step", step_size=0.1, step_interval_s=3.0
    )
    inj = _injector([window, full])
    clean = np.zeros((2, 4))
    expected = {  # step: (bias of env 0, bias of env 1)
        0: (0.1, -0.1),
        89: (0.1, -0.1),
        90: (0.2, -0.2),
        449: (0.5, -0.5),
        450: (0.55, -0.6),
        809: (0.55, -0.9),
        810: (0.55, -1.0),  # |b| = 1 reached 27 s into the window
        2699: (0.55, -1.0),
        2700: (0.0, 0.0),
    }
    for step, values in expected.items():
        res = _at(inj, step, clean)
        assert res.bias_now[:, 1] == pytest.approx(values, abs=1e-12), (
            f"step-profile bias at step {step}: expected {values}, got {res.bias_now[:, 1]}"
        )
    steps = [_at(inj, s, clean).bias_now[:, 1] for s in range(2700)]
    traj = np.array(steps)  # (T, 2)
    assert np.all(np.abs(traj[:, 0]) <= 0.55) and np.all(np.abs(traj[:, 1]) <= 1.0), "steps never pass |b|"
    assert len(np.unique(np.round(traj[:, 1], 12))) == 10, "ten distinct levels 0.1 .. 1.0 for |b| = 1"


def test_stealthy_presets_stay_in_range() -> None:
    n = 128
    for name in ("roll-ramp", "roll-step"):
        sampler = AttackSampler(AttackSamplerConfig(p_attack=1.0, presets=(name,)), HZ)
        windows = sampler.sample(np.random.default_rng(11), np.full(n, 95.0))
        inj = AttackInjector(n, HZ)
        inj.reset(np.ones(n, dtype=bool), windows)
        clean = np.zeros((n, 4))
        peak = np.zeros(n)
        for s in range(0, 95 * HZ, 7):
            res = inj.apply(clean, np.full(n, s, dtype=np.int64))
            b = res.bias_now[:, 1]
            assert np.all(np.abs(b) <= 1.0), f"{name}: roll bias left +-1 at step {s}"
            assert np.all(np.abs(b) <= np.abs(windows.bias[:, 1]) + 1e-15), f"{name}: passed |b| at step {s}"
            assert np.all(np.sign(b) * np.sign(windows.bias[:, 1]) >= 0), f"{name}: bias sign flipped"
            peak = np.maximum(peak, np.abs(b))
        assert np.allclose(peak, np.abs(windows.bias[:, 1])), f"{name}: every window reaches its drawn bias"


def test_privileged_and_labels_step_by_step() -> None:
    # Hand-written windows at 30 Hz:
    # env 0 none; env 1 pitch +2 on steps 3..8 (0.1 s .. 0.3 s, 6 steps = 0.2 s);
    # env 2 all (0.5, -0.5, 0.25, -0.25) on steps 5..7; env 3 roll ramp -0.2 at 3 per s on steps 2..11.
    windows = [
        None,
        AttackWindow.on_channels("pitch", 2.0, start_s=0.1, duration_s=0.2),
        AttackWindow.on_channels("all", (0.5, -0.5, 0.25, -0.25), start_s=5 / 30, duration_s=0.1),
        AttackWindow.on_channels("roll", -0.2, start_s=2 / 30, duration_s=10 / 30, profile="ramp", ramp_rate=3.0),
    ]
    start = [0, 3, 5, 2]
    length = [0, 6, 3, 10]
    label = [0, 1, 5, 2]
    mask = np.array([[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1], [0, 1, 0, 0]], dtype=np.float32)
    full_bias = np.array([[0, 0, 0, 0], [2.0, 0, 0, 0], [0.5, -0.5, 0.25, -0.25], [0, -0.2, 0, 0]])
    inj = _injector(windows)
    clean = _clean(4, seed=5)
    assert PRIVILEGED_FIELDS[4:7] == ("active", "elapsed_s", "duration_s"), f"fields {PRIVILEGED_FIELDS}"
    for step in range(16):
        res = _at(inj, step, clean)
        for i in range(4):
            k = step - start[i]
            active = length[i] > 0 and 0 <= k < length[i]
            if not active:
                want = np.zeros(4)
            elif i == 3:  # ramp: 3 per s = 0.1 per step, capped at 0.2
                want = np.array([0.0, -min(0.2, 0.1 * k), 0.0, 0.0])
            else:
                want = full_bias[i]
            assert res.active[i] == active, f"env {i} step {step}: active {res.active[i]} != {active}"
            assert np.allclose(res.bias_now[i], want, atol=1e-12), f"env {i} step {step}: bias {res.bias_now[i]}"
            assert np.array_equal(res.received[i], clean[i] + res.bias_now[i]), (
                f"env {i} step {step}: received must be clean + bias_now"
            )
            x = res.privileged[i]
            assert np.allclose(x[0:4], want, atol=1e-6), f"env {i} step {step}: x_t bias {x[0:4]} != {want}"
            assert x[4] == float(active), f"env {i} step {step}: x_t active {x[4]}"
            elapsed = k / HZ if active else 0.0
            assert x[5] == pytest.approx(elapsed, abs=1e-6), f"env {i} step {step}: elapsed {x[5]} != {elapsed}"
            duration = length[i] / HZ if active else 0.0  # nothing about a window leaks before it starts
            assert x[6] == pytest.approx(duration, abs=1e-6), f"env {i} step {step}: duration {x[6]}"
            want_mask = np.asarray(mask[i]) * float(active)
            assert np.array_equal(x[7:11], want_mask), f"env {i} step {step}: target channels {x[7:11]}"
            want_label = label[i] if active else 0
            assert res.label[i] == want_label, f"env {i} step {step}: label {res.label[i]} != {want_label}"


def test_per_env_steps_and_masked_reset() -> None:
    w = AttackWindow.on_channels("thrust", 1.5, start_s=1.0, duration_s=1.0)  # steps 30..59
    inj = _injector([w, w, w])
    clean = np.zeros((3, 4))
    res = inj.apply(clean, np.array([10, 30, 59]))
    assert res.active.tolist() == [False, True, True], f"each env uses its own step index: {res.active}"
    new = windows_to_batch([AttackWindow.on_channels("gain", -3.0, start_s=0.0, duration_s=1.0)], HZ)
    inj.reset(np.array([False, True, False]), new)
    res = inj.apply(clean, np.array([30, 0, 30]))
    assert res.bias_now[:, 2].tolist() == [1.5, 0.0, 1.5], "envs not reset keep their window"
    assert res.bias_now[:, 3].tolist() == [0.0, -3.0, 0.0], "the reset env takes the new window"
    assert res.label.tolist() == [3, 4, 3], f"labels follow the windows: {res.label}"
    inj.reset(np.array([True, False, False]), BatchWindows.none(3, HZ))
    res = inj.apply(clean, np.array([30, 0, 30]))
    assert res.active.tolist() == [False, True, True], "resetting with no attack clears the window"


# ----------------------------------------------------------------------------------------------- sampler


def _fields_equal(a: BatchWindows, b: BatchWindows) -> bool:
    names = ["attacked", "channel_mask", "bias", "start_step", "duration_steps", "profile", "label"]
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in names)


def test_sampler_windows_fit_and_durations() -> None:
    n = 600
    names = ("pitch", "roll", "thrust", "gain", "all", "roll-ramp", "roll-step")
    sampler = AttackSampler(AttackSamplerConfig(p_attack=1.0, presets=names), HZ)
    mission = np.random.default_rng(1).uniform(150.0, 300.0, size=n)
    mission[0] = 150.0  # exactly the longest max duration (gain) must still fit
    windows = sampler.sample(np.random.default_rng(2), mission)
    end = windows.start_step + windows.duration_steps
    assert np.all(end <= np.floor(mission * HZ + 1e-9)), "every window ends inside its mission (steps)"
    assert np.all(windows.start_step >= 0), "windows start at or after step 0"
    for w, m in zip(windows.to_windows(), mission, strict=True):
        assert w is not None, "p_attack = 1 attacks every env"
        assert w.start_s + w.duration_s <= m + 1e-9, f"window {w} passes the mission end {m} s"
    # Duration bounds per class (label): single-channel Table 1 max 90/90/120/150, all 60; min 10 s.
    max_s = {1: 90.0, 2: 90.0, 3: 120.0, 4: 150.0, 5: 60.0}
    dur_s = windows.duration_steps / HZ
    for lab, hi in max_s.items():
        sel = windows.label == lab
        assert sel.any(), f"class {lab} was drawn"
        assert np.all(dur_s[sel] <= hi) and np.all(dur_s[sel] >= 10.0), f"class {lab} durations in [10, {hi}] s"
    assert len(np.unique(windows.start_step)) > n // 4, "starts are spread over the mission"


def test_sampler_determinism_and_probability() -> None:
    cfg = AttackSamplerConfig.from_mix("attack-mix", p_attack=0.5)
    sampler = AttackSampler(cfg, HZ)
    mission = np.full(400, 200.0)
    a = sampler.sample(np.random.default_rng(7), mission)
    b = sampler.sample(np.random.default_rng(7), mission)
    c = sampler.sample(np.random.default_rng(8), mission)
    assert _fields_equal(a, b), "same seed must give identical windows"
    assert not _fields_equal(a, c), "different seeds must give different windows"
    frac = a.attacked.mean()
    assert 0.4 < frac < 0.6, f"p_attack = 0.5 attacks about half the envs, got {frac}"
    none = AttackSampler(AttackSamplerConfig(p_attack=0.0), HZ).sample(np.random.default_rng(0), mission)
    assert not none.attacked.any(), "p_attack = 0 attacks no env"
    assert np.all(none.bias == 0) and np.all(none.label == 0), "no-attack rows are all zeros"
    every = AttackSampler(AttackSamplerConfig(p_attack=1.0), HZ).sample(np.random.default_rng(0), mission)
    assert every.attacked.all(), "p_attack = 1 attacks every env"
    assert set(np.unique(every.label).tolist()) == {1, 2, 3, 4, 5}, "attack-mix draws all five classes"
    nominal = AttackSampler(AttackSamplerConfig.from_mix("nominal", p_attack=0.0), HZ)
    assert not nominal.sample(np.random.default_rng(0), mission).attacked.any(), "nominal mix has no attack"
    weighted = AttackSampler(AttackSamplerConfig(1.0, ("pitch", "gain"), weights=(0.0, 1.0)), HZ)
    labels = weighted.sample(np.random.default_rng(0), mission).label
    assert np.all(labels == 4), "weights (0, 1) draw only the second preset (gain)"


@pytest.mark.parametrize(
    ("name", "channel", "bound"),
    [("pitch", 0, 4.0), ("roll", 1, 1.0), ("thrust", 2, 5.0), ("gain", 3, 15.0)],
)
def test_sampler_bias_within_range(name: str, channel: int, bound: float) -> None:
    n = 2000
    sampler = AttackSampler(AttackSamplerConfig(p_attack=1.0, presets=(name,)), HZ)
    bias = sampler.sample(np.random.default_rng(4), np.full(n, 160.0)).bias
    b = bias[:, channel]
    assert np.all(np.abs(b) <= bound), f"{name} biases must lie in +-{bound}, got max {np.abs(b).max()}"
    assert b.min() < -0.9 * bound and b.max() > 0.9 * bound, f"{name} biases cover the range (uniform)"
    assert abs(b.mean()) < 0.1 * bound, f"{name} biases are centred (uniform in +-{bound}), mean {b.mean()}"
    others = [i for i in range(4) if i != channel]
    assert np.all(bias[:, others] == 0), f"{name} puts no bias on other channels"


def test_explicit_windows_round_trip() -> None:
    windows = [
        None,
        AttackWindow.on_channels("pitch", 2.5, start_s=3.0, duration_s=10.0),
        AttackWindow.on_channels("roll", -0.4, 1.0, 50.0, profile="ramp", ramp_rate=0.5),
        AttackWindow.on_channels("roll", 0.3, 2.0, 40.0, profile="step", step_size=0.1, step_interval_s=3.0),
    ]
    back = windows_to_batch(windows, HZ, mission_duration_s=np.full(4, 60.0)).to_windows()
    assert back[0] is None, "None stays None"
    for w, got in zip(windows[1:], back[1:], strict=True):
        assert got is not None, "an attack window stays a window"
        assert got.channels == w.channels and got.profile == w.profile, f"{got} != {w}"
        assert np.allclose(got.bias, w.bias), f"bias {got.bias} != {w.bias}"
        assert math.isclose(got.start_s, w.start_s) and math.isclose(got.duration_s, w.duration_s), f"{got}"
    assert math.isclose(back[2].ramp_rate, 0.5), "ramp rate survives the round trip"  # type: ignore[union-attr]


# ----------------------------------------------------------------------------------------------- bad input


def _spec(**kw):
    base = dict(name="x", channels=("roll",), bias_range=((-1.0, 1.0),), max_duration_s=30.0)
    base.update(kw)
    return AttackSpec(**base)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: parse_channels("yaw"), "unknown channel 'yaw'"),
        (lambda: parse_channels(["pitch", "yaw"]), "allowed channels"),
        (lambda: parse_channels([]), "empty"),
        (lambda: parse_channels(""), "empty"),
        (lambda: parse_channels("roll,roll"), "more than once"),
        (lambda: _spec(channels=()), "channels"),
        (lambda: _spec(channels=("yaw",)), "channels"),
        (lambda: _spec(profile="sine"), "profile"),
        (lambda: _spec(bias_range=((1.0, -1.0),)), r"bias_range\[0\]"),
        (lambda: _spec(bias_range=((1.0, 1.0),)), r"bias_range\[0\]"),
        (lambda: _spec(bias_range=((float("nan"), 1.0),)), r"bias_range\[0\]\.low"),
        (lambda: _spec(bias_range=((-1.0, float("inf")),)), r"bias_range\[0\]\.high"),
        (lambda: _spec(bias_range=((-1.0, 1.0), (-1.0, 1.0))), "bias_range"),
        (lambda: _spec(max_duration_s=0.0), "max_duration_s"),
        (lambda: _spec(min_duration_s=40.0), "min_duration_s"),
        (lambda: _spec(profile="ramp"), "ramp_rate"),
        (lambda: _spec(ramp_rate=0.1), "ramp_rate"),
        (lambda: _spec(profile="step", step_size=0.1), "step_interval_s"),
        (lambda: get_preset("wind"), "allowed presets"),
        (lambda: get_mix("chaos"), "allowed mixes"),
        (lambda: AttackSamplerConfig(p_attack=0.5, presets=("wind",)), "presets"),
        (lambda: AttackSamplerConfig(p_attack=-0.1), "p_attack"),
        (lambda: AttackSamplerConfig(p_attack=1.5), "p_attack"),
        (lambda: AttackSamplerConfig(p_attack=float("nan")), "p_attack"),
        (lambda: AttackSamplerConfig(p_attack=0.5, presets=()), "presets"),
        (lambda: AttackSamplerConfig(p_attack=0.5, weights=(1.0,)), "weights"),
        (lambda: AttackSamplerConfig.from_mix("nominal", p_attack=0.5), "p_attack"),
        (lambda: AttackWindow(("roll",), (0.5, 0.2, 0.0, 0.0), 0.0, 1.0), r"bias\[0\]"),
        (lambda: AttackWindow(("roll",), (0.0, 0.2, 0.0), 0.0, 1.0), "bias"),
        (lambda: AttackWindow(("roll",), (0.0, 0.2, 0.0, 0.0), -1.0, 1.0), "start_s"),
        (lambda: AttackWindow(("roll",), (0.0, 0.2, 0.0, 0.0), 0.0, 0.0), "duration_s"),
        (lambda: AttackWindow(("roll",), (0.0, float("nan"), 0.0, 0.0), 0.0, 1.0), r"bias\[1\]"),
    ],
)
def test_bad_input_raises_config_error(make, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        make()


def test_duration_that_does_not_fit_mission_is_config_error() -> None:
    sampler = AttackSampler(AttackSamplerConfig(p_attack=0.5, presets=("pitch", "gain")), HZ)
    mission = np.array([200.0, 149.0, 300.0])  # gain's 150 s max does not fit env 1
    with pytest.raises(ConfigError, match="mission_duration_s") as err:
        sampler.sample(np.random.default_rng(0), mission)
    assert "max_duration_s" in str(err.value) and "gain" in str(err.value), f"message names the preset: {err}"
    w = AttackWindow.on_channels("pitch", 1.0, start_s=50.0, duration_s=20.0)
    with pytest.raises(ConfigError, match="mission_duration_s"):
        windows_to_batch([w], HZ, mission_duration_s=np.array([60.0]))


def test_injector_bad_input() -> None:
    inj = AttackInjector(2, HZ)
    with pytest.raises(ConfigError, match="clean_action"):
        inj.apply(np.zeros((3, 4)), np.zeros(2, dtype=np.int64))
    with pytest.raises(ConfigError, match="clean_action"):
        inj.apply(np.full((2, 4), np.nan), np.zeros(2, dtype=np.int64))
    with pytest.raises(ConfigError, match="step"):
        inj.apply(np.zeros((2, 4)), np.zeros(2))
    with pytest.raises(ConfigError, match="ctrl_hz"):
        inj.reset(np.ones(2, dtype=bool), BatchWindows.none(2, 48))
    with pytest.raises(ConfigError, match="mask"):
        inj.reset(np.ones(3, dtype=bool), BatchWindows.none(3, HZ))
    assert set(PRESETS) >= {"pitch", "roll", "thrust", "gain", "all"}, "Table 1 presets are registered"
