"""s2m-export: trained checkpoints -> ONNX graphs + ``manifest.json`` for the edge runtime (STYLE R10).

    s2m-export runs/cpu --out models/default [--int8] [--steps 4 --hop 5 --lookahead 5] [--latest] [--disp CKPT ...]

Reads ``CHECKPOINT_DIR/pose_best.pt`` and ``disp_best.pt`` (``--latest``: ``pose.pt``/``disp.pt``) and writes
three graphs (shapes in :mod:`edge.model`): the insole encoder (once per window), the one-step x0 denoiser
(the runtime runs the K-step DDIM arithmetic in numpy, so K is a runtime setting) and the displacement
regressor; ``--int8`` adds MatMul-only dynamically quantized copies (``*_int8``). The export is then loaded
back through the runtime (:class:`edge.model.PoseModel`) and compared with the torch sampler on validation
windows: float must match to 1e-4 (relative to the output's largest magnitude) or the export fails; the int8
error is reported in cm of MPJPE. Everything lands in the manifest (fields: :func:`build_manifest`).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
import shutil
import subprocess
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from edge.config import ModelConfig, WindowConfig
from edge.errors import ConfigError, FormatError, ModelArtifactError
from edge.model import (
    GRAPH_ROLES,
    MANIFEST_FORMAT_VERSION,
    MANIFEST_NAME,
    PoseModel,
    load_manifest,
    sha256_of,
)
from edge.skeleton import JOINT_NAMES
from s2m.data import DataConfig, NormStats, WindowDataset, prepare, to_model_frame
from s2m.model import (
    DISP_INPUTS,
    INSOLE_CHANNELS,
    Condition,
    DispConfig,
    DispEnsemble,
    MLPRegressor,
    PoseConfig,
    S2MDenoiser,
    TransformerRegressor,
    build_disp_model,
    ddim_sample,
)
from s2m.train import load_checkpoint, load_data

log = logging.getLogger("s2m.export")

OPSET = 17
FLOAT_TOLERANCE = 1e-4  # max |onnx - torch| / max |torch| of the sampled window
INT8_SCHEME = {"method": "onnxruntime.quantization.quantize_dynamic", "op_types": ["MatMul"],
               "weight_type": "QInt8", "activations": "uint8, per-tensor, range computed at run time",
               "per_channel": False, "reduce_range": True}  # fmt: skip
# reduce_range: 7-bit weights. x86 CPUs without VNNI (AVX2 only, e.g. the AMD EPYC dev box) multiply u8 x s8 with
# pairwise int16 sums that saturate; at 8 bits the tiny test model's int8 stream then misses float by 14 % of its
# pose spread instead of < 5 % (tests/edge/test_pose_stream.py). ARM (the Pi) and VNNI give up ~1 bit for it.
REPO = Path(__file__).resolve().parents[2]


@dataclasses.dataclass(frozen=True)
class Checkpoints:
    """The checkpoints an export reads (train.py payloads) and their files: the pose model's and one or more
    displacement models' (more: the runtime's regressor is their mean, s2m.model.DispEnsemble)."""

    pose_path: Path
    disp_paths: tuple[Path, ...]
    pose: dict[str, Any]
    disps: tuple[dict[str, Any], ...]

    @property
    def disp(self) -> dict[str, Any]:
        """The first (or only) displacement checkpoint: its inputs and window are every member's."""
        return self.disps[0]


