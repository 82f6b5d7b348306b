"""Step2Motion pose diffusion model, displacement predictor and DDIM sampler (paper §3.4), nanoGPT-shaped.

Shapes: B batch, W window frames (30 Hz), d model width, H heads. A pose window is the flattened, normalised
root-relative joint positions ``(B, W, 66)`` in :mod:`edge.skeleton` order (joint j's xyz at ``3j:3j+3``); the
"Combined" ablation appends the normalised root displacement, ``(B, W, 69)``. Insole windows are ``(B, W, 50)``,
normalised, left foot channels 0:25 then right 25:50 (per-foot layout: :mod:`edge.window`).

Denoiser per layer (pre-norm): self-attention over the 3W body-part tokens -> + per-layer linear of the
timestep embedding -> insole cross-attention (head h attends only to sensor group h) -> feed-forward.
The condition path (8 group MLPs and every layer's K/V) depends on neither x_t nor t, so
:meth:`S2MDenoiser.encode_condition` runs once per window and :meth:`S2MDenoiser.denoise` once per step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from edge.errors import ConfigError
from edge.model import ddim_timesteps
from edge.skeleton import LEFT_LEG_JOINTS, NUM_JOINTS, REST_JOINTS, RIGHT_LEG_JOINTS
from edge.window import IX_FORCE, MODEL_CHANNELS_PER_FOOT, SL_ACC_WORLD, SL_COP, SL_GYRO, SL_PRESSURE

POSE_DIM = NUM_JOINTS * 3  # 66
DISP_DIM = 3
INSOLE_CHANNELS = 2 * MODEL_CHANNELS_PER_FOOT  # 50


def _foot_channels(local: list[int], foot: int) -> tuple[int, ...]:
    return tuple(foot * MODEL_CHANNELS_PER_FOOT + c for c in local)


def _range(sl: slice) -> list[int]:
    return list(range(sl.start, sl.stop))


_PRESSURE = _range(SL_PRESSURE)  # cells 1..16 -> 0..15: heel cells 1-8, toe cells 9-16
_GROUPS_PER_FOOT = (_PRESSURE[8:16], _PRESSURE[0:8], _range(SL_ACC_WORLD) + _range(SL_GYRO), [IX_FORCE, *_range(SL_COP)])
# The 8 cross-attention streams: left toe, heel, IMU, force+CoP, then the same for the right foot.
INSOLE_GROUPS: tuple[tuple[int, ...], ...] = tuple(_foot_channels(g, f) for f in (0, 1) for g in _GROUPS_PER_FOOT)
IMU_CHANNELS: tuple[int, ...] = INSOLE_GROUPS[2] + INSOLE_GROUPS[6]  # 12: per foot world acc g, gyro deg/s
PRESSURE_CHANNELS: tuple[int, ...] = tuple(  # 38: per foot 16 cells, total force, CoP
    c for f in (0, 1) for c in _foot_channels(_PRESSURE + [IX_FORCE, *_range(SL_COP)], f)
)
DISP_INPUTS: dict[str, tuple[int, ...]] = {
    "imu": IMU_CHANNELS,
    "pressure": PRESSURE_CHANNELS,
    "pressure_imu": tuple(range(INSOLE_CHANNELS)),
}
# Table 3's input ablations of the pose model: which of the 8 sensor-group streams it sees.
POSE_INPUT_GROUPS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(len(INSOLE_GROUPS))),
    "pressure": (0, 1, 3, 4, 5, 7),  # toe, heel, force+CoP per foot
    "imu": (2, 6),
}


def pose_input_groups(inputs: str) -> tuple[tuple[int, ...], ...]:
    """The sensor-group streams (channel indices into the 50) a pose model with pose.inputs sees."""
    return tuple(INSOLE_GROUPS[g] for g in POSE_INPUT_GROUPS[inputs])


@dataclass(frozen=True)
class PoseConfig:
    """Pose model. kind: s2m (ours), s2m_std_xattn (w/o insole MHA), mlp / transformer (direct regression)."""

    kind: Literal["s2m", "s2m_std_xattn", "mlp", "transformer"] = "s2m"
    window: int = 100  # frames; train.py fills it from data.window
    d_model: int = 256
    d_ff: int = 512
    n_layer: int = 2
    n_head: int = 4  # self-attention heads (cross-attention always has 8, one per sensor group)
    dropout: float = 0.1
    mlp_hidden: int = 1024  # mlp baseline width
    diffusion_steps: int = 200  # T
    beta_start: float = 1e-4
    beta_end: float = 0.02
    combined_disp: bool = False  # "Combined" ablation: the diffusion state also carries the root displacement
    inputs: Literal["all", "pressure", "imu"] = "all"  # Table 3's "only pressure" / "only IMU" ablations
    # Rescale the schedule to zero terminal SNR (Lin et al. 2024). The paper's schedule ends at abar = 0.13, so
    # sampling from pure noise mismatches training and a model that reads the pose from x_t fails at few steps.
    zero_terminal_snr: bool = False
    # Beyond the paper: every body-part token also starts from a per-frame linear map of all its sensor-group
    # embeddings. In the paper's layer the insoles reach the tokens only through cross-attention, after the
    # first self-attention: at t = T-1 (the few-step sampler's first call) that self-attention mixes noise.
    cond_tokens: bool = False
    # Beyond the paper: weight of an MAE on the frame-to-frame differences of the predicted joints (MDM's
    # velocity loss). The paper's MAE scores each frame alone, so nothing ties a frame's error to its
    # neighbour's: the few-step sampler's output shakes (jitter 5x the mocap's). 0.0 is the paper's loss.
    velocity_weight: float = 0.0

    def __post_init__(self) -> None:
        _check_common("pose", self.window, self.d_model, self.d_ff, self.n_layer, self.n_head, self.dropout)
        if self.velocity_weight < 0.0:
            raise ConfigError(f"pose.velocity_weight = {self.velocity_weight}: expected >= 0")
        if self.d_model % len(INSOLE_GROUPS):
            raise ConfigError(f"pose.d_model = {self.d_model}: expected a multiple of 8 (cross-attention heads)")
        if self.diffusion_steps < 1 or not 0.0 < self.beta_start <= self.beta_end < 1.0:
            raise ConfigError(
                f"pose.diffusion_steps/beta_start/beta_end = {self.diffusion_steps}/{self.beta_start}/"
                f"{self.beta_end}: expected T >= 1 and 0 < beta_start <= beta_end < 1"
            )
        if self.inputs not in POSE_INPUT_GROUPS:
            raise ConfigError(f"pose.inputs = {self.inputs!r}: expected one of {', '.join(POSE_INPUT_GROUPS)}")
        if self.inputs != "all" and self.kind not in ("s2m", "s2m_std_xattn"):
            raise ConfigError(f"pose.inputs = {self.inputs!r} with pose.kind = {self.kind!r}: expected a diffusion kind")
        if self.combined_disp and self.kind not in ("s2m", "s2m_std_xattn"):
            raise ConfigError(f"pose.combined_disp = true with pose.kind = {self.kind!r}: expected a diffusion kind")

    @property
    def state_dim(self) -> int:
        return POSE_DIM + (DISP_DIM if self.combined_disp else 0)


@dataclass(frozen=True)
class DispConfig:
    """Root displacement predictor. kind: transformer (ours), mlp, double_integration (non-learned)."""

    kind: Literal["transformer", "mlp", "double_integration"] = "transformer"
    inputs: Literal["imu", "pressure", "pressure_imu"] = "imu"
    window: int = 100  # frames; train.py fills it from data.window
    d_model: int = 256
    d_ff: int = 512
    n_layer: int = 2
    n_head: int = 4
    dropout: float = 0.1
    mlp_hidden: int = 1024
    cumsum_weight: float = 1e-3  # lambda of eq. 7; 0.0 is the "w/o cumsum loss" ablation

    def __post_init__(self) -> None:
        _check_common("disp", self.window, self.d_model, self.d_ff, self.n_layer, self.n_head, self.dropout)
        if self.cumsum_weight < 0.0:
            raise ConfigError(f"disp.cumsum_weight = {self.cumsum_weight}: expected >= 0")


def _check_common(sec: str, window: int, d: int, d_ff: int, n_layer: int, n_head: int, dropout: float) -> None:
    if window < 2 or d < 8 or d_ff < 1 or n_layer < 1 or n_head < 1 or d % n_head:
        raise ConfigError(
            f"{sec}.window/d_model/d_ff/n_layer/n_head = {window}/{d}/{d_ff}/{n_layer}/{n_head}: expected "
            "window >= 2, d_model >= 8 and divisible by n_head, positive d_ff, n_layer, n_head"
        )
    if not 0.0 <= dropout < 1.0:
        raise ConfigError(f"{sec}.dropout = {dropout}: expected 0 <= dropout < 1")


def sinusoid(pos: Tensor, dim: int) -> Tensor:
    """Sinusoidal encoding (Vaswani et al.): pos (...,) float or int -> (..., dim) float32."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=pos.device, dtype=torch.float32) / half)
    ang = pos.float()[..., None] * freq  # (..., half)
    return torch.cat([ang.sin(), ang.cos()], dim=-1)


