"""The deployed onboard pipeline: the one-drone controller, the evaluator adapter, the safetensors+JSON artifact,
ONNX parity with PyTorch, and the train/export/fly command line."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from asgard.attacks import AttackSamplerConfig, AttackWindow
from asgard.cli import app
from asgard.defences.protocol import apply_defence
from asgard.deploy import OnboardController, OnboardPipeline, OnboardSpec, OnnxOnboard, export_onnx
from asgard.deploy.c_export import CompiledOnboard, compile_c, export_c
from asgard.deploy.export import ONNX_INPUTS
from asgard.deploy.graph import StudentGraph
from asgard.envs import EnvConfig, WaypointEnv
from asgard.errors import ConfigError
from asgard.eval import evaluate
from asgard.methods.student import build_student, load_student_config, train_student
from asgard.nets import Activation, ExpectedStateConfig, MonitorConfig, StudentEncoderConfig
from asgard.runner import latest_checkpoint, read_checkpoint
from asgard.tasks import MissionConfig
from asgard.threat import ThreatModel
from test_student import tiny_student_config, tiny_teacher

torch.set_num_threads(1)

PITCH = AttackWindow(channels=("pitch",), bias=(-3.0, 0.0, 0.0, 0.0), start_s=0.5, duration_s=30.0)
GAIN = AttackWindow(channels=("gain",), bias=(0.0, 0.0, 0.0, 8.0), start_s=0.2, duration_s=30.0)


def random_controller(method: str = "asgard-student", seed: int = 0,
                      monitor: MonitorConfig | None = None) -> OnboardController:
    """An onboard pipeline with every weight random (the monitor's zero-initialised last layer included)."""
    asgard = method == "asgard-student"
    spec = OnboardSpec(method=method, encoder=StudentEncoderConfig(), actor_hidden=(64, 64),
                       actor_activation=Activation.TANH, expected_state=ExpectedStateConfig() if asgard else None,
                       monitor=(monitor or MonitorConfig()) if asgard else None)
    torch.manual_seed(seed)
    pipeline = OnboardPipeline(spec)
    with torch.no_grad():
        for p in pipeline.parameters():  # O(1) activations: weights ~ 1/sqrt(fan in), small biases
            p.copy_(torch.randn_like(p) / p.shape[-1] ** 0.5 if p.ndim == 2 else torch.randn_like(p) * 0.1)
        pipeline.encoder.set_observation_stats(torch.randn(20), torch.rand(20) + 0.5)
    return OnboardController(pipeline, source="random")


@pytest.fixture(scope="module")
def student_runs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("deploy")
    runs = {}
    for method, teacher in (("asgard-student", "asgard-teacher"), ("armor-student", "armor-teacher")):
        runs[method] = train_student(tiny_student_config(tiny_teacher(root, teacher), root, method))
    return runs


def fly_onnx_beside_torch(ctrl: Any, ort: OnnxOnboard, env: WaypointEnv, steps: int,
                          state: Callable[[], dict[str, np.ndarray]], rng: np.random.Generator
                          ) -> tuple[int, np.ndarray]:
    """Fly one episode of ``env`` (one drone, no attack of its own) closed loop with the PyTorch controller ``ctrl``
    for at most ``steps`` steps, onnxruntime fed the same inputs and the same bursts of attack bias (from ``rng``);
    assert at every
    step that the executed actions agree to 1e-5 and that each recurrent state ``state()`` names (ours, by graph
    input name) equals the graph's. Returns the last step's index and the last observation."""
    obs, _ = env.reset(seed=0)
    for t in range(steps):
        s, g, final = obs[0, :12], obs[0, 12:15], bool(obs[0, -1])
        b = rng.normal(size=4) * (t % 100 > 50)  # bursts of attack
        a_torch, a_ort = ctrl.step(s, g, final=final, bias=b), ort.step(s, g, final=final, bias=b)
        assert np.abs(a_torch - a_ort).max() <= 1e-5, f"step {t}: onnxruntime {a_ort} vs torch {a_torch}"
        for name, ours in state().items():
            assert np.allclose(ort.state[name], ours, rtol=1e-5, atol=1e-5), f"step {t}: recurrent state {name}"
        obs, _, term, trunc, _ = env.step(a_torch[None], None, None)  # no attack in the env: the bias is ours
        if term[0] or trunc[0]:
            break
    return t, obs


def assert_refuses_bad_input_then_resets(runner: Any, fresh: Callable[[], Any], rng: np.random.Generator) -> None:
    """A runner with live recurrent state refuses bad input with the field's name and keeps its state on a refused
    step; after ``reset`` its next step is a ``fresh()`` runner's first."""
    before = {k: v.copy() for k, v in runner.state.items()}
    for bad, match in ((np.zeros(11), "state has shape"), (np.full(12, np.nan), "state holds NaN"),
                       (np.full(12, 1e39), "state=.* overflows float32")):
        with pytest.raises(ConfigError, match=match):
            runner.step(bad, np.zeros(3))
    with pytest.raises(ConfigError, match="bias has shape"):
        runner.step(np.zeros(12), np.zeros(3), bias=np.zeros(3))
    assert all(np.array_equal(runner.state[k], v) for k, v in before.items()), "a refused step keeps the state"
    assert any(np.abs(v).sum() > 0 for v in before.values()), "the state is live here, so the check has teeth"
    runner.reset()
    s, g, b = inputs(rng)
    assert np.array_equal(runner.step(s, g, bias=b), fresh().step(s, g, bias=b)), "reset = a fresh runner"


def inputs(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return rng.normal(size=12) * 2, rng.normal(size=3) * 5, rng.normal(size=4) * rng.integers(0, 2)


def small_env(window: AttackWindow | None, n: int = 3) -> EnvConfig:
    return EnvConfig(num_envs=n, mission=MissionConfig(fixed=("straight-then-right", "square")), attack_window=window)


# ----------------------------------------------------------------------------- the exported (folded) graph
PIPELINE_FORMS = pytest.mark.parametrize(("method", "monitor", "threat"), [
    ("asgard-student", MonitorConfig(gated=True), ThreatModel()),
    ("asgard-student", MonitorConfig(gated=True), ThreatModel(echo=True)),
    ("asgard-student", MonitorConfig(), ThreatModel()),
    ("asgard-student", MonitorConfig(residual=False), ThreatModel()),
    ("armor-student", None, ThreatModel()),
])
"""Every onboard pipeline form an export has to get right: each monitor form, the echo threat's state, ARMOR."""


@PIPELINE_FORMS
def test_folded_graph_computes_the_pipelines_step(method, monitor, threat):
    """StudentGraph (the module export_onnx traces) equals OnboardPipeline.forward on random inputs and live
    states, large attack biases included (the gate open), with h and c layers first."""
    ctrl = random_controller(method, monitor=monitor)
    pipe = ctrl.pipeline.eval()
    pipe.spec = replace(pipe.spec, threat=threat)
    graph = StudentGraph(pipe)
    g = torch.Generator().manual_seed(1)
    b = 64
    state, target = torch.randn(b, 12, generator=g) * 2, torch.randn(b, 3, generator=g) * 5
    final = (torch.rand(b, 1, generator=g) > 0.5).float()
    bias = torch.randn(b, 4, generator=g) * torch.tensor([0.5, 0.5, 5.0, 10.0]) * (torch.rand(b, 1, generator=g) > 0.5)
    h, c = torch.randn(b, 1, 48, generator=g), torch.randn(b, 1, 48, generator=g)
    prev_a, prev_r = torch.rand(b, 4, generator=g) * 2 - 1, torch.randn(b, 4, generator=g)
    with torch.no_grad():
        want = pipe(state, target, final, bias, h, c, prev_a, prev_r)
        got = graph(state, target, final, bias, h.transpose(0, 1), c.transpose(0, 1), prev_a, prev_r)
    names = ("executed", "clean", "h", "c", "prev_action", "prev_received")
    for name, w, o in zip(names, want, got, strict=True):
        o = o.transpose(0, 1) if name in ("h", "c") else o
        assert torch.allclose(o, w, atol=1e-5, rtol=1e-5), f"{name}: max diff {(o - w).abs().max():.2e}"
    if method == "asgard-student":
        assert (want[0] - (want[1] + bias)).abs().max() > 0.1, "the monitor acts on these inputs"


def test_exported_graph_has_no_transposes_or_slices(tmp_path):
    """The folds reach the ONNX file: the LSTM state needs no Transposes, the latent no Slice, the normaliser one
    Clip, and the gated student's graph is much smaller than its pipeline's own trace."""
    import onnx

    ctrl = random_controller("asgard-student", monitor=MonitorConfig(gated=True))
    ops = [n.op_type for n in onnx.load(str(export_onnx(ctrl, tmp_path / "a.onnx", dynamic_batch=False))).graph.node]
    assert "Transpose" not in ops and "Slice" not in ops, ops
    assert ops.count("LSTM") == 1 and ops.count("Clip") == 2, ops  # the inputs' clip and the action's
    # the pipeline's own trace has 53 non-constant nodes (44 after onnxruntime's fusions); the folded one 36 (27)
    assert len([op for op in ops if op != "Constant"]) <= 40, ops


# ----------------------------------------------------------------------------- the controller
@pytest.mark.parametrize(("method", "gated"), [("asgard-student", False), ("asgard-student", True),
                                               ("armor-student", False)])
def test_onnx_matches_pytorch_over_consecutive_steps(tmp_path, method, gated):
    ctrl = random_controller(method, monitor=MonitorConfig(gated=gated))
    path = export_onnx(ctrl, tmp_path / "onboard.onnx")
    import onnx

    model = onnx.load(str(path))
    onnx.checker.check_model(model)
    assert model.opset_import[0].version >= 17, f"opset {model.opset_import[0].version} < 17"
    ort = OnnxOnboard(path)
    assert [i.name for i in ort.session.get_inputs()] == list(ONNX_INPUTS), "the graph's state: h, c, actions"
    # a whole episode flown closed-loop by the PyTorch controller (well past 80 steps), onnxruntime fed the same
    env = WaypointEnv(replace(small_env(None, n=1), attack=AttackSamplerConfig(p_attack=0.0, presets=())))
    rng = np.random.default_rng(0)
    t, _ = fly_onnx_beside_torch(ctrl, ort, env, 400, lambda: {n: getattr(ctrl.memory, n).numpy()
                                                               for n in ("h", "c", "prev_received")}, rng)
    assert t >= 200, f"the episode must run well past 80 steps ({t + 1})"
    if method == "asgard-student":
        assert not np.allclose(ctrl.last.executed_action, ctrl.last.received_action), "the monitor acts"
    # dynamic batch: three drones at once, from zero state
    feeds = {
        "state": rng.normal(size=(3, 12)).astype(np.float32), "target_rel": np.ones((3, 3), np.float32),
        "final": np.array([[0.0], [1.0], [0.0]], np.float32), "attack_bias": np.zeros((3, 4), np.float32),
        "h": rng.normal(size=(1, 3, 48)).astype(np.float32), "c": rng.normal(size=(1, 3, 48)).astype(np.float32),
        "prev_action": np.zeros((3, 4), np.float32), "prev_received": np.zeros((3, 4), np.float32),
    }  # the graph's h, c are layers first (ONNX's LSTM layout); the PyTorch pipeline's batch first
    out = ort.run(feeds)
    want = ctrl.pipeline(*(torch.from_numpy(feeds[k]).transpose(0, 1) if k in ("h", "c") else torch.from_numpy(feeds[k])
                           for k in ONNX_INPUTS))
    assert np.allclose(out["h_out"], want[2].transpose(0, 1).detach().numpy(), atol=1e-5), "h_out, layers first"
    assert np.allclose(out["executed_action"], want[0].detach().numpy(), atol=1e-5), "batch of 3 agrees"
    assert_refuses_bad_input_then_resets(ort, lambda: OnnxOnboard(path), rng)


# ----------------------------------------------------------------------------- the C export
needs_cc = pytest.mark.skipif(not any(shutil.which(c) for c in ("cc", "gcc", "clang")),
                              reason="no C compiler on PATH (asgard.deploy.c_export compiles with one)")


@needs_cc
@PIPELINE_FORMS
def test_the_c_step_equals_pytorch_over_a_whole_episode(tmp_path, method, monitor, threat):
    """The exported C step (every monitor form, ARMOR, the echo threat's state) flies a whole closed-loop episode
    beside the PyTorch controller: executed actions and recurrent state to 1e-5 at every step, bursts of attack
    bias included; bad input is refused with the field's name and leaves the state alone; reset = a fresh one."""
    pipe = random_controller(method, monitor=monitor).pipeline
    pipe.spec = replace(pipe.spec, threat=threat)
    ctrl = OnboardController(pipe, source="random")
    header, source = export_c(ctrl, tmp_path / "c")
    assert header.name == "asgard_onboard.h" and source.name == "asgard_onboard.c"
    compiled = CompiledOnboard(tmp_path / "c")
    assert compiled.hidden_shape == (1, 48)
    env = WaypointEnv(replace(small_env(None, n=1), attack=AttackSamplerConfig(p_attack=0.0, presets=())))
    rng = np.random.default_rng(0)
    t, _ = fly_onnx_beside_torch(ctrl, compiled, env, 400, lambda: {
        "h": ctrl.memory.h.numpy(), "c": ctrl.memory.c.numpy(), "prev_received": ctrl.memory.prev_received.numpy(),
        "prev_action": ctrl.prev_action[None]}, rng)
    assert t >= 200, f"the episode must run well past 80 steps ({t + 1})"
    if method == "asgard-student":
        assert not np.allclose(ctrl.last.executed_action, ctrl.last.received_action), "the monitor acts"
    assert np.allclose(compiled.clean_action, ctrl.last.clean_action, atol=1e-5), "the clean action too"
    assert_refuses_bad_input_then_resets(compiled, lambda: CompiledOnboard(tmp_path / "c"), rng)


@needs_cc
def test_the_c_file_compiles_warning_free_as_strict_c99(tmp_path):
    """The generated C is plain C99 that a flight controller's toolchain takes: no warning under -Wall -Wextra
    -pedantic, and it links with only libm; a weight that is not finite is refused at export."""
    ctrl = random_controller("asgard-student", monitor=MonitorConfig(gated=True))
    _, source = export_c(ctrl, tmp_path, prefix="drone7")
    assert "drone7_step" in source.read_text() and (tmp_path / "drone7.h").is_file()
    compile_c(source, tmp_path / "drone7.o", flags=("-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c"),
              shared=False)
    with pytest.raises(ConfigError, match="prefix="):
        export_c(ctrl, tmp_path, prefix="not-a-c-name")
    with torch.no_grad():
        ctrl.pipeline.actor[0].bias[0] = float("nan")
    with pytest.raises(ConfigError, match="only finite weights"):
        export_c(ctrl, tmp_path / "nan")


def test_onboard_save_load_round_trip_gives_identical_actions(tmp_path, student_runs):
    ctrl = OnboardController.from_run(student_runs["asgard-student"])
    json_path = ctrl.save(tmp_path / "art")
    assert sorted(p.name for p in (tmp_path / "art").iterdir()) == ["onboard.json", "onboard.safetensors"], \
        "one artifact: safetensors + JSON"
    meta = json.loads(json_path.read_text())
    assert meta["kind"] == "asgard-onboard/1" and meta["spec"]["method"] == "asgard-student", "artifact metadata"
    back = OnboardController.load(tmp_path / "art")
    rng = np.random.default_rng(1)
    for t in range(90):
        s, g, b = inputs(rng)
        a, c = ctrl.step(s, g, bias=b), back.step(s, g, bias=b)
        assert np.array_equal(a, c), f"step {t}: loaded controller acts differently ({a} vs {c})"
    assert ctrl.num_parameters < 100_000, f"onboard budget: {ctrl.num_parameters} parameters"
    with pytest.raises(ConfigError):
        OnboardController.load(tmp_path / "nowhere")
    (tmp_path / "art" / "onboard.safetensors").write_bytes(b"tampered")
    with pytest.raises(ConfigError, match="SHA-256"):
        OnboardController.load(tmp_path / "art")


def test_reset_forgets_the_episode_and_attack_callable_equals_bias():
    ctrl, other = random_controller(), random_controller()
    rng = np.random.default_rng(2)
    seq = [inputs(rng) for _ in range(10)]
    first = [ctrl.step(s, g, bias=b) for s, g, b in seq]
    ctrl.reset()
    assert all(float(v.abs().sum()) == 0.0 for v in ctrl.memory.tensors("").values()), "reset clears the state"
    again = [ctrl.step(s, g, bias=b) for s, g, b in seq]
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True)), "same episode, same actions"
    via_callable = [other.step(s, g, attack=lambda a, b=b: a + b.astype(np.float32)) for s, g, b in seq]
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(first, via_callable, strict=True)), "attack=f vs bias="
    with pytest.raises(ConfigError, match="state has shape"):
        ctrl.step(np.zeros(11), np.zeros(3))