def find_checkpoints(ckpt_dir: Path, latest: bool = False, disp: Sequence[Path] = ()) -> Checkpoints:
    """``pose_best.pt`` / ``disp_best.pt`` of ckpt_dir (``latest``: ``pose.pt`` / ``disp.pt``); ``disp``: the
    displacement checkpoints to use instead (several: their mean is the runtime's regressor).

    They may have been trained with other normalisation statistics than the pose model (e.g. on another version
    of a dataset): :func:`load_models` then re-expresses each displacement model in the pose model's, exactly.

    Raises:
        ModelArtifactError: a checkpoint is missing or of the wrong stage/kind, a displacement model's window
            differs from the pose model's, or the displacement models read different inputs.
    """
    suffix = "" if latest else "_best"
    pose_path = ckpt_dir / f"pose{suffix}.pt"
    disp_paths = tuple(disp) or (ckpt_dir / f"disp{suffix}.pt",)
    for p in (pose_path, *disp_paths):
        if not p.is_file():
            raise ModelArtifactError(f"checkpoint {p} not found (train both stages, or pass --disp CKPT)")
    ck = Checkpoints(pose_path, disp_paths, load_checkpoint(pose_path), tuple(load_checkpoint(p) for p in disp_paths))
    pc = PoseConfig(**ck.pose["model_args"])
    if ck.pose["stage"] != "pose" or pc.kind not in ("s2m", "s2m_std_xattn") or pc.combined_disp:
        raise ModelArtifactError(f"{pose_path}: stage {ck.pose['stage']!r}, kind {pc.kind!r}, combined_disp "
                                 f"{pc.combined_disp}: the runtime needs a diffusion pose model without combined disp")  # fmt: skip
    first = DispConfig(**ck.disp["model_args"])
    for disp_path, d in zip(disp_paths, ck.disps, strict=True):
        dc = DispConfig(**d["model_args"])
        if d["stage"] != "disp" or dc.kind == "double_integration":
            raise ModelArtifactError(
                f"{disp_path}: stage {d['stage']!r}, kind {dc.kind!r}: expected a learned disp model"
            )
        if pc.window != dc.window:
            raise ModelArtifactError(f"{disp_path}: window {dc.window} != pose window {pc.window} ({pose_path})")
        if dc.inputs != first.inputs:
            raise ModelArtifactError(f"{disp_path}: reads inputs {dc.inputs!r}, {disp_paths[0]} reads "
                                     f"{first.inputs!r}: an ensemble's members share one input")  # fmt: skip
    return ck


def load_models(ck: Checkpoints) -> tuple[S2MDenoiser, nn.Module, NormStats]:
    """The eval-mode torch models and the pose model's training normalisation, which the runtime applies to
    both (each displacement model rebased onto it by :func:`rebase_disp_norm` where its own differs; several
    are wrapped in one s2m.model.DispEnsemble)."""
    pose = S2MDenoiser(PoseConfig(**ck.pose["model_args"]))
    pose.load_state_dict(ck.pose["model"])
    stats = NormStats.from_state_dict(ck.pose["norm_stats"])
    members = []
    for path, d, same in zip(ck.disp_paths, ck.disps, norm_stats_equal(ck), strict=True):
        dc = DispConfig(**d["model_args"])
        disp = build_disp_model(dc)
        assert disp is not None  # find_checkpoints refused double integration
        disp.load_state_dict(d["model"])
        if not same:
            log.info("%s: normalisation statistics differ from %s's: rebased onto them", path, ck.pose_path)
            rebase_disp_norm(disp, DISP_INPUTS[dc.inputs], NormStats.from_state_dict(d["norm_stats"]), stats)
        members.append(disp.eval())
    return pose.eval(), (members[0] if len(members) == 1 else DispEnsemble(members).eval()), stats


def norm_stats_equal(ck: Checkpoints) -> list[bool]:
    """Per displacement checkpoint: was it trained with the pose model's normalisation of insoles and
    displacements (the joints' statistics are the pose model's alone)."""
    keys = ("insole_mean", "insole_std", "disp_std")
    return [all(torch.equal(ck.pose["norm_stats"][k], d["norm_stats"][k]) for k in keys) for d in ck.disps]


