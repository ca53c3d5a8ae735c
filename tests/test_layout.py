"""The named layouts: every writer of the observation, x_t and the student's history agrees with every reader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asgard.attacks import PRIVILEGED_FIELDS, AttackInjector, AttackWindow, windows_to_batch
from asgard.attacks.presets import PRESETS
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.layout import CURRENT, HISTORY_ENTRY, OBS, PRIVILEGED, STATE
from asgard.methods.teacher import SyntheticAttacks
from asgard.nets.monitor import ANGLE_DIMS
from asgard.nets.student import CURRENT_DIM, STEP_DIM, StudentEncoderConfig, StudentMemory
from asgard.tasks import MissionConfig, TaskConfig
from asgard.tasks.waypoint import OBS_FIELDS


def test_the_observation_the_task_writes_is_what_the_layout_reads():
    # x, y shown (TaskConfig.observe_xy=True), so o_t is the whole kinematic state; the default hides them (test_env)
    env = WaypointEnv(EnvConfig(num_envs=2, mission=MissionConfig(fixed=("straight-then-right", "square")),
                                task=TaskConfig(observe_xy=True)))
    obs, _ = env.reset(seed=0)
    action = np.array([[0.3, -0.2, 0.1, 0.9], [-1.0, 0.5, 0.0, 0.2]])
    obs, *_ = env.step(action)
    state = env.state
    assert np.array_equal(OBS.get(obs, "state"), state.kinematics().astype(np.float32)), "o_t"
    assert np.array_equal(STATE.get(OBS.get(obs, "state"), "pos"), state.pos.astype(np.float32)), "position"
    target = env.task.target()
    assert np.array_equal(OBS.get(obs, "target_rel"), (target - state.pos).astype(np.float32)), "g_t - p_t"
    assert np.array_equal(OBS.get(obs, "prev_action"), action.astype(np.float32)), "the previous clean action"
    assert np.array_equal(OBS.get(obs, "final")[:, 0], np.zeros(2, np.float32)), "the first target is not the last"
    assert OBS.names == OBS_FIELDS and obs.shape == (2, OBS.dim), "one list of names"
    assert CURRENT.names == OBS.names[STATE.dim:] and CURRENT.dim == CURRENT_DIM, "the student's current input"
    assert STATE["rpy"] == ANGLE_DIMS, "the monitor's angle dims are the state's roll, pitch, yaw"


def test_the_privileged_info_the_injector_writes_is_what_the_layout_reads():
    inj = AttackInjector(2, 30)
    win = AttackWindow(channels=("roll", "gain"), bias=(0.0, 0.4, 0.0, -6.0), start_s=1.0, duration_s=2.0)
    inj.reset(np.ones(2, dtype=bool), windows_to_batch([win, None], 30))
    step = np.array([45, 45])  # 0.5 s into the first env's window
    res = inj.apply(np.zeros((2, 4)), step)
    x = res.privileged
    assert PRIVILEGED.names == PRIVILEGED_FIELDS and x.shape == (2, PRIVILEGED.dim), "one list of names"
    assert np.allclose(PRIVILEGED.get(x, "bias"), res.bias_now), "bias columns are the bias applied now"
    assert PRIVILEGED.get(x, "active")[:, 0].tolist() == [1.0, 0.0], "active flag"
    assert PRIVILEGED.get(x, "elapsed_s")[0, 0] == pytest.approx(0.5), "elapsed seconds"
    assert PRIVILEGED.get(x, "duration_s")[0, 0] == pytest.approx(2.0), "window length"
    assert PRIVILEGED.get(x, "target_channels")[0].tolist() == [0.0, 1.0, 0.0, 1.0], "target channels"


def test_the_synthetic_attacks_write_x_t_in_the_injectors_layout():
    syn = SyntheticAttacks(tuple(PRESETS[p] for p in ("pitch", "roll", "all")), seed=0)
    priv, bias = syn.sample(256)
    assert priv.shape == (256, PRIVILEGED.dim)
    assert torch.equal(PRIVILEGED.get(priv, "bias"), bias), "the bias columns hold the bias added to the action"
    assert bool((PRIVILEGED.get(priv, "active") == 1).all()), "every synthetic row is an active window"
    elapsed, dur = PRIVILEGED.get(priv, "elapsed_s")[:, 0], PRIVILEGED.get(priv, "duration_s")[:, 0]
    assert bool((elapsed <= dur).all() and (dur > 0).all()), "elapsed within the window's length"
    channels = PRIVILEGED.get(priv, "target_channels")
    assert bool(((bias != 0) <= (channels == 1)).all()), "a biased channel is a target channel"


def test_the_history_entry_the_memory_writes_is_what_the_layout_reads():
    mem = StudentMemory(2, StudentEncoderConfig())
    mem.record_received(np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]))
    state = torch.randn(2, STATE.dim)
    entry = mem.entry(state)
    assert HISTORY_ENTRY.dim == STEP_DIM and torch.equal(HISTORY_ENTRY.get(entry, "state"), state), "o_k"
    assert HISTORY_ENTRY.get(entry, "prev_received")[1].tolist() == [5.0, 6.0, 7.0, 8.0], "a'_{k-1}"


def test_a_layout_names_its_fields_in_errors():
    with pytest.raises(ConfigError, match=r"no field 'speed'.*target_rel"):
        OBS["speed"]
    with pytest.raises(ConfigError, match=r"missing fields \['final'\]"):
        CURRENT.pack(target_rel=np.zeros((1, 3)), prev_action=np.zeros((1, 4)))
    with pytest.raises(ConfigError, match="19 columns; expected 20"):
        OBS.get(np.zeros((2, 19)), "state")
    one = CURRENT.pack(target_rel=np.zeros((1, 3)), prev_action=np.ones((1, 4)), final=np.array([1.0]))
    assert one.shape == (1, 8) and one[0, -1] == 1.0, "a size-1 field of a batch of one"
