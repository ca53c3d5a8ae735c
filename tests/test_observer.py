"""The model-based disturbance observer (asgard.defences.observer): it finds a constant bias on every channel from
the velocity response, leaves clean flight alone, and sees nothing where the threat model hides the command the
policy sent (echo, blind-monitor)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asgard.attacks import AttackWindow
from asgard.controllers import ScriptedController
from asgard.defences import DefenceContext
from asgard.defences.observer import DisturbanceObserver, ObserverConfig
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.layout import CHANNELS, OBS
from asgard.tasks.missions import Mission
from asgard.threat import ThreatModel, blind_context

torch.set_num_threads(1)
ONSET_S = 2.0
"""The attack starts this long into the flight, s."""
SETTLE_S = 12.0
"""The stated convergence time: the estimate is checked this long after the onset, s (six time constants of the
default observer, 2 s; the plant lags are 0.05-0.14 s)."""
ALONG_Y = Mission("along-y", (0.0, 0.0, 3.0), ((0.0, 40.0, 3.0),))
ALONG_X = Mission("along-x", (0.0, 0.0, 3.0), ((40.0, 0.0, 3.0),))
# Table 1 magnitudes (pitch 4, roll 1, thrust 5) on a leg across the biased direction channel (a bias along the
# flight direction only rescales (a0, a1, a2) and is invisible in the velocity); the gain with a bias that keeps
# its sign (v* depends on |a3|)
CASES = [("pitch", 4.0, ALONG_Y), ("pitch", -4.0, ALONG_Y), ("roll", 1.0, ALONG_X), ("roll", -1.0, ALONG_X),
         ("thrust", 5.0, ALONG_Y), ("thrust", -5.0, ALONG_Y), ("gain", 5.0, ALONG_Y), ("gain", -0.5, ALONG_Y)]


def _fly(channel: str, bias: float, mission: Mission, seconds: float, reference: str = "stored",
         threat: ThreatModel | None = None) -> tuple[DisturbanceObserver, list[dict]]:
    """The scripted controller on ``mission`` in the batched sim, a constant ``bias`` on ``channel`` from
    ``ONSET_S``, the observer as its defence; returns the observer and per-step records."""
    b = [0.0] * 4
    b[CHANNELS.index(channel)] = bias
    window = AttackWindow(channels=(channel,), bias=tuple(b), start_s=ONSET_S, duration_s=60.0)
    env = WaypointEnv(EnvConfig(num_envs=1, missions=(mission,), attack_window=window,
                                threat=threat or ThreatModel()))
    obs, _ = env.reset(seed=0)
    ctrl = ScriptedController()
    ctrl.defence = dob = DisturbanceObserver(ObserverConfig(reference=reference), env.config.sim)
    ctrl.reset(np.ones(1, dtype=bool))
    steps = []
    for _ in range(round(seconds * env.config.sim.ctrl_hz)):
        out = ctrl.act(obs)
        obs, _, term, trunc, info = env.step(out.clean, ctrl.defence, out.context)
        steps.append({"estimate": dob.estimate[0].copy(), "clean": info["clean_action"][0].copy(),
                      "executed": info["executed_action"][0].copy(), "active": bool(info["attack_active"][0])})
        assert not (term[0] or trunc[0]), f"the flight ended at {len(steps)} steps"
    return dob, steps


@pytest.mark.parametrize(("channel", "bias", "mission"), CASES, ids=[f"{c}{b:+g}" for c, b, _ in CASES])
def test_a_constant_bias_on_each_channel_is_found_within_ten_percent_twelve_seconds_after_its_onset(
        channel, bias, mission):
    """Within 10 % of the bias (+ 0.05, the estimate's noise in steady flight), the other channels within 0.25."""
    dob, steps = _fly(channel, bias, mission, ONSET_S + SETTLE_S)
    est = steps[-1]["estimate"]
    c = CHANNELS.index(channel)
    assert abs(est[c] - bias) <= 0.1 * abs(bias) + 0.05, f"{channel} {bias:+g}: estimate {est[c]:.3f}"
    others = np.delete(est, c)
    assert np.abs(others).max() <= 0.25, f"{channel} {bias:+g}: the other channels' estimates {others}"
    last = steps[-1]
    v_exec = dob.target_velocity(last["executed"][None])[0]
    v_clean = dob.target_velocity(last["clean"][None])[0]
    assert np.linalg.norm(v_exec - v_clean) <= 0.02, "the executed command asks for the clean velocity (m/s)"
    before = [s["estimate"] for s in steps if not s["active"]]
    assert np.abs(before).max() <= 0.15, "before the onset it estimates nothing but the take-off transient"


def test_a_gain_bias_that_flips_the_gains_sign_is_undone_in_speed_not_in_sign():
    """v* depends on |a3|: a -5 bias on a gain of 1 is met by an executed gain near -1, the clean speed within 10 %
    (stated in the module docstring; the estimate sits at the gain's clip, a speed the velocity misfit keeps a few
    per cent short of it)."""
    dob, steps = _fly("gain", -5.0, ALONG_Y, ONSET_S + SETTLE_S)
    last = steps[-1]
    assert abs(last["executed"][3] + 1.0) <= 0.1 and abs(last["clean"][3] - 1.0) <= 1e-9
    assert np.linalg.norm(dob.target_velocity(last["executed"][None]) - dob.target_velocity(last["clean"][None])) \
        <= 0.025, "within 10 % of the clean speed (0.25 m/s)"


def test_the_estimate_does_not_wind_up_where_the_drone_cannot_follow():
    """A drone that never moves while commanded at full speed: the velocity mismatch reads as a bias lowering the
    gain forever. Without anti-windup the executed gain grew without bound (the crashes of the paper-scale student's
    clean flights, module docstring); with it the executed gain stays at the policy's bound and the estimate at
    received - executed."""
    dob = DisturbanceObserver(ObserverConfig(reference="received"))
    dob.reset(np.ones(1, dtype=bool))
    context = DefenceContext(obs=np.zeros((1, OBS.dim), np.float32))  # velocity 0 at every step
    received = np.array([[0.0, 1.0, 0.0, 1.0]])
    for _ in range(30 * 20):
        executed = dob.correct(received, context)
        assert -1.0 <= executed[0, 3] <= 1.0, f"executed gain {executed[0, 3]:.3f} left the policy's bound"
    assert dob.estimate[0, 3] == received[0, 3] - executed[0, 3], "the gain's estimate is set back at the clip"
    assert executed[0, 3] == 1.0, "the mismatch keeps asking for more speed; the clip holds it at the bound"


def test_clean_flight_passes_nearly_unchanged():
    env_cfg = EnvConfig(num_envs=8)  # random missions, no attack
    env = WaypointEnv(env_cfg)
    obs, _ = env.reset(seed=3)
    ctrl = ScriptedController()
    ctrl.defence = DisturbanceObserver(sim=env_cfg.sim)
    ctrl.reset(np.ones(8, dtype=bool))
    diffs = []
    for _ in range(30 * 20):
        out = ctrl.act(obs)
        obs, _, _, _, info = env.step(out.clean, ctrl.defence, out.context)
        diffs.append(np.abs(info["executed_action"] - info["received_action"]))
    diffs = np.array(diffs)
    # measured 0.019 and 0.12 (the velocity model's misfit in turns and stops, where the attitude lags)
    assert diffs.mean() <= 0.03, f"mean |executed - received| on clean flight {diffs.mean():.4f}"
    assert diffs.max() <= 0.25, f"largest {diffs.max():.3f}"


def test_under_echo_the_stored_command_is_the_received_one_and_the_observer_sees_no_attack():
    _, steps = _fly("pitch", 4.0, ALONG_Y, ONSET_S + SETTLE_S, threat=ThreatModel(echo=True))
    assert abs(steps[-1]["estimate"][0]) <= 0.1 * 4.0, "echo blinds the stored reference"


def test_on_the_received_command_it_cannot_see_an_attack_written_before_it():
    """All a blind monitor reads: the drone does what the received command says, so the response shows no bias;
    a gain beyond the policy's bound is cut by the clip, not seen in the response."""
    for channel, bias, mission in (("pitch", 4.0, ALONG_Y), ("roll", 1.0, ALONG_X), ("gain", -1.5, ALONG_Y)):
        _, steps = _fly(channel, bias, mission, ONSET_S + SETTLE_S, reference="received",
                        threat=ThreatModel("blind-monitor"))
        c = CHANNELS.index(channel)
        mean = np.mean([abs(s["estimate"][c]) for s in steps if s["active"]])
        assert mean <= 0.1 * abs(bias), f"{channel}: mean estimate {mean:.3f} under a {bias} bias"
    _, steps = _fly("gain", 5.0, ALONG_Y, ONSET_S + SETTLE_S, reference="received", threat=ThreatModel("blind-monitor"))
    active = [s for s in steps if s["active"]]
    assert all(s["executed"][3] == 1.0 for s in active), "a received gain of 6 is executed at the bound 1"
    assert all(s["clean"][3] == 1.0 for s in active), "(the scripted controller flies at its top speed here)"


def test_the_stored_reference_is_refused_where_blind_monitor_hides_it():
    dob = DisturbanceObserver()
    dob.reset(np.ones(2, dtype=bool))
    context = blind_context(DefenceContext(obs=np.zeros((2, OBS.dim), np.float32)))
    dob.correct(np.zeros((2, 4)), context)  # the first step has no previous command to compare yet
    with pytest.raises(ConfigError, match="reference='received'"):
        dob.correct(np.zeros((2, 4)), context)
    with pytest.raises(ConfigError, match="allowed"):
        ObserverConfig(reference="latent")
    with pytest.raises(ConfigError, match="time_constant_s"):
        ObserverConfig(time_constant_s=0.0)