def _first_and_last_linear(disp: nn.Module, n_in: int) -> tuple[nn.Linear, nn.Linear, int]:
    """The input and output Linear layers of a displacement model and how many frames each one's features
    repeat over (1 per frame for the transformer; the window for the MLP over the flattened window)."""
    if isinstance(disp, TransformerRegressor):
        return disp.embed[0], disp.head, 1
    if isinstance(disp, MLPRegressor):
        return disp.net[0], disp.net[-1], disp.net[0].in_features // n_in
    raise ModelArtifactError(f"cannot rebase the normalisation of a {type(disp).__name__}")


@torch.no_grad()
def rebase_disp_norm(disp: nn.Module, channels: tuple[int, ...], own: NormStats, target: NormStats) -> None:
    """Make ``disp`` (trained on insoles normalised with ``own`` and emitting displacements scaled by
    ``own.disp_std``) compute the same function on ``target``'s normalisation, in place and exactly.

    Why exact: a normalisation is affine per channel, x_own = x_target * a + b with a = std_t / std_o and
    b = (mean_t - mean_o) / std_o, and the model's first op is a Linear layer, W x_own + c = (W a) x_target +
    (W b + c); the output's scale folds into the last Linear layer the same way (displacements have mean 0).
    """
    first, last, reps = _first_and_last_linear(disp, len(channels))
    ch = list(channels)
    a = (target.insole_std[ch] / own.insole_std[ch]).repeat(reps)
    b = ((target.insole_mean[ch] - own.insole_mean[ch]) / own.insole_std[ch]).repeat(reps)
    first.bias += first.weight @ b.to(first.weight.dtype)
    first.weight *= a.to(first.weight.dtype)
    out = (own.disp_std / target.disp_std).repeat(last.out_features // own.disp_std.numel())
    last.weight *= out[:, None].to(last.weight.dtype)
    last.bias *= out.to(last.bias.dtype)


def condition_names(pose: S2MDenoiser) -> list[str]:
    """The encoder's outputs = the denoiser's condition inputs: k0, v0, k1, v1, ... [, cond_tokens]."""
    names = [f"{kind}{i}" for i in range(pose.cfg.n_layer) for kind in ("k", "v")]
    return names + (["cond_tokens"] if pose.cfg.cond_tokens else [])


class EncoderGraph(nn.Module):
    """insole (1, W, 50) -> k0, v0, k1, v1, ... (1, 8, W, d/8) [, cond_tokens (1, 3W, d)]: once per window."""

    def __init__(self, model: S2MDenoiser) -> None:
        super().__init__()
        self.model = model

    def forward(self, insole: Tensor) -> tuple[Tensor, ...]:
        cond = self.model.encode_condition(insole)
        tokens = () if cond.tokens is None else (cond.tokens,)
        return tuple(z for kv in cond.kv for z in kv) + tokens


class DenoiserGraph(nn.Module):
    """x_t (1, W, D), t (1,) float timestep, known_mask (1, W) 0/1, k0, v0, ... [, cond_tokens] -> x0 (1, W, D)."""

    def __init__(self, model: S2MDenoiser) -> None:
        super().__init__()
        self.model = model

    def forward(self, x_t: Tensor, t: Tensor, known_mask: Tensor, *cond: Tensor) -> Tensor:
        n_kv = 2 * self.model.cfg.n_layer
        kv = [(cond[2 * i], cond[2 * i + 1]) for i in range(n_kv // 2)]
        tokens = cond[n_kv] if len(cond) > n_kv else None
        return self.model.denoise(x_t, t, Condition(kv, tokens), known_mask > 0.5)


def _export(module: nn.Module, args: tuple[Tensor, ...], path: Path, inputs: list[str], outputs: list[str]) -> dict[str, Any]:  # fmt: skip
    """Legacy (TorchScript) ONNX export at :data:`OPSET`, static shapes; returns the io spec of the graph.

    The module is put in eval mode first: the exporter restores the mode it found, recursively, so a fresh
    (training-mode) wrapper would switch dropout back on in the wrapped model.
    """
    module.eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # legacy-exporter deprecation, tracer notes on static shapes
        outs = module(*args)
        torch.onnx.export(module, args, str(path), input_names=inputs, output_names=outputs, opset_version=OPSET,
                          do_constant_folding=True, dynamo=False)  # fmt: skip
    outs = outs if isinstance(outs, tuple) else (outs,)
    return {"inputs": {n: list(a.shape) for n, a in zip(inputs, args, strict=True)},
            "outputs": {n: list(o.shape) for n, o in zip(outputs, outs, strict=True)}}  # fmt: skip


def export_graphs(
    pose: S2MDenoiser, disp: nn.Module, disp_channels: int, out: Path
) -> dict[str, dict[str, Any]]:
    """Write encoder.onnx, denoiser.onnx, disp.onnx into out; returns io specs by role."""
    W, D = pose.cfg.window, pose.cfg.state_dim
    insole = torch.randn(1, W, INSOLE_CHANNELS)
    cond_names = condition_names(pose)
    io = {"encoder": _export(EncoderGraph(pose), (insole,), out / "encoder.onnx", ["insole"], cond_names)}
    with torch.no_grad():
        cond = EncoderGraph(pose)(insole)
    known = (torch.arange(W) < W // 2).float()[None]
    args = (torch.randn(1, W, D), torch.tensor([100.0]), known, *cond)
    io["denoiser"] = _export(
        DenoiserGraph(pose), args, out / "denoiser.onnx", ["x_t", "t", "known_mask", *cond_names], ["x0"]
    )
    io["disp"] = _export(
        disp, (torch.randn(1, W, disp_channels),), out / "disp.onnx", ["disp_input"], ["disp"]
    )
    return io


def quantize_int8(out: Path) -> None:
    """``<role>_int8.onnx`` beside each float graph: MatMul-only dynamic int8 (:data:`INT8_SCHEME`).

    MatMuls between two activations (attention scores) stay float: the quantizer needs a constant B.
    """
    from onnxruntime.quantization import QuantType, quantize_dynamic  # training-side tool, not the runtime

    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # the quantizer logs every tensor on the root logger
    try:
        for role in GRAPH_ROLES:
            quantize_dynamic(out / f"{role}.onnx", out / f"{role}_int8.onnx", op_types_to_quantize=["MatMul"],
                             weight_type=QuantType.QInt8, per_channel=False, reduce_range=True)  # fmt: skip
    finally:
        root.setLevel(level)


def git_revision() -> dict[str, Any]:
    """{"sha", "dirty"} of the repository (read-only git calls); sha None outside a checkout."""

    def git(*a: str) -> str | None:
        try:
            r = subprocess.run(
                ["git", "-C", str(REPO), *a], capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return r.stdout.strip()

    sha = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"sha": sha, "dirty": bool(status) if status is not None else None}


def dataset_provenance(data: dict[str, Any]) -> dict[str, Any]:
    """The training data config plus the dataset's summary.json (when the npz dataset is reachable)."""
    out: dict[str, Any] = {"data_config": data, "summary": None}
    if data.get("source") == "npz":
        for base in (Path.cwd(), REPO):
            summary = base / data["dir"] / "summary.json"
            if summary.is_file():
                out["summary_path"], out["summary_sha256"] = str(summary), sha256_of(summary)
                out["summary"] = json.loads(summary.read_text(encoding="utf-8"))
                break
    return out


def build_manifest(name: str, ck: Checkpoints, pose: S2MDenoiser, stats: NormStats, io: dict[str, Any],
                   run: ModelConfig, int8: bool, out: Path) -> dict[str, Any]:  # fmt: skip
    """The manifest (format_version 1): everything :class:`edge.model.PoseModel` verifies and needs."""
    cfg, data = pose.cfg, ck.pose["config"]["data"]
    norm = {k: v.tolist() for k, v in stats.state_dict().items()}
    norm["disp_mean"] = [0.0] * len(norm["disp_std"])  # displacements are scaled only (s2m.data.NormStats)
    roles = [*GRAPH_ROLES, *(f"{r}_int8" for r in GRAPH_ROLES if int8)]
    disp_cfg = ck.disp["model_args"]
    if len(ck.disps) > 1:  # s2m.model.DispEnsemble: s2m-recover rebuilds it from the members' configs
        disp_cfg = {"kind": "ensemble", "inputs": disp_cfg["inputs"], "window": disp_cfg["window"],
                    "members": [d["model_args"] for d in ck.disps]}  # fmt: skip
    canonical = bool(data.get("canonical_heading", False))
    from_contact = canonical and bool(data.get("heading_from_contact", False))
    for disp_path, d in zip(ck.disp_paths, ck.disps, strict=True):
        disp_data = d["config"]["data"]
        for key, value in (("canonical_heading", canonical), ("heading_from_contact", from_contact)):
            if (canonical or key == "canonical_heading") and bool(disp_data.get(key, False)) != value:
                raise ModelArtifactError(f"{disp_path}: trained {'without' if value else 'with'} data.{key}, "
                                         f"unlike {ck.pose_path}: the runtime turns both models' windows the same way")  # fmt: skip
    return {
        "format_version": MANIFEST_FORMAT_VERSION, "name": name,
        "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "git": git_revision(), "joint_names": list(JOINT_NAMES),
        "rate_hz": float(data["fps"]), "window_frames": cfg.window, "state_dim": cfg.state_dim,
        "hop": run.hop_frames, "lookahead": run.lookahead_frames, "steps": run.steps,
        "pose_model": dataclasses.asdict(cfg), "disp_model": disp_cfg,
        "diffusion": {"prediction": "x0", "sampler": "ddim eta=0, known-history replacement every step",
                      "schedule_steps": cfg.diffusion_steps, "beta_start": cfg.beta_start, "beta_end": cfg.beta_end,
                      "zero_terminal_snr": cfg.zero_terminal_snr,
                      "alpha_bar": [float(a) for a in pose.schedule.alpha_bar]},
        "disp_input_channels": list(DISP_INPUTS[disp_cfg["inputs"]]),
        "canonical_heading": canonical, "heading_from_contact": from_contact,
        "normalization": norm, "opset": OPSET, "io": io,
        "quantization": {"float": None, "int8": INT8_SCHEME if int8 else None},
        "training": {"pose_checkpoint": {"path": str(ck.pose_path), "step": ck.pose["step"], "sha256": sha256_of(ck.pose_path)},
                     "disp_checkpoints": [{"path": str(p), "step": d["step"], "sha256": sha256_of(p), "norm_rebased_onto_pose": not same}
                                          for p, d, same in zip(ck.disp_paths, ck.disps, norm_stats_equal(ck), strict=True)],
                     "config": ck.pose["config"], "disp_configs": [d["config"] for d in ck.disps], **dataset_provenance(data)},
        "evaluation": {"checkpoint": {"pose_val_mpjpe_cm": ck.pose["best_val"], "disp_val_mrpe_cm": [d["best_val"] for d in ck.disps],
                                      "pose_eval_ddim_steps": ck.pose["config"]["train"]["eval_ddim_steps"]}},
        "files": {r: {"path": f"{r}.onnx", "sha256": sha256_of(out / f"{r}.onnx")} for r in roles},
    }  # fmt: skip


def parity(model_dir: Path, ck: Checkpoints, pose: S2MDenoiser, disp: nn.Module, stats: NormStats,
           run: ModelConfig, n_windows: int) -> dict[str, Any]:  # fmt: skip
    """Runtime (onnxruntime) vs torch on up to n_windows validation windows, streaming-shaped.

    Each window keeps its first W - hop - lookahead frames known (ground truth, as streaming history) and
    starts from the runtime's fixed noise. Returns max relative error of float x0 and disp, and MPJPE (cm,
    over the unknown frames) of torch, float and int8 against the ground truth and of int8 against float.
    """
    data = DataConfig(**ck.pose["config"]["data"])
    val = WindowDataset(load_data(data)[1], pose.cfg.window, data.val_stride)
    idx = torch.linspace(0, len(val) - 1, min(n_windows, len(val))).round().long()  # spread over the split
    # in the model's frame (turned to each window's heading for a data.canonical_heading model)
    ins, x0_true, _ = prepare(to_model_frame(val.batch(idx), data, None), stats, False)  # (N, W, 50), (N, W, 66)
    W, H = pose.cfg.window, pose.cfg.window - run.hop_frames - run.lookahead_frames
    known = torch.arange(W) < H
    window = WindowConfig(rate_hz=float(data.fps), window_frames=W)
    manifest = load_manifest(model_dir, rate_hz=window.rate_hz)
    runtimes = {p: PoseModel(manifest, dataclasses.replace(run, precision=p), window) for p in ("float", "int8")
                if p == "float" or f"denoiser_{p}" in manifest.files}  # fmt: skip
    noise = torch.from_numpy(runtimes["float"].noise)[None]
    with torch.no_grad():
        ref = ddim_sample(
            pose, ins, run.steps, known.expand(len(idx), W), x0_true, noise.expand(len(idx), W, -1)
        )
        ref_disp = disp(ins[..., runtimes["float"].disp_channels])
    out: dict[str, Any] = {"windows": len(idx), "steps": run.steps, "known_frames": H}

    def mpjpe_cm(a: np.ndarray, b: np.ndarray) -> float:  # normalised (N, W, 66) -> cm over unknown frames
        ja, jb = (stats.denorm_joints(torch.from_numpy(x[:, H:])) for x in (a, b))
        return float((ja - jb).norm(dim=-1).mean() * 100.0)

    truth, ref_np = x0_true.numpy(), ref.numpy()
    out["torch_mpjpe_cm"] = mpjpe_cm(ref_np, truth)
    float_x0 = truth
    for p, rt in runtimes.items():  # float first
        x0 = np.stack([rt.sample(ins[i].numpy(), known.numpy(), x0_true[i].numpy()) for i in range(len(idx))])
        d = np.stack([rt.displacement(ins[i].numpy()) for i in range(len(idx))])
        scale = max(float(np.abs(ref_np).max()), 1e-12)
        out[p] = {"x0_max_rel_err": float(np.abs(x0 - ref_np).max() / scale),
                  "disp_max_rel_err": float(np.abs(d - ref_disp.numpy()).max() / max(float(ref_disp.abs().max()), 1e-12)),
                  "mpjpe_cm": mpjpe_cm(x0, truth)}  # fmt: skip
        if p == "float":
            float_x0 = x0
        else:
            out[p]["mpjpe_vs_float_cm"] = mpjpe_cm(x0, float_x0)
    return out


def check_out_dir(out: Path, ckpt_dir: Path, disp_ckpt: Sequence[Path] = ()) -> Path:
    """``out`` resolved, once it is safe to replace: absent, or an earlier export (it holds a manifest.json),
    and neither holding nor inside the checkpoints being exported (the export replaces the whole folder).

    Raises:
        ConfigError: anything else (a file, a folder of other things, the run folder itself).
    """
    out = out.resolve()
    sources = [Path(ckpt_dir).resolve(), *(Path(d).resolve() for d in disp_ckpt)]
    for src in sources:
        if out == src or out in src.parents or src in out.parents:
            raise ConfigError(f"--out {out}: holds or is inside {src}, which is being exported; the export "
                              "replaces the whole folder: name another")  # fmt: skip
    if out.exists() and not (out.is_dir() and (out / MANIFEST_NAME).is_file()):
        what = "a file" if not out.is_dir() else f"a folder without {MANIFEST_NAME} (not an earlier export)"
        raise ConfigError(f"--out {out}: is {what}; the export replaces the whole folder: name a new one")
    return out


def export(ckpt_dir: Path, out: Path, run: ModelConfig, int8: bool = True, latest: bool = False,
           disp_ckpt: Sequence[Path] = (), parity_windows: int = 8) -> dict[str, Any]:  # fmt: skip
    """The whole export: graphs, optional int8 copies, manifest, parity (raises ModelArtifactError if float fails)."""
    out = check_out_dir(out, ckpt_dir, disp_ckpt)
    if parity_windows < 1:
        raise ConfigError(f"--parity-windows {parity_windows}: the float parity check needs >= 1 window")
    ck = find_checkpoints(ckpt_dir, latest, disp_ckpt)
    pose, disp, stats = load_models(ck)
    W = pose.cfg.window
    if run.hop_frames + run.lookahead_frames >= W or run.steps > pose.cfg.diffusion_steps:
        raise ConfigError(f"--hop {run.hop_frames} + --lookahead {run.lookahead_frames} must be < window {W}, "
                          f"--steps {run.steps} <= {pose.cfg.diffusion_steps}")  # fmt: skip
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    io = export_graphs(pose, disp, len(DISP_INPUTS[ck.disp["model_args"]["inputs"]]), tmp)
    if int8:
        quantize_int8(tmp)
    manifest = build_manifest(out.name, ck, pose, stats, io, run, int8, tmp)
    (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    result = parity(tmp, ck, pose, disp, stats, run, parity_windows)
    manifest["evaluation"]["export_parity"] = result
    (tmp / MANIFEST_NAME).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    errors = (result["float"]["x0_max_rel_err"], result["float"]["disp_max_rel_err"])
    if not np.isfinite(errors).all():  # NaN > tolerance is False: say it here
        raise ModelArtifactError(f"{tmp}: outputs are not finite (x0, disp max rel err {errors}; a NaN/inf "
                                 "weight?); the export is left there for inspection")  # fmt: skip
    worst = max(errors)
    if worst > FLOAT_TOLERANCE:
        raise ModelArtifactError(f"{tmp}: float ONNX differs from torch by {worst:.2e} relative "
                                 f"(> {FLOAT_TOLERANCE:g}); the export is left there for inspection")  # fmt: skip
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return manifest


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``s2m-export``)."""
    ap = argparse.ArgumentParser(prog="s2m-export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint_dir", type=Path, help="s2m-train output folder (pose_best.pt, disp_best.pt)")
    ap.add_argument(
        "--out", type=Path, required=True, help="model directory to (re)write, e.g. models/default"
    )
    ap.add_argument(
        "--steps", type=int, default=ModelConfig.steps, help="DDIM steps K the manifest validates"
    )
    ap.add_argument("--hop", type=int, default=ModelConfig.hop_frames, help="streaming hop, frames")
    ap.add_argument("--lookahead", type=int, default=ModelConfig.lookahead_frames, help="lookahead, frames")
    ap.add_argument("--int8", action="store_true", help="also write MatMul-only dynamic int8 graphs")
    ap.add_argument("--latest", action="store_true", help="pose.pt/disp.pt instead of the *_best.pt files")
    ap.add_argument("--disp", type=Path, action="append", default=[],
                    help="displacement checkpoint from elsewhere (same window; other normalisation statistics are "
                    "rebased onto the pose model's); repeated: the runtime's regressor is the mean of them all")  # fmt: skip
    ap.add_argument("--parity-windows", type=int, default=8, help="validation windows for the parity check")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        run = ModelConfig(steps=args.steps, hop_frames=args.hop, lookahead_frames=args.lookahead)
        m = export(args.checkpoint_dir, args.out, run, args.int8, args.latest, args.disp, args.parity_windows)
    except (ConfigError, FormatError, ModelArtifactError) as e:  # FormatError: the parity data is unreadable
        log.error("%s", e)
        return 2
    sizes = {r: (args.out.resolve() / f["path"]).stat().st_size for r, f in m["files"].items()}
    log.info("wrote %s: %s", args.out, {r: f"{s / 1e6:.2f} MB" for r, s in sizes.items()})
    print(json.dumps(m["evaluation"]["export_parity"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