def mlp(dims: list[int], dropout: float = 0.0) -> nn.Sequential:
    """Linear layers with GELU (and dropout) between them: dims[0] -> ... -> dims[-1]."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers += [nn.GELU(), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


class SelfAttention(nn.Module):
    """Multi-head self-attention over all tokens (no causal mask, no attention-weight dropout: it would force
    the slow math kernel on CPU; dropout sits on the residual branches instead)."""

    def __init__(self, d: int, n_head: int) -> None:
        super().__init__()
        self.n_head = n_head
        self.c_attn = nn.Linear(d, 3 * d)
        self.c_proj = nn.Linear(d, d)

    def forward(self, x: Tensor) -> Tensor:
        B, N, d = x.shape
        q, k, v = self.c_attn(x).split(d, dim=2)
        q, k, v = (z.view(B, N, self.n_head, d // self.n_head).transpose(1, 2) for z in (q, k, v))  # (B, H, N, dk)
        y = F.scaled_dot_product_attention(q, k, v)
        return self.c_proj(y.transpose(1, 2).reshape(B, N, d))


class InsoleCrossAttention(nn.Module):
    """H = 8 heads over G condition streams (eq. 5-6).

    G == H: head h attends only to stream h (insole multi-head attention). G == 1: every head attends to the
    same single insole token per frame (standard cross-attention, the "w/o insole MHA" ablation).
    """

    def __init__(self, d: int, n_stream: int, n_head: int = len(INSOLE_GROUPS)) -> None:
        super().__init__()
        dk = d // n_head
        self.n_head = n_head
        self.register_buffer("stream_of_head", torch.arange(n_head) % n_stream, persistent=False)
        self.q = nn.Linear(d, d)
        self.w_k = nn.Parameter(torch.randn(n_head, d, dk) / math.sqrt(d))  # W_K^h: (H, d, dk)
        self.w_v = nn.Parameter(torch.randn(n_head, d, dk) / math.sqrt(d))
        self.b_k = nn.Parameter(torch.zeros(n_head, 1, dk))
        self.b_v = nn.Parameter(torch.zeros(n_head, 1, dk))
        self.c_proj = nn.Linear(d, d)  # W_O

    def kv(self, c: Tensor) -> tuple[Tensor, Tensor]:
        """c (B, G, W, d) stream embeddings -> keys, values (B, H, W, dk) each."""
        c = c.index_select(1, self.stream_of_head)  # (B, H, W, d)
        k = torch.einsum("bhwd,hde->bhwe", c, self.w_k) + self.b_k
        v = torch.einsum("bhwd,hde->bhwe", c, self.w_v) + self.b_v
        return k, v

    def forward(self, x: Tensor, kv: tuple[Tensor, Tensor]) -> Tensor:
        B, N, d = x.shape
        q = self.q(x).view(B, N, self.n_head, d // self.n_head).transpose(1, 2)  # (B, H, N, dk)
        y = F.scaled_dot_product_attention(q, *kv)
        return self.c_proj(y.transpose(1, 2).reshape(B, N, d))


class EncoderBlock(nn.Module):
    """Pre-norm transformer encoder layer: self-attention, feed-forward."""

    def __init__(self, d: int, d_ff: int, n_head: int, dropout: float) -> None:
        super().__init__()
        self.ln_1, self.ln_2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.attn = SelfAttention(d, n_head)
        self.ff = mlp([d, d_ff, d], dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: Tensor) -> Tensor:
        x = x + self.drop(self.attn(self.ln_1(x)))
        return x + self.drop(self.ff(self.ln_2(x)))


class DenoiserBlock(EncoderBlock):
    """Encoder layer plus the timestep injection and insole cross-attention between attention and FFN."""

    def __init__(self, d: int, d_ff: int, n_head: int, dropout: float, n_stream: int) -> None:
        super().__init__(d, d_ff, n_head, dropout)
        self.t_proj = nn.Linear(d, d)  # this layer's linear of the shared time embedding
        self.ln_x = nn.LayerNorm(d)
        self.xattn = InsoleCrossAttention(d, n_stream)

    def forward(self, x: Tensor, t_emb: Tensor, kv: tuple[Tensor, Tensor]) -> Tensor:  # type: ignore[override]
        x = x + self.drop(self.attn(self.ln_1(x)))  # (B, 3W, d)
        x = x + self.t_proj(t_emb)[:, None, :]
        x = x + self.drop(self.xattn(self.ln_x(x), kv))
        return x + self.drop(self.ff(self.ln_2(x)))


class Schedule(nn.Module):
    """Linear-beta DDPM schedule, t = 0..T-1 (t = 0 is the least noisy step), optionally zero-terminal-SNR."""

    def __init__(self, steps: int, beta_start: float, beta_end: float, zero_terminal_snr: bool = False) -> None:
        super().__init__()
        betas = torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)
        alpha_bar = torch.cumprod(1.0 - betas, 0)
        if zero_terminal_snr:  # shift/scale sqrt(abar) so that it keeps its first value and ends at 0
            r = alpha_bar.sqrt()
            alpha_bar = ((r - r[-1]) * r[0] / (r[0] - r[-1])) ** 2
        self.register_buffer("alpha_bar", alpha_bar.float(), persistent=False)  # (T,)

    @property
    def steps(self) -> int:
        return int(self.alpha_bar.shape[0])

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        """x0, noise (B, W, D), t (B,) long -> x_t = sqrt(abar_t) x0 + sqrt(1 - abar_t) noise."""
        ab = self.alpha_bar[t][:, None, None]
        return ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise


class Condition(NamedTuple):
    """The insole condition of one window, independent of x_t and t (:meth:`S2MDenoiser.encode_condition`).

    kv: per layer the cross-attention keys and values, each (B, 8, W, d/8).
    tokens: (B, 3W, d) added to the body-part tokens [left leg | right leg | rest], or None (pose.cond_tokens off).
    """

    kv: list[tuple[Tensor, Tensor]]
    tokens: Tensor | None


class S2MDenoiser(nn.Module):
    """x0-predicting denoiser f(x_t, t, insole, known mask) over body-part tokens (ours / w/o insole MHA)."""

    def __init__(self, cfg: PoseConfig) -> None:
        super().__init__()
        self.cfg, d = cfg, cfg.d_model
        extra = list(range(POSE_DIM, cfg.state_dim))  # the combined root displacement rides on the body token
        parts = [LEFT_LEG_JOINTS, RIGHT_LEG_JOINTS, REST_JOINTS]
        idx = [[3 * j + a for j in p for a in range(3)] for p in parts]
        idx[2] += extra
        self.part_dims = [len(i) for i in idx]  # [12, 12, 42 (+3)]
        perm = torch.tensor([c for i in idx for c in i])
        self.register_buffer("perm", perm, persistent=False)  # state -> [left | right | rest]
        self.register_buffer("inv_perm", torch.argsort(perm), persistent=False)
        self.register_buffer("pe", sinusoid(torch.arange(cfg.window), d), persistent=False)  # (W, d)
        # Ours: one stream per sensor group; with fewer groups (pose.inputs) the 8 heads cycle over them.
        # w/o insole MHA: one stream of every channel the model sees.
        groups = pose_input_groups(cfg.inputs)
        if cfg.kind != "s2m":
            groups = (tuple(sorted(c for g in groups for c in g)),)
        self.groups = [list(g) for g in groups]
        self.insole_embed = nn.ModuleList(mlp([len(g), d, d, d]) for g in groups)  # 3-layer MLP per stream
        # pose.cond_tokens: per body part, (G * d) stream embeddings of a frame -> d
        self.cond_tok = nn.ModuleList(nn.Linear(len(groups) * d, d) for _ in parts) if cfg.cond_tokens else None
        self.part_in = nn.ModuleList(nn.Linear(n, d) for n in self.part_dims)
        self.t_mlp = mlp([d, d, d])
        self.known_emb = nn.Parameter(torch.zeros(d))  # added to the tokens of frames given clean (inpainting)
        self.blocks = nn.ModuleList(
            DenoiserBlock(d, cfg.d_ff, cfg.n_head, cfg.dropout, len(groups)) for _ in range(cfg.n_layer)
        )
        self.ln_f = nn.LayerNorm(d)
        self.part_out = nn.ModuleList(nn.Linear(d, n) for n in self.part_dims)
        self.schedule = Schedule(cfg.diffusion_steps, cfg.beta_start, cfg.beta_end, cfg.zero_terminal_snr)

    def encode_condition(self, insole: Tensor) -> Condition:
        """insole (B, W, 50) -> the window's :class:`Condition`. Independent of x_t and t."""
        c = torch.stack([emb(insole[..., g]) + self.pe for emb, g in zip(self.insole_embed, self.groups)], 1)
        tokens = None
        if self.cond_tok is not None:
            per_frame = c.transpose(1, 2).flatten(2)  # (B, W, G * d)
            tokens = torch.cat([lin(per_frame) for lin in self.cond_tok], dim=1)  # (B, 3W, d)
        return Condition([blk.xattn.kv(c) for blk in self.blocks], tokens)  # c: (B, G, W, d)

    def denoise(self, x_t: Tensor, t: Tensor, cond: Condition, known_mask: Tensor | None = None) -> Tensor:
        """x_t (B, W, D), t (B,) long, cond from encode_condition, known_mask (B, W) bool -> x0_hat (B, W, D)."""
        B, W, _ = x_t.shape
        parts = x_t[..., self.perm].split(self.part_dims, dim=-1)
        x = torch.cat([lin(p) + self.pe for lin, p in zip(self.part_in, parts)], dim=1)  # (B, 3W, d)
        if cond.tokens is not None:
            x = x + cond.tokens
        if known_mask is None:
            known_mask = torch.zeros(B, W, dtype=torch.bool, device=x_t.device)
        x = x + known_mask.float().repeat(1, 3)[..., None] * self.known_emb
        t_emb = self.t_mlp(sinusoid(t, self.cfg.d_model))  # (B, d)
        for blk, kv in zip(self.blocks, cond.kv):
            x = blk(x, t_emb, kv)
        tokens = self.ln_f(x).split(W, dim=1)  # 3 x (B, W, d)
        out = torch.cat([lin(tok) for lin, tok in zip(self.part_out, tokens)], dim=-1)
        return out[..., self.inv_perm]

    def forward(self, x_t: Tensor, t: Tensor, insole: Tensor, known_mask: Tensor | None = None) -> Tensor:
        """One denoising call: (B, W, D), (B,), (B, W, 50), (B, W) -> x0_hat (B, W, D)."""
        return self.denoise(x_t, t, self.encode_condition(insole), known_mask)


