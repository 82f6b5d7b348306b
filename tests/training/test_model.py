"""Step2Motion models, losses, DDIM sampler, augmentation and normalisation (training/s2m/model.py, data.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")



from s2m.baselines import GRAVITY_M_S2, double_integration
from s2m.data import ACC_XY, DataConfig, compute_stats, synthetic_split, to_model_frame, yaw_rotate
from s2m.model import (
    DISP_INPUTS,
    IMU_CHANNELS,
    INSOLE_GROUPS,
    POSE_DIM,
    DispConfig,
    PoseConfig,
    S2MDenoiser,
    build_disp_model,
    build_pose_model,
    ddim_sample,
    ddim_timesteps,
    displacement_loss,
    masked_mae,
    pose_loss,
)

from edge.errors import ConfigError
from edge.model_frame import window_heading_rad
from edge.skeleton import NUM_JOINTS

B, W = 3, 12
SMALL = {"window": W, "d_model": 32, "d_ff": 48, "dropout": 0.0, "mlp_hidden": 64}


def _inputs(seed: int = 0, dim: int = 66) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(B, W, dim, generator=g), torch.randint(0, 200, (B,), generator=g), torch.randn(B, W, 50, generator=g)


@pytest.mark.parametrize("kind", ["s2m", "s2m_std_xattn", "mlp", "transformer"])
def test_pose_model_every_kind_maps_window_to_pose_window(kind: str) -> None:
    model = build_pose_model(PoseConfig(kind=kind, **SMALL))  # type: ignore[arg-type]
    x_t, t, ins = _inputs()
    out = model(x_t, t, ins) if kind.startswith("s2m") else model(ins)
    assert out.shape == (B, W, 3 * NUM_JOINTS) and torch.isfinite(out).all()


def test_pose_model_combined_disp_carries_69_channels() -> None:
    model = build_pose_model(PoseConfig(combined_disp=True, **SMALL))
    x_t, t, ins = _inputs(dim=69)
    assert model(x_t, t, ins).shape == (B, W, 69)


@pytest.mark.parametrize("kind", ["transformer", "mlp"])
@pytest.mark.parametrize("inputs", ["imu", "pressure", "pressure_imu"])
def test_disp_model_every_kind_and_input_set_outputs_3d_per_frame(kind: str, inputs: str) -> None:
    model = build_disp_model(DispConfig(kind=kind, inputs=inputs, **SMALL))  # type: ignore[arg-type]
    assert model is not None
    n_in = {"imu": 12, "pressure": 38, "pressure_imu": 50}[inputs]
    assert len(DISP_INPUTS[inputs]) == n_in
    assert model(torch.randn(B, W, n_in)).shape == (B, W, 3)


def test_disp_double_integration_is_not_a_torch_model_and_integrates_constant_acc() -> None:
    assert build_disp_model(DispConfig(kind="double_integration", **SMALL)) is None
    ins = np.zeros((2, W, 50), np.float32)
    ins[..., 16], ins[..., 41] = 0.5, 0.5  # both feet 0.5 g forward
    d = double_integration(ins, fps=30.0)
    assert d.shape == (2, W, 3)
    k = np.arange(1, W + 1)
    np.testing.assert_allclose(d[0, :, 0], 0.5 * GRAVITY_M_S2 * k / 30.0**2, rtol=1e-5)
    np.testing.assert_allclose(d[..., 1:], 0.0)


def test_insole_groups_partition_the_50_channels_into_8_paper_groups() -> None:
    flat = sorted(c for g in INSOLE_GROUPS for c in g)
    assert flat == list(range(50))
    assert [len(g) for g in INSOLE_GROUPS] == [8, 8, 6, 3] * 2
    assert INSOLE_GROUPS[0] == tuple(range(8, 16)) and INSOLE_GROUPS[1] == tuple(range(0, 8))  # toe, heel
    assert IMU_CHANNELS == (*range(16, 22), *range(41, 47))


def test_insole_mha_head_h_sees_only_sensor_group_h() -> None:
    model = S2MDenoiser(PoseConfig(**SMALL)).eval()
    _, _, ins = _inputs()
    ins2 = ins.clone()
    ins2[..., list(INSOLE_GROUPS[5])] += 3.0  # right heel only
    for (k1, v1), (k2, v2) in zip(model.encode_condition(ins).kv, model.encode_condition(ins2).kv):
        changed = [h for h in range(8) if not torch.allclose(k1[:, h], k2[:, h]) or not torch.allclose(v1[:, h], v2[:, h])]
        assert changed == [5]
    std = S2MDenoiser(PoseConfig(kind="s2m_std_xattn", **SMALL)).eval()
    (k1, _), (k2, _) = std.encode_condition(ins).kv[0], std.encode_condition(ins2).kv[0]
    assert all(not torch.allclose(k1[:, h], k2[:, h]) for h in range(8))  # standard: all heads see everything


def test_cond_tokens_put_the_insoles_on_every_body_part_token_and_keep_the_heads_apart() -> None:
    model = S2MDenoiser(PoseConfig(cond_tokens=True, **SMALL)).eval()
    _, _, ins = _inputs()
    ins2 = ins.clone()
    ins2[:, 4, list(INSOLE_GROUPS[5])] += 3.0  # right heel, frame 4 only
    with torch.no_grad():
        c1, c2 = model.encode_condition(ins), model.encode_condition(ins2)
    assert c1.tokens is not None and c2.tokens is not None and c1.tokens.shape == (B, 3 * W, 32)
    moved = (c1.tokens - c2.tokens).abs().amax(dim=(0, 2)).view(3, W) > 0  # (part, frame)
    assert moved[:, 4].all() and not moved[:, [f for f in range(W) if f != 4]].any()  # per frame, every part
    heads = [h for h in range(8) if not torch.allclose(c1.kv[0][0][:, h], c2.kv[0][0][:, h])]
    assert heads == [5]  # the insole MHA is unchanged by the token path
    assert S2MDenoiser(PoseConfig(**SMALL)).encode_condition(ins).tokens is None  # the paper's model: off


@pytest.mark.parametrize("kind", ["s2m", "s2m_std_xattn"])
@pytest.mark.parametrize("inputs", ["pressure", "imu"])
def test_pose_input_ablation_ignores_the_left_out_sensors(kind: str, inputs: str) -> None:
    model = build_pose_model(PoseConfig(kind=kind, inputs=inputs, **SMALL)).eval()  # type: ignore[arg-type]
    x_t, t, ins = _inputs()
    imu = list(INSOLE_GROUPS[2] + INSOLE_GROUPS[6])
    other = [c for c in range(50) if c not in imu]
    left_out, kept = (imu, other) if inputs == "pressure" else (other, imu)
    ins_out, ins_kept = ins.clone(), ins.clone()
    ins_out[..., left_out] += 3.0
    ins_kept[..., kept] += 3.0
    with torch.no_grad():
        base = model(x_t, t, ins)
        assert torch.allclose(model(x_t, t, ins_out), base)  # left-out channels change nothing
        assert not torch.allclose(model(x_t, t, ins_kept), base)


def test_pose_input_ablation_is_for_diffusion_kinds_only() -> None:
    with pytest.raises(ConfigError, match="pose.inputs"):
        PoseConfig(kind="transformer", inputs="imu", **SMALL)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="pose.inputs"):
        PoseConfig(inputs="gyro", **SMALL)  # type: ignore[arg-type]


def test_displacement_loss_matches_hand_computed_eq7() -> None:
    g = torch.Generator().manual_seed(3)
    pred, target = torch.randn(2, 5, 3, generator=g), torch.randn(2, 5, 3, generator=g)
    lam, Wn = 0.001, 5
    mse = ((pred - target) ** 2).mean().item()
    cum = 0.0
    for k in range(1, Wn + 1):  # (lambda / W) * sum_k MSE(sum_{i<=k} d, sum_{i<=k} d_hat)
        cum += ((pred[:, :k].sum(1) - target[:, :k].sum(1)) ** 2).mean().item()
    expected = mse + lam / Wn * cum
    assert displacement_loss(pred, target, lam).item() == pytest.approx(expected, rel=1e-6)
    assert displacement_loss(pred, target, 0.0).item() == pytest.approx(mse, rel=1e-6)
    assert expected > mse * (1 + 1e-4)  # the cumsum term is not negligible in this case


def test_displacement_loss_on_a_padded_window_scores_only_its_take() -> None:
    """valid (a prefix: a short take padded to the window) -> the loss of the prefix alone, whatever the padding."""
    g = torch.Generator().manual_seed(4)
    pred, target = torch.randn(2, 8, 3, generator=g), torch.randn(2, 8, 3, generator=g)
    valid = torch.arange(8)[None, :].expand(2, 8) < 5
    prefix = displacement_loss(pred[:, :5], target[:, :5], 0.001)
    assert displacement_loss(pred, target, 0.001, valid).item() == pytest.approx(prefix.item(), rel=1e-6)
    noisy = pred.clone()
    noisy[:, 5:] += 100.0
    assert displacement_loss(noisy, target, 0.001, valid).item() == pytest.approx(prefix.item(), rel=1e-6)
    assert displacement_loss(pred, target, 0.001, torch.ones(2, 8, dtype=torch.bool)).item() == pytest.approx(
        displacement_loss(pred, target, 0.001).item(), rel=1e-6)  # fmt: skip


def test_masked_mae_ignores_unweighted_frames() -> None:
    pred, target = torch.zeros(1, 4, 2), torch.zeros(1, 4, 2)
    pred[0, 0] = 10.0
    mask = torch.tensor([[False, True, True, True]])
    assert masked_mae(pred, target, mask).item() == 0.0
    assert masked_mae(pred, target).item() == pytest.approx(2.5)


def test_pose_loss_velocity_term_scores_frame_steps_into_predicted_frames() -> None:
    target = torch.zeros(1, 4, POSE_DIM)
    mask = torch.tensor([[False, True, True, True]])  # frame 0 is given history
    offset = target + 1.0  # a constant error: positions off, steps exact
    assert pose_loss(offset, target, mask, 5.0).item() == pytest.approx(1.0)
    seam = target.clone()
    seam[0, 1:] = 1.0  # predicted frames shifted as one: the step from the history frame jumps
    # positions: 1.0 on each predicted frame; steps (0,1), (1,2), (2,3): |1|, 0, 0 -> mean 1/3
    assert pose_loss(seam, target, mask, 3.0).item() == pytest.approx(1.0 + 3.0 * (1.0 / 3.0))
    assert pose_loss(seam, target, mask, 0.0).item() == masked_mae(seam, target, mask).item()
    shake = target.clone()
    shake[0, 1::2] = 0.5  # frames 1, 3 up: position MAE 0.25 over all, every step 0.5
    assert pose_loss(shake, target, None, 2.0).item() == pytest.approx(0.25 + 2.0 * 0.5)
    combined = torch.zeros(1, 4, POSE_DIM + 3)
    combined[0, 1::2, POSE_DIM:] = 1.0  # a shaking displacement is not a pose step
    assert pose_loss(combined, torch.zeros_like(combined), None, 1.0).item() == pytest.approx(
        masked_mae(combined, torch.zeros_like(combined)).item()
    )
    with pytest.raises(ConfigError, match="velocity_weight"):
        PoseConfig(velocity_weight=-1.0)


def test_schedule_matches_linear_betas_1e4_to_002() -> None:
    model = S2MDenoiser(PoseConfig(**SMALL))
    betas = np.linspace(1e-4, 0.02, 200)
    np.testing.assert_allclose(model.schedule.alpha_bar.numpy(), np.cumprod(1 - betas), rtol=1e-5)
    assert model.schedule.alpha_bar[-1].item() == pytest.approx(0.1322, abs=1e-3)  # PERF_ANCHORS terminal SNR


@pytest.mark.parametrize("steps", [1, 2, 4, 8, 200])
def test_ddim_timesteps_descend_from_t_max_to_zero(steps: int) -> None:
    ts = ddim_timesteps(200, steps)
    assert len(ts) == steps and ts[0] == 199 and all(a > b for a, b in zip(ts, ts[1:]))
    assert steps == 1 or ts[-1] == 0


class _Oracle(S2MDenoiser):
    """Predicts a fixed x0 and records what each step was given."""

    def __init__(self, x0: torch.Tensor) -> None:
        super().__init__(PoseConfig(**SMALL))
        self.x0 = x0
        self.seen: list[tuple[torch.Tensor, int]] = []

    def denoise(self, x_t, t, cond, known_mask=None):  # type: ignore[no-untyped-def, override]
        self.seen.append((x_t.clone(), int(t[0])))
        return self.x0


def test_ddim_step_follows_eta0_update_and_returns_prediction() -> None:
    x0, _, ins = _inputs(1)
    oracle, noise = _Oracle(x0), torch.randn(B, W, 66)
    out = ddim_sample(oracle, ins, 2, noise=noise)
    torch.testing.assert_close(out, x0)
    ab = oracle.schedule.alpha_bar
    eps = (noise - ab[199].sqrt() * x0) / (1 - ab[199]).sqrt()
    expected = ab[0].sqrt() * x0 + (1 - ab[0]).sqrt() * eps
    assert [t for _, t in oracle.seen] == [199, 0]
    torch.testing.assert_close(oracle.seen[1][0], expected)


def test_ddim_inpainting_gives_clean_history_every_step_and_keeps_it() -> None:
    x0, _, ins = _inputs(2)
    known = torch.randn(B, W, 66)
    mask = torch.zeros(B, W, dtype=torch.bool)
    mask[:, :5] = True
    oracle = _Oracle(x0)
    out = ddim_sample(oracle, ins, 4, known_mask=mask, known_x0=known, generator=torch.Generator().manual_seed(0))
    for x_t, _ in oracle.seen:
        torch.testing.assert_close(x_t[:, :5], known[:, :5])
    torch.testing.assert_close(out[:, :5], known[:, :5])
    torch.testing.assert_close(out[:, 5:], x0[:, 5:])


def test_ddim_sample_deterministic_for_fixed_noise() -> None:
    model = S2MDenoiser(PoseConfig(**SMALL)).eval()
    _, _, ins = _inputs()
    noise = torch.randn(B, W, 66)
    a, b = ddim_sample(model, ins, 4, noise=noise), ddim_sample(model, ins, 4, noise=noise)
    assert torch.equal(a, b) and a.shape == (B, W, 66)


def test_yaw_rotate_turns_joints_disp_and_world_acc_only() -> None:
    g = torch.Generator().manual_seed(0)
    batch = {"insole": torch.randn(2, W, 50, generator=g), "joints": torch.randn(2, W, 22, 3, generator=g),
             "root_disp": torch.randn(2, W, 3, generator=g)}  # fmt: skip
    out = yaw_rotate(batch, torch.tensor([math.pi / 2, 0.0]))
    torch.testing.assert_close(out["joints"][0, ..., 0], -batch["joints"][0, ..., 1])  # x' = -y at +90 deg
    torch.testing.assert_close(out["joints"][0, ..., 1], batch["joints"][0, ..., 0])
    torch.testing.assert_close(out["root_disp"][0, :, :2], torch.stack([-batch["root_disp"][0, :, 1], batch["root_disp"][0, :, 0]], -1))
    for a, b in ACC_XY:
        torch.testing.assert_close(out["insole"][0, :, a], -batch["insole"][0, :, b])
    untouched = [c for c in range(50) if c not in sum(ACC_XY, ())]
    torch.testing.assert_close(out["insole"][..., untouched], batch["insole"][..., untouched])
    torch.testing.assert_close(out["joints"][..., 2], batch["joints"][..., 2])
    for k in batch:
        torch.testing.assert_close(out[k][1], batch[k][1])


def test_compute_stats_yaw_symmetric_and_degenerate_root() -> None:
    split = synthetic_split(3, 90, seed=0)
    st = compute_stats(split, yaw_symmetric=True)
    assert st.joints_std[:3].tolist() == [1.0, 1.0, 1.0]  # root joint is all zero: std floored to 1
    assert st.joints_mean[3].item() == 0.0 and st.joints_std[3] == st.joints_std[4]
    assert st.insole_mean[16].item() == 0.0 and st.insole_std[16] == st.insole_std[17]
    plain = compute_stats(split, yaw_symmetric=False)
    np.testing.assert_allclose(plain.insole_mean.numpy(), split.insole.mean(0), rtol=1e-4, atol=1e-5)
    x = torch.from_numpy(split.joints[:4])
    torch.testing.assert_close(st.denorm_joints(st.norm_joints(x)), x)


@pytest.mark.parametrize("cond_tokens", [False, True])
def test_s2m_overfits_one_batch(cond_tokens: bool) -> None:
    torch.manual_seed(0)
    model = S2MDenoiser(PoseConfig(**{**SMALL, "d_model": 64, "d_ff": 128}, cond_tokens=cond_tokens))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    x0, _, ins = _inputs(4)
    t = torch.full((B,), 50)
    x_t = model.schedule.q_sample(x0, t, torch.randn(x0.shape, generator=torch.Generator().manual_seed(5)))
    losses = []
    for _ in range(150):
        loss = masked_mae(model(x_t, t, ins), x0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.1 * losses[0], (losses[0], losses[-1])


def test_zero_terminal_snr_schedule_ends_at_pure_noise_and_keeps_t0() -> None:
    paper = S2MDenoiser(PoseConfig(**SMALL)).schedule.alpha_bar
    zero = S2MDenoiser(PoseConfig(zero_terminal_snr=True, **SMALL)).schedule.alpha_bar
    assert zero[-1].item() == 0.0 and zero[0].item() == pytest.approx(paper[0].item(), rel=1e-6)
    assert torch.all(zero[1:] < zero[:-1])
    x0, t, ins = _inputs()
    model = S2MDenoiser(PoseConfig(zero_terminal_snr=True, **SMALL)).eval()
    assert torch.isfinite(ddim_sample(model, ins, 200, generator=torch.Generator().manual_seed(0))).all()


def test_history_mask_is_a_prefix_of_bounded_length() -> None:
    from s2m.data import history_mask

    g = torch.Generator().manual_seed(0)
    m = history_mask(64, W, 1.0, 5, g)
    h = m.sum(1)
    assert torch.all((h >= 1) & (h <= 5)) and torch.equal(m, torch.arange(W)[None] < h[:, None])
    assert not history_mask(64, W, 0.0, 5, g).any()


def test_heading_jitter_turns_each_training_window_within_its_bound_and_never_validation() -> None:
    """data.heading_jitter_deg: each training window (a generator given) is turned by up to that many degrees
    beyond its heading frame, each its own angle; validation and export (no generator) are not; the bound is
    checked."""
    split = synthetic_split(2, 40, 6)
    assert split.foot_heading is not None
    one = {"insole": torch.from_numpy(split.insole[None, :W]), "joints": torch.from_numpy(split.joints[None, :W]),
           "root_disp": torch.from_numpy(split.root_disp[None, :W]),
           "foot_heading": torch.from_numpy(split.foot_heading[None, :W])}  # fmt: skip
    batch = {k: v.repeat(64, *([1] * (v.dim() - 1))) for k, v in one.items()}  # one window, 64 times
    plain = to_model_frame(batch, DataConfig(source="synthetic", canonical_heading=True), None)
    cfg = DataConfig(source="synthetic", canonical_heading=True, heading_jitter_deg=10.0)
    torch.testing.assert_close(to_model_frame(batch, cfg, None)["root_disp"], plain["root_disp"])  # validation
    seen = to_model_frame(batch, cfg, torch.Generator().manual_seed(0))
    a, b = plain["root_disp"][:, :, :2].sum(1), seen["root_disp"][:, :, :2].sum(1)  # (64, 2) the window's travel
    turn = torch.rad2deg(torch.atan2(b[:, 1], b[:, 0]) - torch.atan2(a[:, 1], a[:, 0]))
    turn = (turn + 180.0) % 360.0 - 180.0
    assert turn.abs().max() <= 10.0 + 1e-3 and turn.abs().max() > 5.0 and turn.std() > 2.0  # spread, bounded
    again = to_model_frame(batch, cfg, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again["root_disp"], seen["root_disp"], atol=0, rtol=0)  # the seed decides
    for bad in (-1.0, 181.0):
        with pytest.raises(ConfigError, match="heading_jitter_deg"):
            DataConfig(source="synthetic", canonical_heading=True, heading_jitter_deg=bad)
    with pytest.raises(ConfigError, match="canonical_heading"):
        DataConfig(source="synthetic", heading_jitter_deg=10.0)


def test_heading_frame_batches_do_not_depend_on_the_world_yaw() -> None:
    """data.canonical_heading: a window and the same window turned by any yaw reach the model identically."""
    split = synthetic_split(2, 40, 6)
    assert split.foot_heading is not None
    batch = {"insole": torch.from_numpy(split.insole[None, :W]), "joints": torch.from_numpy(split.joints[None, :W]),
             "root_disp": torch.from_numpy(split.root_disp[None, :W]),
             "foot_heading": torch.from_numpy(split.foot_heading[None, :W])}  # fmt: skip
    cfg = DataConfig(source="synthetic", canonical_heading=True)
    seen = to_model_frame(batch, cfg, None)
    for yaw in (1.0, -2.5):
        turned = to_model_frame(yaw_rotate(batch, torch.tensor([yaw])), cfg, torch.Generator().manual_seed(0))
        for k in ("insole", "joints", "root_disp"):
            torch.testing.assert_close(turned[k], seen[k], atol=1e-5, rtol=0)
    # the default random yaw does change what the model sees; without headings the heading frame refuses
    g = torch.Generator().manual_seed(0)
    assert not torch.allclose(to_model_frame(batch, DataConfig(source="synthetic"), g)["joints"], batch["joints"])
    with pytest.raises(ConfigError, match="foot_heading"):
        to_model_frame({k: v for k, v in batch.items() if k != "foot_heading"}, cfg, None)
    # heading_from_contact: also yaw-free, and it turns by the loaded frames' heading (edge.model_frame)
    contact = DataConfig(source="synthetic", canonical_heading=True, heading_from_contact=True)
    seen_c = to_model_frame(batch, contact, None)
    for yaw in (1.0, -2.5):
        turned = to_model_frame(yaw_rotate(batch, torch.tensor([yaw])), contact, None)
        torch.testing.assert_close(turned["joints"], seen_c["joints"], atol=1e-5, rtol=0)
    angle = window_heading_rad(batch["foot_heading"].numpy(), batch["insole"].numpy())
    torch.testing.assert_close(seen_c["joints"], yaw_rotate(batch, torch.from_numpy(-angle).float())["joints"])