@pytest.mark.parametrize("method", ["asgard-student", "armor-student"])
def test_under_the_evaluator_the_history_records_the_action_the_monitor_received(method):
    ctrl = random_controller(method).batched()
    recs = evaluate(ctrl, small_env(GAIN), episodes=3, seed=0, max_steps=40)
    assert len(recs) == 3 and all(np.isfinite(r.drift_all_m) for r in recs), "the evaluator runs the pipeline"
    env = WaypointEnv(small_env(GAIN))
    obs, info = env.reset(seed=0)
    ctrl.reset(np.ones(3, dtype=bool))
    prev_exec = np.zeros((3, 4))
    attacked = 0
    for t in range(90):
        m = ctrl.memory
        assert torch.equal(m.prev_received, torch.from_numpy(prev_exec).float()), \
            f"step {t}: this step's entry pairs o_t with the previous step's received (attacked) action"
        entry = m.entry(torch.from_numpy(obs[:, :12]))
        hidden = m.hidden
        out = ctrl.act(obs, info["privileged"])
        with torch.no_grad():
            want, _ = ctrl.pipeline.encoder.step(entry, torch.from_numpy(obs[:, 12:]).float(), hidden)
        assert torch.allclose(out.context.latent, want.mu, atol=1e-6), f"step {t}: the latent is one step on it"
        obs, _, term, trunc, info = env.step(out.clean, ctrl.defence, out.context)
        attacked += int(info["attack_active"].sum())
        prev_exec = np.where((term | trunc)[:, None], 0.0, info["received_action"])
        if method == "asgard-student" and info["attack_active"].any():
            assert not np.allclose(info["received_action"], info["executed_action"]), "the monitor corrects"
        if np.any(term | trunc):
            ctrl.reset(term | trunc)
    assert attacked > 0, "the attack must have been on"
    if method == "armor-student":
        assert np.array_equal(info["executed_action"], info["received_action"]), "ARMOR executes the received action"