class TransformerRegressor(nn.Module):
    """Direct window regression: 2-layer MLP embedding + PE -> encoder layers -> linear head.

    The displacement predictor (ours, 12 IMU channels -> 3) and the pose "Transformer" baseline (50 -> 66).
    """

    def __init__(self, in_ch: int, out_ch: int, window: int, d: int, d_ff: int, n_layer: int, n_head: int,
                 dropout: float) -> None:  # fmt: skip
        super().__init__()
        self.embed = mlp([in_ch, d, d])
        self.register_buffer("pe", sinusoid(torch.arange(window), d), persistent=False)
        self.blocks = nn.ModuleList(EncoderBlock(d, d_ff, n_head, dropout) for _ in range(n_layer))
        self.ln_f = nn.LayerNorm(d)
        self.head = nn.Linear(d, out_ch)

    def forward(self, x: Tensor) -> Tensor:
        """x (B, W, in_ch) -> (B, W, out_ch)."""
        h = self.embed(x) + self.pe  # (B, W, d)
        for blk in self.blocks:
            h = blk(h)
        return self.head(self.ln_f(h))


class MLPRegressor(nn.Module):
    """Baseline MLP over the flattened window: (B, W, in_ch) -> (B, W, out_ch)."""

    def __init__(self, in_ch: int, out_ch: int, window: int, hidden: int, n_layer: int, dropout: float) -> None:
        super().__init__()
        self.out_ch = out_ch
        self.net = mlp([window * in_ch] + [hidden] * n_layer + [window * out_ch], dropout)

    def forward(self, x: Tensor) -> Tensor:
        B, W, _ = x.shape
        return self.net(x.reshape(B, -1)).view(B, W, self.out_ch)


