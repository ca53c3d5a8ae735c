"""Threat models (asgard.threat): what the observation's previous command and the student's history hold under
echo, what a blind monitor may read, the blind monitor distilled end to end, and the defaults that keep today's
behaviour."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from asgard.attacks import AttackWindow
from asgard.controllers import ScriptedController
from asgard.defences import DefenceContext
from asgard.defences.blind import PAIR_DIM, BlindMonitor, BlindMonitorConfig, BlindMonitorDefence
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.layout import OBS
from asgard.tasks import MissionConfig
from asgard.threat import ThreatModel, blind_context
from asgard.utils.config import to_plain, with_changes

torch.set_num_threads(1)
PITCH = AttackWindow(channels=("pitch",), bias=(2.0, 0.0, 0.0, 0.0), start_s=0.2, duration_s=30.0)
FIXED = MissionConfig(fixed=("straight-then-right",))
MODELS = [ThreatModel(name, echo) for name in ("paper", "blind-monitor") for echo in (False, True)]


def _fly(threat: ThreatModel, controller, steps: int = 40, n: int = 3, on_step=None):
    """Fly ``controller`` under the pitch attack; per step (obs before, info) pairs."""
    env = WaypointEnv(EnvConfig(num_envs=n, mission=FIXED, attack_window=PITCH, threat=threat))
    obs, info = env.reset(seed=0)
    controller.reset(np.ones(n, dtype=bool))
    out_steps = []
    for _ in range(steps):
        out = controller.act(obs, info["privileged"])
        new_obs, _, _, _, info = env.step(out.clean, controller.defence, out.context)
        out_steps.append((new_obs, info))
        if on_step is not None:
            on_step(controller, info)
        obs = new_obs
    return out_steps


# ----------------------------------------------------------------------------- the config
def test_the_default_is_the_paper_without_echo_and_labels_round_trip():
    assert EnvConfig().threat == ThreatModel("paper", False), "the default is today's setting"
    for model in MODELS:
        assert ThreatModel.from_label(model.label) == model, model.label
    with pytest.raises(ConfigError, match="allowed"):
        ThreatModel("air-gap")
    with pytest.raises(ConfigError, match="allowed"):
        ThreatModel.from_label("paper+replay")
    cfg = with_changes(EnvConfig(), {"threat.name": "blind-monitor", "threat.echo": True})
    assert cfg.threat == ThreatModel("blind-monitor", True), "selectable like any field (--set threat.echo=true)"
    assert to_plain(cfg)["threat"] == {"name": "blind-monitor", "echo": True}, "written into the config record"


def test_a_students_threat_model_is_set_with_set_and_enters_its_run_key_only_away_from_the_default():
    from asgard.experiments.jobs import TrainJob, config_hash, key_of
    from asgard.methods.student import StudentConfig

    cfg = with_changes(StudentConfig(teacher="t"), {"threat.name": "blind-monitor"})
    assert cfg.threat.blind
    job = TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=TrainJob("asgard-teacher", "attack-mix", 0, 1000))
    raw = job.key_record()
    assert "threat" not in raw and "blind_monitor" not in raw, "the paper default leaves the key as it was"
    blind = {**to_plain(job.config(__import__("pathlib").Path("."), run_name="x")), "teacher": job.teacher.key(),
             "scenario": job.scenario, "threat": {"name": "blind-monitor", "echo": False}}
    assert config_hash(key_of(blind, job.method, job.scenario)) != job.key(), "a blind-monitor student is another run"


def test_the_blind_monitor_key_default_is_its_configs_default():
    from asgard.experiments.jobs import ADDED_LATER

    later = {k.split(".", 1)[1]: v for k, v in ADDED_LATER.items() if k.startswith("blind_monitor.")}
    assert later == {"base": "received"} and list(ADDED_LATER).index("blind_monitor.base") < \
        list(ADDED_LATER).index("blind_monitor"), "the later field is dropped first, then the first form's section"
    default = to_plain(BlindMonitorConfig())
    assert {k: v for k, v in default.items() if k not in later} == ADDED_LATER["blind_monitor"] and \
        all(default[k] == v for k, v in later.items()), \
        "the run keys drop the blind monitor's architecture at its default, so the two must agree"


def test_a_clipped_base_blind_monitor_keys_another_run_and_starts_as_the_clip_rule():
    from asgard.experiments.jobs import TrainJob, config_hash, key_of

    job = TrainJob("asgard-student", "attack-mix", 0, 1000, teacher=TrainJob("asgard-teacher", "attack-mix", 0, 1000),
                   threat="blind-monitor")
    record = {**to_plain(job.config(__import__("pathlib").Path("."), run_name="x")), "teacher": job.teacher.key(),
              "scenario": job.scenario}
    assert config_hash(key_of(record, job.method, job.scenario)) == job.key()
    record["blind_monitor"]["base"] = "clipped"
    assert config_hash(key_of(record, job.method, job.scenario)) != job.key(), "the clipped base is another run"
    obs = np.zeros((1, OBS.dim), np.float32)
    received = np.array([[0.3, -2.0, 1.0, 15.0]])
    clipped = BlindMonitorDefence(BlindMonitor(BlindMonitorConfig(history_steps=3, base="clipped")))
    assert np.allclose(clipped.correct(received, DefenceContext(obs=obs)), [[0.3, -1.0, 1.0, 1.0]], atol=1e-6), \
        "untrained, it executes the received command cut to the box"
    assert np.array_equal(clipped.window[0, 0, 10:14], received[0].astype(np.float32)), \
        "its window holds the command as received, not as cut"
    with pytest.raises(ConfigError, match=r"BlindMonitorConfig.base='box'.*\['received', 'clipped'\]"):
        BlindMonitorConfig(base="box")
    cfg = with_changes(BlindMonitorConfig(), {"base": "clipped"})
    assert cfg.base.value == "clipped"


# ----------------------------------------------------------------------------- echo
@pytest.mark.parametrize("threat", MODELS, ids=lambda t: t.label)
def test_the_observations_previous_action_is_the_received_one_under_echo_and_the_clean_one_without(threat):
    steps = _fly(threat, ScriptedController())
    attacked = 0
    for obs, info in steps:  # obs: the observation after the step of info, the one the next step acts on
        want = info["received_action"] if threat.echo else info["clean_action"]
        done = info["episode"]["done"] if "episode" in info else np.zeros(len(want), dtype=bool)
        assert np.allclose(OBS.get(obs, "prev_action")[~done], want[~done], atol=1e-6), \
            f"{threat.label}: a_(t-1) in the observation"
        attacked += int(np.any(np.abs(info["received_action"] - info["clean_action"]) > 1.0))
    assert attacked > 10, "the check must cover attacked steps, where received and clean differ"


@pytest.mark.parametrize("threat", MODELS, ids=lambda t: t.label)
def test_the_students_history_holds_what_the_threat_model_says(threat):
    from test_deploy import random_controller

    ctrl = random_controller("armor-student").batched()
    ctrl.threat = threat
    seen = []

    def check(controller, info):
        seen.append((controller.memory.prev_received.numpy().copy(), info))

    _fly(threat, ctrl, steps=20, on_step=check)
    for prev, info in seen:
        clean, received = info["clean_action"], info["received_action"]
        want = clean if threat.blind and not threat.echo else received
        assert np.allclose(prev, want, atol=1e-5), f"{threat.label}: the next history entry's action"
    assert any(np.abs(i["received_action"] - i["clean_action"]).max() > 1 for _, i in seen), "attacked steps seen"


def test_the_reward_still_penalises_the_policys_own_action_change_under_echo():
    def returns(threat):
        env = WaypointEnv(EnvConfig(num_envs=2, mission=FIXED, attack_window=PITCH, threat=threat))
        obs, _ = env.reset(seed=0)
        ctrl, terms = ScriptedController(), []
        for _ in range(30):
            obs, _, _, _, info = env.step(ctrl.act(obs).clean)
            terms.append(info["reward_terms"]["action_change"])
        return np.array(terms)

    # the scripted controller reads only the state and target, so both fly the same path; only the observation
    # differs: the reward's a_(t-1) is the policy's own under both
    assert np.array_equal(returns(ThreatModel()), returns(ThreatModel(echo=True)))


# ----------------------------------------------------------------------------- blind-monitor
class Spy:
    """A defence that records what it was given and returns the received action."""

    def __init__(self) -> None:
        self.contexts: list[DefenceContext] = []

    def reset(self, mask: np.ndarray) -> None: ...

    def correct(self, received: np.ndarray, context: DefenceContext) -> np.ndarray:
        self.contexts.append(context)
        return np.array(received, dtype=np.float64)


class LatentController(ScriptedController):
    """The scripted controller handing out a latent and a defence, like a trained pipeline."""

    def __init__(self, defence, latent_scale: float = 1.0) -> None:
        super().__init__()
        self.defence = defence
        self.latent_scale = latent_scale
        self.rng = torch.Generator().manual_seed(0)

    def act(self, obs, privileged=None):
        out = super().act(obs)
        latent = torch.randn(obs.shape[0], 15, generator=self.rng) * self.latent_scale
        return replace(out, context=DefenceContext(obs=out.context.obs, latent=latent))


@pytest.mark.parametrize("echo", [False, True])
def test_a_blind_monitor_is_given_the_sensed_state_and_nothing_of_the_policy(echo):
    spy = Spy()
    _fly(ThreatModel("blind-monitor", echo), LatentController(spy), steps=10)
    assert spy.contexts and all(c.latent is None for c in spy.contexts), "no latent reaches a blind monitor"
    for c in spy.contexts:
        assert np.all(np.isfinite(OBS.get(c.obs, "state"))), "the sensed state is there"
        assert np.all(np.isnan(c.obs[:, OBS["state"].stop:])), "target, a_(t-1) and the final flag are hidden"
    spy = Spy()
    _fly(ThreatModel("paper", echo), LatentController(spy), steps=3)
    assert all(c.latent is not None for c in spy.contexts), "under paper the monitor reads the latent"


def _random_blind_monitor(seed: int = 0) -> BlindMonitor:
    torch.manual_seed(seed)
    net = BlindMonitor(BlindMonitorConfig(history_steps=5, hidden=(32,)))
    with torch.no_grad():
        for p in net.net.parameters():  # the zero-initialised last layer too: a monitor that does something
            p.copy_(torch.randn_like(p) * 0.3)
    return net


def test_the_blind_monitors_output_does_not_change_when_the_latent_or_the_policys_output_does():
    """Fly the same received commands twice, once with the policy's latent and its previous command (the
    observation's a_(t-1)), target and final flag scrambled: a blind monitor that let any of them in would
    differ; under paper a monitor reading them does (the check can fail)."""
    n, steps = 3, 30
    rng = np.random.default_rng(0)
    env = WaypointEnv(EnvConfig(num_envs=n, mission=FIXED, attack_window=PITCH))
    obs, _ = env.reset(seed=0)
    ctrl = ScriptedController()
    flight = []
    for _ in range(steps):
        clean = ctrl.act(obs).clean
        obs, _, _, _, info = env.step(clean)
        flight.append((obs.copy(), info["received_action"].copy()))

    def run(defence_of, threat: ThreatModel, scramble: bool):
        defence = defence_of()
        defence.reset(np.ones(n, dtype=bool))
        outs = []
        for o, received in flight:
            o = o.copy()
            if scramble:
                o[:, OBS["state"].stop:] = rng.normal(size=(n, OBS.dim - OBS["state"].stop)) * 5
            latent = torch.from_numpy(rng.normal(size=(n, 15)).astype(np.float32) * (5 if scramble else 1))
            context = threat.defence_context(DefenceContext(obs=o, latent=latent))
            outs.append(defence.correct(received, context))
        return np.array(outs)

    blind = ThreatModel("blind-monitor")
    net = _random_blind_monitor()
    a = run(lambda: BlindMonitorDefence(net), blind, scramble=False)
    b = run(lambda: BlindMonitorDefence(net), blind, scramble=True)
    assert np.array_equal(a, b), "the blind monitor's output moved with the latent or the policy's output"
    assert np.abs(a - np.array([r for _, r in flight])).max() > 1e-3, "and it does correct (not a pass-through)"

    class Leaky:  # what a monitor that reads the policy's previous command would do
        def reset(self, mask): ...

        def correct(self, received, context):
            return received - 0.5 * np.nan_to_num(OBS.get(context.obs, "prev_action"), nan=0.0)

    paper = ThreatModel()
    assert not np.array_equal(run(Leaky, paper, False), run(Leaky, paper, True)), "the check can fail"
    assert np.array_equal(run(Leaky, blind, False), run(Leaky, blind, True)), "the blind context hides a_(t-1)"


def test_monitors_that_read_the_latent_refuse_a_blind_context():
    from test_deploy import random_controller

    ctrl = random_controller("asgard-student")
    ctrl_batch = ctrl.batched()
    with pytest.raises(ConfigError, match="no latent"):
        _fly(ThreatModel("blind-monitor"), ctrl_batch, steps=2)
    from asgard.defences.recompute import RecomputeDefence

    context = blind_context(DefenceContext(obs=np.zeros((2, OBS.dim), np.float32), latent=torch.zeros(2, 15)))
    with pytest.raises(ConfigError, match="no latent"):
        RecomputeDefence(ctrl.pipeline.actor).correct(np.zeros((2, 4)), context)


def test_the_blind_window_holds_the_newest_pairs_and_empties_on_reset():
    defence = BlindMonitorDefence(BlindMonitor(BlindMonitorConfig(history_steps=3, hidden=(8,))))
    obs = np.zeros((2, OBS.dim), np.float32)
    for k in range(4):
        obs[:, OBS["state"]] = k
        defence.correct(np.full((2, 4), float(k)), DefenceContext(obs=obs))
    w = defence.window
    assert w.shape == (2, 3, PAIR_DIM)
    assert np.array_equal(w[0, :, 10], [3.0, 2.0, 1.0]), "received commands, newest first, the oldest dropped"
    assert np.array_equal(w[0, :, -1], [1.0, 1.0, 1.0]), "every pair exists"
    defence.reset(np.array([True, False]))
    assert not defence.window[0].any(), "the reset drone's window is empty"
    assert defence.window[1].any(), "the other drone's window is kept"
    untrained = BlindMonitorDefence(BlindMonitor(BlindMonitorConfig(history_steps=3)))
    received = np.array([[0.3, -2.0, 1.0, 15.0]])
    assert np.allclose(untrained.correct(received, DefenceContext(obs=obs[:1])), received, atol=1e-6), \
        "an untrained blind monitor passes commands through"


# ----------------------------------------------------------------------------- the blind monitor, distilled
def test_a_blind_monitor_student_distils_deploys_and_evaluates(tmp_path):
    from asgard.defences.registry import use_defence
    from asgard.deploy import OnboardController
    from asgard.deploy.fly import load_controller
    from asgard.eval import evaluate
    from asgard.methods import asgard_teacher
    from asgard.methods.student import build_student, load_student_config, train_student
    from asgard.runner import latest_checkpoint, read_checkpoint
    from test_student import collect, tiny_student_config, tiny_teacher

    teacher = tiny_teacher(tmp_path)
    cfg = tiny_student_config(teacher, tmp_path, iterations=2)
    cfg = with_changes(cfg, {"threat.name": "blind-monitor", "blind_monitor.history_steps": 4,
                             "blind_monitor.hidden": [16]})
    env, alg, _ = build_student(replace(cfg.resolved(), env=replace(cfg.resolved().env, attack_window=PITCH)))
    assert isinstance(alg.defence, BlindMonitorDefence), "the rollouts' defence is the blind monitor"
    infos = collect(env, alg, 8)
    assert np.allclose(alg.memory.prev_received.numpy(), infos[-1]["clean_action"], atol=1e-6), \
        "under blind-monitor the student's history records its own clean action"
    assert np.abs(infos[-1]["received_action"] - infos[-1]["clean_action"]).max() > 1, "not the received one"
    with pytest.raises(ConfigError, match="teacher monitor reads the latent"):
        with_changes(asgard_teacher(), {"env.threat.name": "blind-monitor"})
    run = train_student(cfg)
    tensors, _ = read_checkpoint(latest_checkpoint(run / "checkpoints"))
    assert any(k.startswith("blind_monitor/") for k in tensors), "the blind monitor is trained and saved"
    assert not any(k.startswith("monitor/") for k in tensors), "no student monitor reading the latent"
    assert load_student_config(run).env.threat.blind, "the run records its threat model"
    onboard = OnboardController.from_run(run)
    assert isinstance(onboard.defence, BlindMonitorDefence) and onboard.spec.threat.blind
    art = OnboardController.load(onboard.save(tmp_path / "art"))
    assert isinstance(art.defence, BlindMonitorDefence), "the artifact carries the blind monitor"
    controller, env, _ = load_controller(run)
    assert env.threat.blind and controller.threat.blind
    recs = evaluate(controller, replace(env, attack_window=PITCH), episodes=2, seed=0, max_steps=60)
    assert len(recs) == 2
    use_defence(controller, "observer-received", env.sim)
    assert len(evaluate(controller, replace(env, attack_window=PITCH), episodes=2, seed=0, max_steps=30)) == 2


# ----------------------------------------------------------------------------- defences by name, evaluation cells
def test_defences_by_name_fly_through_the_evaluator_and_refuse_what_they_cannot_do():
    from asgard.defences.observer import DisturbanceObserver
    from asgard.defences.recompute import RecomputeDefence
    from asgard.defences.registry import DEFENCE_NAMES, make_defence, use_defence
    from asgard.eval import evaluate
    from test_deploy import random_controller

    onboard = random_controller("asgard-student").batched()
    own = onboard.inner_defence
    assert make_defence("own", onboard) is own and make_defence("none", onboard) is None
    assert isinstance(make_defence("recompute", onboard), RecomputeDefence)
    for name in ("observer", "observer-received"):
        assert isinstance(make_defence(name, onboard), DisturbanceObserver)
    with pytest.raises(ConfigError, match="allowed"):
        make_defence("firewall", onboard)
    with pytest.raises(ConfigError, match="no policy network"):
        make_defence("recompute", ScriptedController())
    for name in ("recompute", "observer"):
        with pytest.raises(ConfigError, match="blind-monitor threat model hides"):
            make_defence(name, onboard, threat=ThreatModel("blind-monitor"))
    assert make_defence("observer-received", onboard, threat=ThreatModel("blind-monitor")) is not None
    env = EnvConfig(mission=FIXED, attack_window=PITCH)
    use_defence(onboard, "recompute")
    recs = evaluate(onboard, env, episodes=2, seed=0, max_steps=40)
    assert all(r.restore_ratio < 1e-5 for r in recs), "recompute restores the attack exactly, through the evaluator"
    ctrl = use_defence(ScriptedController(), "observer")
    assert isinstance(ctrl.defence, DisturbanceObserver) and type(ScriptedController.defence) is type(None)
    assert len(evaluate(ctrl, env, episodes=2, seed=0, max_steps=40)) == 2
    assert set(DEFENCE_NAMES) == {"own", "none", "clip", "own+clip", "recompute", "observer",
                                 "observer-received"}


def test_an_evaluation_cell_names_its_defence_and_threat_model_only_when_they_are_not_the_runs_own():
    from asgard.experiments.jobs import EvalJob

    plain = EvalJob(None, "pitch", 10)
    assert plain.label == "scripted__pitch_n10_s12345" and set(plain.keys()) == {
        "method", "train_scenario", "train_seed", "train_timesteps", "attack"}, "today's cells keep their names"
    other = EvalJob(None, "pitch", 10, defence="observer", threat="paper+echo")
    assert other.label == "scripted__pitch_n10_s12345_observer_paper+echo"
    assert other.keys()["defence"] == "observer" and other.keys()["threat"] == "paper+echo"


def test_an_evaluation_cell_flies_its_defence_under_its_threat_model(tmp_path):
    from asgard.experiments.cells import read_cells, run_cell
    from asgard.experiments.jobs import EvalJob

    path = run_cell(EvalJob(None, "pitch", 2, defence="observer", threat="paper+echo"), tmp_path)
    rows = read_cells([path])
    assert len(rows) == 2 and all(r["defence"] == "observer" and r["threat"] == "paper+echo" for r in rows)