def test_the_evaluator_fly_and_the_single_drone_controller_fly_one_function_over_a_whole_episode():
    from asgard.deploy.fly import fly_mission

    ctrl = random_controller()
    env_cfg = small_env(None, n=1)
    flight = fly_mission(ctrl.copy().batched(), env_cfg, "square", "pitch", seed=20, max_s=20)  # window from 6 s
    steps = len(flight.attack_active)
    assert steps >= 200 and flight.attack_active.any(), f"a long, attacked flight ({steps} steps)"
    # the evaluator on the same env (fly's: one drone, the mission, the attack preset, the seed)
    cfg = replace(env_cfg, mission=replace(env_cfg.mission, fixed=("square",)), missions=(),
                  attack=AttackSamplerConfig(p_attack=1.0, presets=("pitch",)), attack_window=None)
    positions = []
    evaluate(ctrl.copy().batched(), cfg, episodes=1, seed=20, max_steps=steps,
             on_step=lambda step, obs, info, rec: positions.append(info["position"][0].copy()))
    assert np.array_equal(np.array(positions), flight.positions[1:]), "the evaluator flies what fly flies, bitwise"
    # the single-drone controller on the observations and attack biases of that flight
    env = WaypointEnv(cfg)
    batched = ctrl.copy().batched()
    obs, info = env.reset(seed=20)
    batched.reset(np.ones(1, dtype=bool))
    for t in range(steps):
        bias = info["privileged"][0, :4]  # x_t's bias columns: the bias the env applies at this step
        single = ctrl.step(obs[0, :12], obs[0, 12:15], final=bool(obs[0, -1]), bias=bias)
        out = batched.act(obs)
        obs, _, term, trunc, info = env.step(out.clean, batched.defence, out.context)
        # to 1e-6, not bitwise: x_t carries the env's bias in float32
        assert np.allclose(single, info["executed_action"][0], atol=1e-6), f"step {t}: single {single} vs batched"
        assert np.array_equal(info["position"][0], flight.positions[t + 1]), f"step {t}: the same flight"
        if term[0] or trunc[0]:
            break