class DispEnsemble(nn.Module):
    """The mean of several displacement models' outputs, all on the same normalised inputs (B, W, in_ch) ->
    (B, W, 3). Beyond the paper: regressors trained on other data or seeds err differently (the runtime's
    shipped one reads the held-out runs fast, one trained on the newer dataset reads the walks slow), and the
    mean of their readings cancels part of that. Exported as one graph: the runtime sees one regressor."""

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, x: Tensor) -> Tensor:
        return torch.stack([m(x) for m in self.members]).mean(dim=0)


def build_pose_model(cfg: PoseConfig) -> nn.Module:
    """The pose model of cfg.kind (input: see each class)."""
    if cfg.kind in ("s2m", "s2m_std_xattn"):
        return S2MDenoiser(cfg)
    if cfg.kind == "transformer":
        args = (cfg.window, cfg.d_model, cfg.d_ff, cfg.n_layer, cfg.n_head, cfg.dropout)
        return TransformerRegressor(INSOLE_CHANNELS, POSE_DIM, *args)
    return MLPRegressor(INSOLE_CHANNELS, POSE_DIM, cfg.window, cfg.mlp_hidden, cfg.n_layer, cfg.dropout)


def build_disp_model(cfg: DispConfig) -> nn.Module | None:
    """The learned displacement model of cfg.kind, or None for double integration (numpy, baselines.py)."""
    n_in = len(DISP_INPUTS[cfg.inputs])
    if cfg.kind == "transformer":
        args = (cfg.window, cfg.d_model, cfg.d_ff, cfg.n_layer, cfg.n_head, cfg.dropout)
        return TransformerRegressor(n_in, DISP_DIM, *args)
    if cfg.kind == "mlp":
        return MLPRegressor(n_in, DISP_DIM, cfg.window, cfg.mlp_hidden, cfg.n_layer, cfg.dropout)
    return None


