"""Batch invariance of the evaluation networks, and what each way of getting it costs (asgard.nets.invariant).

For the three network kinds an evaluation runs (the Baseline-RL actor-critic; an ASGARD teacher: VAE encoder,
policy, expected-state head and monitor; the onboard student pipeline: one LSTM step, policy, F,
monitor), randomly initialised and seeded, and for each mechanism:

* bitwise: ``torch.equal`` of every row's output alone (batch 1) and inside batches of 1, 2, 7, 16, 64, 100,
  128 (rows 0-127 of one random input);
* cost: median time of one control step's network call at 1 and at 100 drones, as a ratio to the float32 call
  of the same run (baselines timed before and after, interleaved).

Mechanisms: ``float32`` (one call, the path before), ``float64`` (double copies of the modules, inputs cast,
output cast back to float32; ``float64-raw``: not cast back, so the check sees the float64 rows),
``mkldnn-off`` (``torch.backends.mkldnn.flags(enabled=False)``), ``chunk-C``
(:func:`asgard.nets.invariant.invariant_rows` with chunks of C rows). One thread; prints the load average.
Last line: one JSON object ``{kind: {mechanism: {"bitwise": .., "ratio_1": .., "ratio_100": ..}}, "load": ..}``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import copy  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

from asgard.attacks import PRIVILEGED_DIM  # noqa: E402
from asgard.deploy import OnboardPipeline, OnboardSpec  # noqa: E402
from asgard.methods.teacher import TeacherConfig, teacher_parts  # noqa: E402
from asgard.nets import (  # noqa: E402
    Activation,
    ActorCritic,
    ActorCriticConfig,
    ExpectedStateConfig,
    InputGroup,
    MonitorConfig,
    StudentEncoderConfig,
)
from asgard.nets.invariant import invariant_rows  # noqa: E402
from asgard.tasks.waypoint import OBS_DIM  # noqa: E402

SIZES = (1, 2, 7, 16, 64, 100, 128)
Step = Callable[..., torch.Tensor]


def _randomize(module: nn.Module) -> nn.Module:
    """Weights ~ 1/sqrt(fan in), small biases: O(1) activations; eval mode."""
    with torch.no_grad():
        for p in module.parameters():
            p.copy_(torch.randn_like(p) / p.shape[-1] ** 0.5 if p.ndim == 2 else torch.randn_like(p) * 0.1)
    return module.eval()


def _baseline_step(model: ActorCritic, obs: torch.Tensor, priv: torch.Tensor) -> torch.Tensor:
    return model.act_inference(obs, priv)


def _teacher_step(nets: nn.ModuleList, obs: torch.Tensor, priv: torch.Tensor, rec: torch.Tensor) -> torch.Tensor:
    model, head, monitor = nets
    obs_n, priv_n = model.normalize(obs, priv)
    latent = model.actor_features(obs_n, priv_n)
    return torch.cat((model.bound(model.action_mean(obs_n, priv_n)), monitor(latent, rec, head(latent))), -1)


def _onboard_step(pipe: OnboardPipeline, state: torch.Tensor, current: torch.Tensor, h: torch.Tensor,
                  c: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
    action, out, _, _ = pipe.policy(state, current, h, c, prev)
    return torch.cat((action, pipe.defend(out.mu, action + 0.3)), -1)


def networks() -> dict[str, tuple[nn.Module, Callable[..., torch.Tensor], tuple[torch.Tensor, ...]]]:
    """Per kind: the modules, the step function ``f(modules, *inputs)`` and 128 rows of random inputs."""
    torch.manual_seed(0)
    n = max(SIZES)
    baseline = _randomize(ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig()))
    parts = teacher_parts("asgard-teacher", OBS_DIM, PRIVILEGED_DIM, TeacherConfig())
    teacher = _randomize(nn.ModuleList([
        ActorCritic(OBS_DIM, PRIVILEGED_DIM, 4, ActorCriticConfig(actor_input=InputGroup.CUSTOM),
                    actor_features=parts.encoder), parts.head, parts.monitor]))
    spec = OnboardSpec(method="asgard-student", encoder=StudentEncoderConfig(), actor_hidden=(64, 64),
                       actor_activation=Activation.TANH, expected_state=ExpectedStateConfig(), monitor=MonitorConfig())
    onboard = _randomize(OnboardPipeline(spec))
    obs, priv = torch.randn(n, OBS_DIM) * 2, torch.randn(n, PRIVILEGED_DIM)
    return {
        "baseline": (baseline, _baseline_step, (obs, priv)),
        "teacher": (teacher, _teacher_step, (obs, priv, torch.randn(n, 4))),
        "onboard": (onboard, _onboard_step, (torch.randn(n, 12) * 2, torch.randn(n, 8), torch.randn(n, 1, 48),
                                             torch.randn(n, 1, 48), torch.randn(n, 4))),
    }


def mechanisms(module: nn.Module, step: Callable[..., torch.Tensor]) -> dict[str, Step]:
    """Each mechanism as a function of the inputs."""
    double = copy.deepcopy(module).double()

    def f64_raw(*x: torch.Tensor) -> torch.Tensor:
        return step(double, *(t.double() if t.is_floating_point() else t for t in x))

    def f64(*x: torch.Tensor) -> torch.Tensor:
        return f64_raw(*x).float()

    def no_mkldnn(*x: torch.Tensor) -> torch.Tensor:
        with torch.backends.mkldnn.flags(enabled=False):
            return step(module, *x)

    f32 = partial(step, module)
    out: dict[str, Step] = {"float32": f32, "float64": f64, "float64-raw": f64_raw, "mkldnn-off": no_mkldnn}
    for c in (1, 16, 64):
        out[f"chunk-{c}"] = partial(invariant_rows, f32, chunk=c)
    return out


@torch.no_grad()
def bitwise(fn: Step, inputs: tuple[torch.Tensor, ...]) -> bool:
    """Every row alone equals the same row inside batches of every size in SIZES."""
    alone = torch.cat([fn(*(t[i:i + 1] for t in inputs)) for i in range(inputs[0].shape[0])])
    return all(torch.equal(fn(*(t[:n] for t in inputs)), alone[:n]) for n in SIZES)


@torch.no_grad()
def median_us(fn: Step, inputs: tuple[torch.Tensor, ...], n: int, budget_s: float = 0.4) -> float:
    """Median time of ``fn`` on the first ``n`` rows, us (at least 5 calls, about ``budget_s`` of them)."""
    x = tuple(t[:n] for t in inputs)
    fn(*x)
    t0 = time.perf_counter()
    fn(*x)
    reps = max(5, min(300, int(budget_s / max(time.perf_counter() - t0, 1e-6))))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(*x)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6


def main() -> None:
    torch.set_num_threads(1)
    load0 = os.getloadavg()
    result: dict[str, dict[str, dict[str, float | bool]]] = {}
    print(f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(f"{'kind':9s} {'mechanism':11s} {'bitwise':7s} {'x (1 drone)':>11s} {'x (100)':>8s}   float32 us (1 / 100)")
    for kind, (module, step, inputs) in networks().items():
        mechs = mechanisms(module, step)
        base = {n: median_us(mechs["float32"], inputs, n) for n in (1, 100)}
        rows = {}
        for name, fn in mechs.items():
            rows[name] = {"bitwise": bitwise(fn, inputs),
                          **{f"ratio_{n}": median_us(fn, inputs, n) for n in (1, 100)}}
        base = {n: 0.5 * (base[n] + median_us(mechs["float32"], inputs, n)) for n in (1, 100)}
        for name, r in rows.items():
            r["ratio_1"] = float(r["ratio_1"]) / base[1]
            r["ratio_100"] = float(r["ratio_100"]) / base[100]
            print(f"{kind:9s} {name:11s} {'yes' if r['bitwise'] else 'no':7s} {r['ratio_1']:11.2f} "
                  f"{r['ratio_100']:8.2f}   {base[1]:.0f} / {base[100]:.0f}", flush=True)
        result[kind] = rows
    load1 = os.getloadavg()
    print(f"load average {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print(json.dumps({**result, "load": [load0[0], load1[0]]}))


if __name__ == "__main__":
    main()