@pytest.mark.parametrize("method", ["asgard-student", "armor-student"])
def test_the_deployed_pipeline_acts_as_the_student_did_in_distillation(student_runs, method):
    """Open loop, step by step: the deployed controller reads distillation's observations and its defence the
    received actions distillation's env produced, so each step compares the two functions on the same inputs. (A
    second env flown closed loop by the deployed controller drifts from the first by float rounding, amplified by
    the attacked flight: on an Intel Xeon the observations of the two envs were 1e-7 apart after one step and 1e-2
    after 29, with the actions equal to 1e-9 until then.)"""
    run = student_runs[method]
    cfg = load_student_config(run)
    cfg = replace(cfg, env=replace(cfg.env, attack_window=GAIN))
    env, alg, _ = build_student(cfg)
    tensors, meta = read_checkpoint(latest_checkpoint(run / "checkpoints"))
    alg.load(tensors, meta["algorithm"])
    alg.memory.reset(np.ones(alg.num_envs, dtype=bool))
    ctrl = OnboardController.from_run(run).batched()
    obs, info = env.reset(seed=5)
    ctrl.reset(np.ones(cfg.env.num_envs, dtype=bool))
    attacked = 0
    for t in range(40):
        a = alg.act(torch.from_numpy(obs), torch.from_numpy(info["privileged"]))
        b = ctrl.act(obs)
        assert np.allclose(a.clean, b.clean, atol=1e-6), f"step {t}: deployed {b.clean} vs distillation {a.clean}"
        obs, r, term, trunc, info = env.step(a.clean, alg.defence, a.context)
        alg.process_env_step(r, term, trunc, info)
        alg.storage.clear()
        executed = apply_defence(ctrl.defence, info["received_action"], b.context)
        assert np.allclose(info["executed_action"], executed, atol=1e-6), f"step {t}: executed"
        attacked += int(info["attack_active"].sum())
        if np.any(term | trunc):
            ctrl.reset(term | trunc)
    assert attacked > 40 * cfg.env.num_envs // 2, f"the comparison must cover attacked steps ({attacked})"


