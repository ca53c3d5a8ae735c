"""Teacher-phase networks: the VAE encoder (losses, classifier, ActorCritic features), the expected-state head
(target by hand, with angle wrap-around) and the monitor (pass-through at init, learns to restore attacked
actions from an attack-aware latent), gradient routing, and config validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asgard.attacks.channels import NUM_ATTACK_CLASSES, attack_class
from asgard.errors import ConfigError
from asgard.nets import (
    ActorCritic,
    ActorCriticConfig,
    ExpectedStateConfig,
    ExpectedStateHead,
    FeatureModule,
    InputGroup,
    Monitor,
    MonitorConfig,
    TeacherEncoder,
    VAEEncoderConfig,
    gaussian_kl,
    mean_correction,
    monitor_diagnostics,
    monitor_loss,
    passthrough_error,
    restoration_error,
    vae_losses,
    wrap_angle,
)
from asgard.utils.config import from_plain, to_plain

torch.set_num_threads(1)

OBS_DIM, PRIV_DIM, ACT_DIM, LATENT_DIM = 19, 11, 4, 15
BIAS_RANGE = torch.tensor([4.0, 1.0, 5.0, 15.0])
"""Table 1's per-channel bias ranges (pitch, roll, thrust, gain), action units."""


# ----------------------------------------------------------------------------- synthetic data
def _privileged_batch(n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """x_t-like rows (bias(4), active, elapsed, duration, target mask(4)) and their attack-class labels.

    Classes are drawn uniformly; times are in minutes to keep the inputs O(1), as a normaliser would.
    """
    cls = torch.randint(0, NUM_ATTACK_CLASSES, (n,), generator=g)
    mask = torch.zeros(n, 4, dtype=torch.bool)
    single = (cls >= 1) & (cls <= 4)
    mask[single, (cls[single] - 1)] = True
    multi = cls == 5
    k = int(multi.sum())  # "multi": a random set of 2, 3 or 4 channels
    rank = torch.rand(k, 4, generator=g).argsort(dim=1).argsort(dim=1)  # (k, 4) random permutation ranks
    mask[multi] = rank < torch.randint(2, 5, (k, 1), generator=g)
    active = mask.any(dim=1)
    bias = (2.0 * torch.rand(n, 4, generator=g) - 1.0) * BIAS_RANGE * mask
    duration = torch.rand(n, generator=g) * 2.5 * active
    elapsed = torch.rand(n, generator=g) * duration
    priv = torch.cat((bias, active[:, None].float(), elapsed[:, None], duration[:, None], mask.float()), dim=1)
    labels = torch.from_numpy(attack_class(mask.numpy()))
    return priv, labels


def _obs_batch(n: int, g: torch.Generator) -> torch.Tensor:
    """Normalised-observation-like rows of low intrinsic dimension (8 factors), so a 15-d VAE can fit them."""
    mix = torch.randn(8, OBS_DIM, generator=torch.Generator().manual_seed(123)) / math.sqrt(8.0)
    return torch.randn(n, 8, generator=g) @ mix + 0.05 * torch.randn(n, OBS_DIM, generator=g)


def _monitor_batch(n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    """Clean actions in [-1, 1]; half the rows get a Table-1 bias on one random channel; the latent carries
    the bias vector (an attack-aware latent) plus 11 uninformative dims."""
    clean = 2.0 * torch.rand(n, ACT_DIM, generator=g) - 1.0
    attacked = torch.rand(n, generator=g) < 0.5
    channel = torch.randint(0, ACT_DIM, (n,), generator=g)
    bias = torch.zeros(n, ACT_DIM)
    rows = torch.arange(n)
    bias[rows, channel] = (2.0 * torch.rand(n, generator=g) - 1.0) * BIAS_RANGE[channel]
    bias = bias * attacked[:, None]
    latent = torch.cat((bias, torch.randn(n, LATENT_DIM - ACT_DIM, generator=g)), dim=1)
    expected = 0.5 * torch.randn(n, 12, generator=g)
    return {
        "clean": clean, "received": clean + bias, "attacked": attacked, "latent": latent, "expected": expected,
    }  # fmt: skip


# ----------------------------------------------------------------------------- monitor
def test_monitor_loss_kinds_by_hand():
    pred, clean = torch.tensor([[0.5, -1.0], [0.0, 2.0]]), torch.tensor([[0.0, 0.0], [0.0, 1.0]])
    # residuals 0.5, -1, 0, 1
    assert float(monitor_loss(pred, clean)) == pytest.approx((0.25 + 1 + 0 + 1) / 4)
    assert float(monitor_loss(pred, clean, "l1")) == pytest.approx((0.5 + 1 + 0 + 1) / 4)
    with pytest.raises(ConfigError, match=r"kind='huber' is unknown; allowed: \['mse', 'l1'\]"):
        monitor_loss(pred, clean, "huber")


def test_untrained_residual_monitor_passes_actions_through_exactly() -> None:
    torch.manual_seed(0)
    monitor = Monitor(LATENT_DIM)
    b = _monitor_batch(64, torch.Generator().manual_seed(1))
    out = monitor(b["latent"], b["received"], b["expected"])
    assert out.shape == (64, ACT_DIM), f"monitor output shape {tuple(out.shape)}, expected (64, 4)"
    assert torch.equal(out, b["received"]), "a zero-initialised residual monitor must return the received action"
    assert float(restoration_error(out, b["received"], b["clean"], b["attacked"])) == pytest.approx(1.0), (
        "pass-through must have restoration error exactly 1 (no correction)"
    )
    direct = Monitor(LATENT_DIM, cfg=MonitorConfig(residual=False))
    assert not torch.equal(direct(b["latent"], b["received"], b["expected"]), b["received"]), (
        "a non-residual monitor is not the identity at init (sanity check of the residual flag)"
    )


def test_monitor_learns_to_restore_attacked_actions_and_passes_clean_ones() -> None:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(2)
    monitor = Monitor(LATENT_DIM)
    opt = torch.optim.Adam(monitor.parameters(), lr=3e-3)
    held_out = _monitor_batch(4096, torch.Generator().manual_seed(99))

    def evaluate() -> tuple[float, float]:
        with torch.no_grad():
            pred = monitor(held_out["latent"], held_out["received"], held_out["expected"])
        restore = float(restoration_error(pred, held_out["received"], held_out["clean"], held_out["attacked"]))
        passthrough = float(passthrough_error(pred, held_out["received"], held_out["attacked"]))
        return restore, passthrough

    restore_before, _ = evaluate()
    for _ in range(400):
        b = _monitor_batch(512, g)
        loss = monitor_loss(monitor(b["latent"], b["received"], b["expected"]), b["clean"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    restore_after, passthrough_after = evaluate()
    assert restore_after < restore_before / 10, (
        f"restoration error fell only from {restore_before:.3f} to {restore_after:.3f}; expected a tenfold drop"
    )
    assert passthrough_after < 0.05, f"clean-row pass-through error {passthrough_after:.3f} action units (> 0.05)"
    with torch.no_grad():
        pred = monitor(held_out["latent"], held_out["received"], held_out["expected"])
    diag = monitor_diagnostics(pred, held_out["received"], held_out["clean"], held_out["attacked"])
    expected_keys = {"monitor_restore_ratio", "monitor_passthrough_err"} | {
        f"monitor_clean_correction_{c}" for c in ("pitch", "roll", "thrust", "gain")
    }
    assert set(diag) == expected_keys, f"diagnostic keys {sorted(diag)}"
    assert all(not v.requires_grad for v in diag.values()), "diagnostics must be detached"
    bias = mean_correction(pred, held_out["received"], held_out["attacked"])
    assert bias.shape == (ACT_DIM,) and float(bias.abs().max()) < 0.05, f"systematic clean-row correction {bias}"


def test_untrained_gated_monitor_is_a_near_pass_through() -> None:
    torch.manual_seed(0)
    monitor = Monitor(LATENT_DIM, cfg=MonitorConfig(gated=True))
    b = _monitor_batch(64, torch.Generator().manual_seed(1))
    out = monitor(b["latent"], b["received"], b["expected"])
    anchor = monitor.anchor(b["latent"], b["expected"])
    moved = (out - b["received"]).abs()
    gap = (anchor - b["received"]).abs()
    # near the anchor (clean rows: a gap of at most ~4 units / gate_scale 0.1) the gate is ~sigmoid(-4)
    rows = ~b["attacked"]
    worst = float((moved / gap)[rows].max())
    assert bool(torch.all(moved[rows] <= 0.05 * gap[rows] + 1e-6)), f"untrained gate moved a clean action {worst:.3f}"
    with pytest.raises(ConfigError, match="anchor"):
        Monitor(LATENT_DIM).anchor(b["latent"], b["expected"])


def _policy_batch(n: int, g: torch.Generator, channel: int) -> dict[str, torch.Tensor]:
    """A latent from which the clean action follows (clean = tanh(2 z W), as a policy's action follows its
    latent), and half the rows attacked on ``channel`` with a bias of at least a fifth of its Table 1 range."""
    w = torch.randn(LATENT_DIM, ACT_DIM, generator=torch.Generator().manual_seed(5)) / math.sqrt(LATENT_DIM)
    latent = torch.randn(n, LATENT_DIM, generator=g)
    clean = torch.tanh(2.0 * latent @ w)
    attacked = torch.rand(n, generator=g) < 0.5
    b = (2.0 * torch.rand(n, generator=g) - 1.0) * BIAS_RANGE[channel]
    bias = torch.zeros(n, ACT_DIM)
    bias[:, channel] = torch.sign(b) * b.abs().clamp_min(0.2 * float(BIAS_RANGE[channel])) * attacked
    return {"latent": latent, "clean": clean, "received": clean + bias, "attacked": attacked,
            "expected": torch.zeros(n, 12)}


def _train_on_channel(cfg: MonitorConfig, channel: int, steps: int = 600) -> Monitor:
    torch.manual_seed(0)
    monitor = Monitor(LATENT_DIM, cfg=cfg)
    opt = torch.optim.Adam(monitor.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        b = _policy_batch(256, g, channel)
        loss = monitor_loss(monitor(b["latent"], b["received"], b["expected"]), b["clean"])
        if cfg.gated:
            loss = loss + monitor_loss(monitor.anchor(b["latent"], b["expected"]), b["clean"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    return monitor


def test_gated_monitor_trained_on_one_channel_restores_unseen_channels_and_passes_clean_actions() -> None:
    """The gated form's claim (nets/monitor.py): its gate is one function of the gap on every channel, so training
    on pitch biases alone teaches it to restore thrust and gain biases too; the residual form, trained the same
    way, leaves the unseen channels' biases in place (the contrast shows the test can fail)."""
    gated = _train_on_channel(MonitorConfig(gated=True), channel=0)
    residual = _train_on_channel(MonitorConfig(), channel=0)
    for channel, name in ((0, "pitch (trained)"), (2, "thrust (unseen)"), (3, "gain (unseen)")):
        b = _policy_batch(4096, torch.Generator().manual_seed(9), channel)
        with torch.no_grad():
            pred_g = gated(b["latent"], b["received"], b["expected"])
            pred_r = residual(b["latent"], b["received"], b["expected"])
        ratio_g = float(restoration_error(pred_g, b["received"], b["clean"], b["attacked"]))
        ratio_r = float(restoration_error(pred_r, b["received"], b["clean"], b["attacked"]))
        assert ratio_g < 0.1, f"gated monitor left {ratio_g:.3f} of the {name} bias (expected < 0.1)"
        if channel != 0:
            assert ratio_r > 0.9, f"residual monitor restored the unseen {name} channel ({ratio_r:.3f}); the contrast"
    passthrough = float(passthrough_error(pred_g, b["received"], b["attacked"]))
    assert passthrough < 0.005, f"gated monitor moves clean actions by {passthrough:.4f} action units (> 0.005)"


def test_monitor_diagnostics_handle_missing_rows() -> None:
    b = _monitor_batch(16, torch.Generator().manual_seed(3))
    none_attacked = torch.zeros(16, dtype=torch.bool)
    assert math.isnan(float(restoration_error(b["clean"], b["clean"], b["clean"], none_attacked))), (
        "restoration error without attacked rows must be NaN"
    )
    diag = monitor_diagnostics(b["clean"], b["clean"], b["clean"], none_attacked)
    assert "monitor_restore_ratio" not in diag and "monitor_passthrough_err" in diag, (
        f"keys without attacked rows: {sorted(diag)}"
    )
    with pytest.raises(ConfigError, match="attacked mask"):
        restoration_error(b["clean"], b["clean"], b["clean"], none_attacked[:3])


# ----------------------------------------------------------------------------- expected-state head
def test_expected_state_target_by_hand_with_angle_wrap() -> None:
    head = ExpectedStateHead(LATENT_DIM)
    s_t = torch.zeros(1, 12)
    s_next = torch.zeros(1, 12)
    s_t[0, 3], s_next[0, 3] = -3.1, 3.1  # roll crosses -pi: true change -(2 pi - 6.2)
    s_t[0, 5], s_next[0, 5] = 3.1, -3.1  # yaw crosses +pi: true change +(2 pi - 6.2)
    s_next[0, 0] = 0.005  # x: +5 mm
    s_next[0, 2] = -0.02  # z: -2 cm
    s_next[0, 6] = 0.04  # vx: +0.04 m/s
    s_t[0, 11], s_next[0, 11] = 1.0, 0.5  # wz: -0.5 rad/s
    wrap = 2.0 * math.pi - 6.2
    expected = torch.zeros(1, 12)
    expected[0, 0] = 0.005 / 0.01
    expected[0, 2] = -0.02 / 0.01
    expected[0, 3] = -wrap / 0.02
    expected[0, 5] = wrap / 0.02
    expected[0, 6] = 0.04 / 0.02
    expected[0, 11] = -0.5 / 1.0
    target = head.target(s_t, s_next)
    assert torch.allclose(target, expected, atol=1e-4), f"target {target.tolist()} != {expected.tolist()}"
    back = head.next_state(s_t, target)
    assert torch.allclose(back, s_next, atol=1e-5), f"next_state(target) {back.tolist()} != {s_next.tolist()}"
    w = wrap_angle(torch.tensor([0.5, 4.0, -4.0, 7.0]))
    assert torch.allclose(w, torch.tensor([0.5, 4.0 - 2 * math.pi, 2 * math.pi - 4.0, 7.0 - 2 * math.pi])), (
        f"wrap_angle gave {w.tolist()}"
    )
    assert bool(((w >= -math.pi) & (w < math.pi)).all()), "wrapped angles must lie in [-pi, pi)"
    pred = head(torch.randn(5, LATENT_DIM))
    assert pred.shape == (5, 12), f"head output shape {tuple(pred.shape)}, expected (5, 12)"
    assert float(head.loss(torch.ones(2, 12), torch.zeros(2, 12))) == pytest.approx(1.0), "loss must be plain MSE"


# ----------------------------------------------------------------------------- VAE encoder
def test_vae_kl_matches_closed_form() -> None:
    mu = torch.tensor([[0.0, 0.0], [1.0, -2.0]])
    logvar = torch.tensor([[0.0, 0.0], [math.log(4.0), 0.0]])
    q = torch.distributions.Normal(mu, torch.exp(0.5 * logvar))
    p = torch.distributions.Normal(torch.zeros(2, 2), torch.ones(2, 2))
    ref = torch.distributions.kl_divergence(q, p).sum(-1)
    assert torch.allclose(gaussian_kl(mu, logvar), ref), f"KL {gaussian_kl(mu, logvar)} != {ref}"
    assert float(gaussian_kl(mu, logvar)[0]) == 0.0, "KL of N(0, I) to itself must be 0"


def _train(enc: TeacherEncoder, obs: torch.Tensor, priv: torch.Tensor, labels: torch.Tensor, steps: int) -> None:
    opt = torch.optim.Adam(enc.parameters(), lr=1e-3)
    for _ in range(steps):
        loss = sum(enc.losses(obs, priv, labels).losses.values())
        opt.zero_grad()
        loss.backward()
        opt.step()


def test_vae_reconstruction_and_kl_fall_with_training() -> None:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(4)
    obs = _obs_batch(256, g)
    priv, labels = _privileged_batch(256, g)

    enc = TeacherEncoder(OBS_DIM, PRIV_DIM)
    before = enc.losses(obs, priv, labels)
    assert set(before.losses) == {"vae_recon", "vae_kl", "attack_ce"}, f"loss keys {sorted(before.losses)}"
    assert "attack_acc" in before.diagnostics and "attack_acc" not in before.losses, "accuracy is a diagnostic only"
    assert all(not v.requires_grad for v in before.diagnostics.values()), "diagnostics must be detached"
    assert all(v.requires_grad for v in before.losses.values()), "loss terms must carry gradients"
    _train(enc, obs, priv, labels, 300)
    torch.manual_seed(1)
    after = enc.losses(obs, priv, labels)
    r0, r1 = float(before.diagnostics["vae_recon_mse"]), float(after.diagnostics["vae_recon_mse"])
    assert r1 < r0 / 3, f"reconstruction MSE fell only from {r0:.3f} to {r1:.3f} (expected at least 3x)"

    # The KL term alone (recon and class weights 0) must pull q toward N(0, I).
    enc_kl = TeacherEncoder(OBS_DIM, PRIV_DIM, VAEEncoderConfig(kl_weight=1.0, recon_weight=0.0, class_weight=0.0))
    k0 = float(enc_kl.losses(obs, priv, labels).diagnostics["vae_kl_nats"])
    _train(enc_kl, obs, priv, labels, 150)
    k1 = float(enc_kl.losses(obs, priv, labels).diagnostics["vae_kl_nats"])
    assert k1 < k0 / 10, f"KL fell only from {k0:.3f} to {k1:.3f} nats (expected at least 10x)"
    weighted = enc.losses(obs, priv, labels)
    kl_term, kl_nats = weighted.losses["vae_kl"].item(), weighted.diagnostics["vae_kl_nats"].item()
    assert kl_term == pytest.approx(1e-3 * kl_nats), f"vae_kl={kl_term} must be the KL {kl_nats} times kl_weight"


def test_attack_classifier_reaches_high_accuracy() -> None:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(5)
    enc = TeacherEncoder(OBS_DIM, PRIV_DIM)
    opt = torch.optim.Adam(enc.parameters(), lr=1e-3)
    for _ in range(300):
        obs = _obs_batch(256, g)
        priv, labels = _privileged_batch(256, g)
        loss = sum(enc.losses(obs, priv, labels).losses.values())
        opt.zero_grad()
        loss.backward()
        opt.step()
    g_test = torch.Generator().manual_seed(77)
    obs, (priv, labels) = _obs_batch(2048, g_test), _privileged_batch(2048, g_test)
    acc = float(enc.losses(obs, priv, labels).diagnostics["attack_acc"])
    assert acc > 0.95, f"held-out attack-class accuracy {acc:.3f} (expected > 0.95)"


def test_encoder_forward_is_deterministic_mean_and_flag_drops_privileged() -> None:
    torch.manual_seed(0)
    enc = TeacherEncoder(OBS_DIM, PRIV_DIM)
    obs, priv = torch.randn(8, OBS_DIM), torch.randn(8, PRIV_DIM)
    out = enc.encode(obs, priv)
    assert torch.equal(enc(obs, priv), enc(obs, priv)), "forward must be deterministic"
    assert torch.equal(enc(obs, priv), out.mu), "forward must return the mean latent"
    assert not torch.equal(out.z, out.mu), "encode must draw a reparameterised sample"
    shapes = [tuple(t.shape) for t in out]
    assert shapes == [(8, 15), (8, 15), (8, 15), (8, 30), (8, 6)], f"VAEOutput shapes {shapes}"
    obs_only = TeacherEncoder(OBS_DIM, 0, VAEEncoderConfig(use_privileged=False))
    assert obs_only.in_dim == OBS_DIM, f"obs-only encoder input size {obs_only.in_dim}"
    a = obs_only(obs, torch.zeros(8, 0))
    b = obs_only(obs, torch.randn(8, 3))
    assert torch.equal(a, b), "with use_privileged=False the privileged input must be ignored"
    with pytest.raises(ConfigError, match="target_input"):
        vae_losses(out, torch.zeros(8, 29), torch.zeros(8, dtype=torch.long), enc.cfg)
    with pytest.raises(ConfigError, match="labels"):
        vae_losses(out, enc.encoder_input(obs, priv), torch.zeros(8), enc.cfg)


def test_teacher_encoder_plugs_into_actor_critic() -> None:
    torch.manual_seed(0)
    enc = TeacherEncoder(OBS_DIM, PRIV_DIM)
    assert isinstance(enc, FeatureModule), "TeacherEncoder must satisfy the FeatureModule protocol"
    ac = ActorCritic(OBS_DIM, PRIV_DIM, ACT_DIM, ActorCriticConfig(actor_input=InputGroup.CUSTOM), actor_features=enc)
    assert ac.actor[0].in_features == LATENT_DIM, "the actor MLP must read the 15-d latent"
    assert any(p is enc.posterior[0].weight for p in ac.parameters()), "encoder params must be the model's"
    obs, priv = torch.randn(32, OBS_DIM), torch.randn(32, PRIV_DIM)
    act = ac.act_inference(obs, priv)
    assert act.shape == (32, ACT_DIM), f"act_inference shape {tuple(act.shape)}, expected (32, 4)"
    assert float(act.abs().max()) <= 1.0, "actions must be clipped to [-1, 1]"
    obs_n, priv_n = ac.normalize(obs, priv)
    m1, v1 = ac.mean_and_value(obs_n, priv_n)
    m2, _ = ac.mean_and_value(obs_n, priv_n)
    assert torch.equal(m1, m2), "the action mean (hence PPO's log-prob) must be deterministic"
    assert v1.shape == (32,), f"value shape {tuple(v1.shape)}"
    raw = ac.sample(m1.detach())
    (-ac.log_prob(raw, m1).mean()).backward()
    grad = enc.posterior[0].weight.grad
    assert grad is not None and float(grad.abs().sum()) > 0, "the PPO loss must train the encoder"


# ----------------------------------------------------------------------------- gradient routing
def _all_grads_none_or_zero(module: torch.nn.Module) -> bool:
    return all(p.grad is None or float(p.grad.abs().sum()) == 0.0 for p in module.parameters())


def test_monitor_and_state_losses_do_not_reach_the_encoder() -> None:
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(6)
    obs, (priv, _) = _obs_batch(32, g), _privileged_batch(32, g)
    b = _monitor_batch(32, g)

    # Default configs: the heads detach their inputs.
    enc, head, monitor = TeacherEncoder(OBS_DIM, PRIV_DIM), ExpectedStateHead(LATENT_DIM), Monitor(LATENT_DIM)
    latent = enc(obs, priv)
    expected = head(latent)
    loss = monitor_loss(monitor(latent, b["received"], expected), b["clean"]) + head.loss(expected, b["expected"])
    loss.backward()
    assert _all_grads_none_or_zero(enc), "monitor/state losses must leave the encoder's grads None or zero"
    assert all(p.grad is not None for p in monitor.parameters()), "the monitor loss must train the monitor"
    assert all(p.grad is not None for p in head.parameters()), "the state loss must train the head"

    # Without the flag, an explicit latent.detach() does the same; without either, gradients do reach it.
    cfg = MonitorConfig(detach_inputs=False, residual=False)
    enc2, monitor2 = TeacherEncoder(OBS_DIM, PRIV_DIM), Monitor(LATENT_DIM, cfg=cfg)
    latent2 = enc2(obs, priv)
    monitor_loss(monitor2(latent2.detach(), b["received"], b["expected"]), b["clean"]).backward()
    assert _all_grads_none_or_zero(enc2), "a monitor loss on latent.detach() must not reach the encoder"
    monitor_loss(monitor2(latent2, b["received"], b["expected"]), b["clean"]).backward()
    assert not _all_grads_none_or_zero(enc2), "with detach_inputs=False and no detach the encoder gets gradients"


# ----------------------------------------------------------------------------- config validation
@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: VAEEncoderConfig(latent_dim=-1), "latent_dim"),
        (lambda: VAEEncoderConfig(latent_dim=0), "latent_dim"),
        (lambda: VAEEncoderConfig(hidden=(128, -4)), "hidden"),
        (lambda: VAEEncoderConfig(decoder_hidden=(0,)), "decoder_hidden"),
        (lambda: VAEEncoderConfig(kl_weight=-0.1), "kl_weight"),
        (lambda: VAEEncoderConfig(class_weight=float("nan")), "class_weight"),
        (lambda: VAEEncoderConfig(num_classes=1), "num_classes"),
        (lambda: VAEEncoderConfig(activation="sigmoid"), "activation"),
        (lambda: from_plain(VAEEncoderConfig, {"latent": 15}), "allowed fields"),
        (lambda: TeacherEncoder(OBS_DIM, 0), "use_privileged"),
        (lambda: TeacherEncoder(-3, PRIV_DIM), "obs_dim"),
        (lambda: ExpectedStateConfig(delta_scale=(0.01,) * 11), "delta_scale"),
        (lambda: ExpectedStateConfig(delta_scale=(0.01,) * 11 + (0.0,)), "delta_scale"),
        (lambda: ExpectedStateConfig(hidden=(-1,)), "hidden"),
        (lambda: ExpectedStateHead(-15), "latent_dim"),
        (lambda: MonitorConfig(action_scale=0.0), "action_scale"),
        (lambda: MonitorConfig(hidden=(64, 0)), "hidden"),
        (lambda: MonitorConfig(residual="yes"), "residual"),
        (lambda: MonitorConfig(gated=True, residual=False), "gated"),
        (lambda: MonitorConfig(gate_scale=0.0), "gate_scale"),
        (lambda: MonitorConfig(gate_hidden=(0,)), "gate_hidden"),
        (lambda: Monitor(-1), "latent_dim"),
    ],
)
def test_bad_config_raises_config_error_naming_the_field(build, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        build()


def test_configs_round_trip_through_dicts() -> None:
    for cfg in (
        VAEEncoderConfig(latent_dim=8, activation="tanh"),
        ExpectedStateConfig(delta_scale=tuple(np.linspace(0.1, 1.2, 12))),
        MonitorConfig(action_scale=2.0, residual=False),
    ):
        again = from_plain(type(cfg), to_plain(cfg))
        assert again == cfg, f"{type(cfg).__name__} does not round-trip: {cfg} -> {again}"


# ----------------------------------------------------------------------------- the posterior reuse
def _counting_encoder() -> tuple[TeacherEncoder, list[int]]:
    torch.manual_seed(0)
    enc = TeacherEncoder(20, 11)
    calls = [0]
    enc.posterior.register_forward_hook(lambda *_: calls.__setitem__(0, calls[0] + 1))
    return enc, calls


def test_the_posterior_of_a_forward_is_reused_by_encode_with_the_same_gradients():
    obs, priv = torch.randn(32, 20), torch.randn(32, 11)
    enc, calls = _counting_encoder()

    def grads(separate: bool) -> list[torch.Tensor]:
        enc.zero_grad()
        mu = enc(obs, priv)
        if separate:
            enc._last = None  # forget it: encode computes its own pass
        out = enc.encode(obs, priv)
        (mu.pow(2).sum() + out.logvar.sum() + out.class_logits.sum()).backward()
        return [p.grad.clone() for p in enc.posterior.parameters()]

    reused = grads(separate=False)
    assert calls[0] == 1, "encode on the same inputs and weights reuses the forward's posterior"
    separate = grads(separate=True)
    assert calls[0] == 3
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(reused, separate, strict=True)), \
        "reusing the posterior gives the gradients of two separate passes"
    assert float(reused[0].abs().sum()) > 0


def test_the_posterior_is_recomputed_after_a_weight_or_input_change_and_a_graph_is_handed_out_once():
    obs, priv = torch.randn(8, 20), torch.randn(8, 11)
    enc, calls = _counting_encoder()
    enc(obs, priv).sum().backward()
    with torch.no_grad():
        enc.posterior[0].weight.add_(0.1)  # an optimiser step changes weights in place
    moved = enc(obs, priv)
    assert calls[0] == 2, "changed weights: computed again"
    enc._last = None
    assert torch.allclose(moved, enc(obs, priv)), "the recomputed latent is that of the new weights"
    enc(obs, priv).sum().backward()  # reuses the graph once ...
    enc(obs, priv).sum().backward()  # ... then computes a new one (a second backward would otherwise fail)
    with torch.no_grad():
        a = enc(obs, priv)
        obs.add_(1.0)  # new values in the same tensor
        b = enc(obs, priv)
        c = enc(obs, priv)
    assert not torch.allclose(a, b) and c is b, "in-place input change: recomputed; no-grad reuse is repeatable"
    with torch.no_grad():
        d = enc(obs, priv)
    assert not d.requires_grad and enc(obs, priv).requires_grad, "a no-grad latent never enters a graph"


def test_an_elu_mlp_with_in_place_activations_matches_the_plain_one_in_value_and_gradient():
    from asgard.nets.actor_critic import Activation, mlp

    torch.manual_seed(0)
    fast = mlp(31, (64, 64), 30, Activation.ELU)
    plain = torch.nn.Sequential(*[torch.nn.ELU() if isinstance(m, torch.nn.ELU) else m for m in fast])
    assert any(isinstance(m, torch.nn.ELU) and m.inplace for m in fast), "the ELUs run in place"
    x = torch.randn(256, 31) * 3
    grads = []
    for net in (fast, plain):
        net.zero_grad()
        out = net(x)
        out.pow(2).sum().backward()
        grads.append((out.detach(), [p.grad.clone() for p in net.parameters()]))
    assert torch.equal(grads[0][0], grads[1][0]), "the same forward values"
    # equal up to float32 rounding of the summed products, judged on each gradient's own scale (an element-wise
    # atol fails on small entries of an O(100) gradient when the backward kernels sum in another order)
    for a, b in zip(grads[0][1], grads[1][1], strict=True):
        err = float((a - b).abs().max() / b.abs().max())
        assert err < 1e-6, f"in-place ELU gradients differ by {err:.1e} of their scale"