def masked_mae(pred: Tensor, target: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean |pred - target| over (B, W, D); weight (B, W) selects frames (e.g. the unknown ones)."""
    err = (pred - target).abs()
    if weight is None:
        return err.mean()
    w = weight.to(err.dtype)[..., None].expand_as(err)
    return (err * w).sum() / w.sum().clamp_min(1.0)


def pose_loss(pred: Tensor, target: Tensor, unknown: Tensor | None, velocity_weight: float) -> Tensor:
    """MAE on the joints of the frames to predict, plus ``velocity_weight`` x MAE on their frame differences.

    Args:
        pred, target: (B, W, D) normalised states; the velocity term reads the first POSE_DIM channels only
            (a combined state's displacement already is a per-frame difference). With history, pred carries
            the history on its known frames, as the sampler's output does (s2m.train.stage_loss).
        unknown: (B, W) bool, the frames the loss scores (None: all). A difference (f, f+1) counts when
            frame f+1 is one of them, so the step from the last given history frame to the first predicted
            one is scored too: that seam is where a streamed pose would jump.
    """
    loss = masked_mae(pred, target, unknown)
    if velocity_weight == 0.0:
        return loss
    vel_pred, vel_true = (x[..., :POSE_DIM].diff(dim=1) for x in (pred, target))
    return loss + velocity_weight * masked_mae(vel_pred, vel_true, None if unknown is None else unknown[:, 1:])


def displacement_loss(pred: Tensor, target: Tensor, cumsum_weight: float, valid: Tensor | None = None) -> Tensor:
    """Eq. 7: MSE(d, d_hat) + lambda/W * sum_k MSE(cumsum_k d, cumsum_k d_hat); pred, target (B, W, 3).

    ``valid`` (B, W) bool, a prefix of each window (a padded short take): only those frames are scored, and the
    cumulative sums there only hold valid frames."""
    if valid is None:
        mse = F.mse_loss(pred, target)
        if cumsum_weight == 0.0:
            return mse
        # mean over k of the per-k MSE == mean over (B, W, 3) of the squared cumulative-sum error
        return mse + cumsum_weight * F.mse_loss(pred.cumsum(dim=1), target.cumsum(dim=1))
    w = valid.to(pred.dtype)[..., None].expand_as(pred)
    n = w.sum().clamp_min(1.0)
    mse = (((pred - target) ** 2) * w).sum() / n
    if cumsum_weight == 0.0:
        return mse
    return mse + cumsum_weight * (((pred.cumsum(dim=1) - target.cumsum(dim=1)) ** 2) * w).sum() / n


@torch.no_grad()
def ddim_sample(
    model: S2MDenoiser,
    insole: Tensor,
    steps: int,
    known_mask: Tensor | None = None,
    known_x0: Tensor | None = None,
    noise: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Deterministic DDIM (eta = 0) with x0-prediction, K = steps of the training schedule.

    Args:
        insole: (B, W, 50) normalised insole window.
        known_mask: (B, W) bool, frames given clean (e.g. the first H frames = streaming history).
        known_x0: (B, W, D) clean values for the known frames (ignored elsewhere); replaces x_t there each step.
        noise: (B, W, D) initial x_T; drawn from ``generator`` when None.
    Returns:
        (B, W, D) normalised x0 estimate, equal to known_x0 on known frames.
    """
    B, W, _ = insole.shape
    D, ab = model.cfg.state_dim, model.schedule.alpha_bar
    x = noise if noise is not None else torch.randn(B, W, D, generator=generator, device=insole.device)
    known = known_mask[..., None] if known_mask is not None and known_x0 is not None else None
    cond = model.encode_condition(insole)
    ts = ddim_timesteps(model.schedule.steps, steps)
    for i, t in enumerate(ts):
        if known is not None:
            x = torch.where(known, known_x0, x)
        x0 = model.denoise(x, torch.full((B,), t, dtype=torch.long, device=insole.device), cond, known_mask)
        if i + 1 == len(ts):
            x = x0
            break
        a_t, a_next = ab[t], ab[ts[i + 1]]
        eps = (x - a_t.sqrt() * x0) / (1.0 - a_t).sqrt()
        x = a_next.sqrt() * x0 + (1.0 - a_next).sqrt() * eps
    return torch.where(known, known_x0, x) if known is not None else x