# ----------------------------------------------------------------------------- command line
def test_cli_trains_a_student_then_exports_and_flies_it(tmp_path):
    teacher = tiny_teacher(tmp_path, "asgard-teacher")
    runner = CliRunner()
    res = runner.invoke(app, ["train", "asgard-student", "--teacher", str(teacher), "--timesteps", "64",
                              "--num-envs", "4", "--set", "distill.num_minibatches=2", "--out", str(tmp_path),
                              "--no-progress"])
    assert res.exit_code == 0, res.output
    run = tmp_path / "asgard-student_attack-mix_seed0"
    assert (run / "metrics.csv").is_file() and any((run / "checkpoints").glob("*.safetensors")), "a student run"
    res = runner.invoke(app, ["train", "asgard-student", "--timesteps", "64", "--out", str(tmp_path)])
    assert res.exit_code != 0 and "--teacher" in res.output, "a student without --teacher is refused"
    res = runner.invoke(app, ["train", "armor-student", "--teacher", str(teacher), "--out", str(tmp_path)])
    assert res.exit_code != 0, "an armor-student from an asgard-teacher is refused"
    assert "armor-teacher" in str(res.exception), f"the refusal names the teacher it needs: {res.exception}"
    res = runner.invoke(app, ["export", str(run), "--onnx", str(tmp_path / "s.onnx"), "--artifact",
                              str(tmp_path / "art"), "--c", str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "s.onnx").is_file() and (tmp_path / "art" / "onboard.json").is_file(), "exported files"
    assert (tmp_path / "c" / "asgard_onboard.c").is_file() and (tmp_path / "c" / "asgard_onboard.h").is_file()
    res = runner.invoke(app, ["export", str(run)])
    assert res.exit_code != 0 and "--c DIR" in res.output, "export without a target says which it takes"
    res = runner.invoke(app, ["fly", str(tmp_path / "art"), "--mission", "square", "--attack", "pitch",
                              "--seconds", "3", "--plot", str(tmp_path / "fly.png")])
    assert res.exit_code == 0, res.output
    assert "outcome" in res.output and (tmp_path / "fly.png").stat().st_size > 10_000, "outcome printed, plot drawn"
    res = runner.invoke(app, ["fly", str(teacher), "--mission", "square", "--seconds", "2"])
    assert res.exit_code == 0 and "asgard-teacher" in res.output, "a teacher run flies through load_policy"


def test_fly_marks_the_attack_window(student_runs):
    from asgard.deploy.fly import fly_mission, load_controller

    controller, env, label = load_controller(student_runs["armor-student"])
    assert label.startswith("armor-student"), label
    flight = fly_mission(controller, replace(env, attack_window=None), "straight-then-right", "all", seed=0, max_s=4)
    assert flight.window_s is not None and flight.positions.shape == (len(flight.attack_active) + 1, 3)
    start, duration = (round(v * 30) for v in flight.window_s)  # 30 Hz control steps
    k = np.arange(len(flight.attack_active))
    assert np.array_equal(flight.attack_active, (k >= start) & (k < start + duration)), \
        "the attacked steps are exactly those inside the window"
    with pytest.raises(ConfigError, match="unknown mission"):
        fly_mission(controller, env, "nowhere")


def test_a_flight_cut_by_max_s_records_the_waypoints_it_reached():
    from asgard.controllers import ScriptedController
    from asgard.deploy.fly import fly_mission

    flight = fly_mission(ScriptedController(), EnvConfig(), "straight-then-right", "none", max_s=30)
    assert flight.outcome == "timeout" and flight.length_s == pytest.approx(30.0), flight.outcome
    first = np.linalg.norm(flight.path[1] - flight.path[0])  # at 0.25 m/s the first leg takes first / 0.25 s
    assert first / 0.25 < 29.0 and flight.waypoints_reached >= 1, \
        f"the first waypoint ({first:.1f} m away) was passed, yet the flight records {flight.waypoints_reached}"


def test_fixed_missions_keep_their_corners_with_legs_of_at_most_5_m():
    from asgard.tasks import FIXED_MISSIONS
    from asgard.tasks.missions import FIXED_LEG_M

    m = FIXED_MISSIONS["straight-then-right"]
    path = m.path()
    legs = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert legs.max() <= FIXED_LEG_M + 1e-9 and legs.min() > 3.0, f"legs {legs}"
    assert {(25.0, 0.0, 1.0), (25.0, -25.0, 1.0)} <= set(m.waypoints), "the corners stay waypoints"
    assert m.waypoints[-1] == (25.0, -25.0, 1.0) and m.length() == pytest.approx(50.0)


def test_a_flight_reports_its_closest_approach_to_the_final_waypoint():
    from asgard.controllers import ScriptedController
    from asgard.deploy.fly import fly_mission

    flight = fly_mission(ScriptedController(), EnvConfig(), "straight-then-right", "none", seed=0)
    assert flight.outcome == "success" and flight.closest_final_m <= 0.5, flight.summary()
    assert flight.summary()["success_5m"] is True
    cut = fly_mission(ScriptedController(), EnvConfig(), "straight-then-right", "none", seed=0, max_s=10)
    assert np.isnan(cut.closest_final_m) and cut.summary()["success_5m"] is False, \
        "the final waypoint was never the target in 10 s"
