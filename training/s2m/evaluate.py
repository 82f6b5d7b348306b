"""``s2m-eval``: arbitrary-length reconstruction of held-out takes and the paper's tables and figures (§4).

    s2m-eval RUN_DIR [RUN_DIR ...] [--split test] [--steps K] [--history H] [--out docs/results] [--limit N]
             [--reference N]                    # also a K = T (200-step) pass over the first N takes
    s2m-eval --clip BVH --model PATH            # one mocap clip: synth insoles -> runtime -> model -> metrics
    s2m-eval --moticon [TXT ...] --model PATH   # real OpenGo walks: cadence/step times vs the file's events, BVH

Reconstruction (paper §3.5, inpainting after [LDR*22; MDH*24]): a take of F frames is cut into windows of W
frames; window n+1 starts H frames before window n ends and those H frames are given to the sampler as known
history (DDIM inpainting: ``known_mask``/``known_x0``), the last window is aligned to the take's end (its known
prefix is then longer than H). Displacements come from the displacement model on the same windows, each frame
taken from the first window that predicts it as new, and are integrated over the whole take. A take shorter
than W is edge-padded to W and cropped. Regression baselines (mlp, transformer) use the same windows without
history. K defaults to the checkpoint's ``train.eval_ddim_steps`` (the few-step sampler the runtime uses).

Every run prints one JSON object on its last line (STYLE R15). Metric definitions: :mod:`s2m.metrics`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import math
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from edge.cli import INPUT_ERRORS, error_text, folder_problem
from edge.errors import EdgeError
from edge.model_frame import rotate_model_channels, rotate_z, window_heading_rad
from edge.window import pad_frames
from s2m.baselines import double_integration
from s2m.data import DEFAULT_DATASET_DIR, NormStats, load_split
from s2m.eval_report import ground_truth_row, split_takes, summary_of
from s2m.eval_single import gait_check, reconstruct_clip
from s2m.metrics import take_metrics
from s2m.model import (
    DISP_INPUTS,
    POSE_DIM,
    DispConfig,
    PoseConfig,
    S2MDenoiser,
    build_disp_model,
    build_pose_model,
    ddim_sample,
)
from s2m.synth import DEFAULT_SHARED
from s2m.train import load_checkpoint

log = logging.getLogger(__name__)
POSE_LABELS = {
    "s2m": "Ours",
    "s2m_std_xattn": "Ours w/o Insole MHA",
    "mlp": "MLP",
    "transformer": "Transformer",
}
DISP_LABELS = {"imu": "only IMU", "pressure": "only Pressure", "pressure_imu": "Pressure+IMU"}
BATCH_WINDOWS = 64
MOTICON_DIR = DEFAULT_SHARED / "data" / "insole" / "moticon_opengo"  # real walks, no ground truth


class EvaluationError(EdgeError):
    """A run directory, model directory or input that cannot be evaluated (names the path and the reason)."""


@dataclass(frozen=True)
class Reconstruction:
    """One reconstructed take: joints_m (F, 22, 3) root-relative m (runtime world); root_disp_m (F, 3) m per
    frame, None when the model has no displacement predictor."""

    joints_m: np.ndarray
    root_disp_m: np.ndarray | None


class TakeReconstructor(Protocol):
    """Anything that turns whole takes of raw insole frames (F, 50) at ``fps`` into reconstructions.

    ``headings``: per take (F, 2) foot AHRS headings, rad (the split's foot_heading); a heading-canonical
    model (edge.model_frame) needs them, the others ignore them. ``tracks``: per take (F, 2, 6) foot odometry
    (the split's foot_track), read by the runtime's root fusion (exported models); the others ignore them."""

    label: str
    window: int
    fps: float
    windows_run: int  # model windows run so far (cost accounting)

    def reconstruct(self, insoles: Sequence[np.ndarray], headings: Sequence[np.ndarray] | None = None,
                    tracks: Sequence[np.ndarray] | None = None) -> list[Reconstruction]: ...  # fmt: skip


def window_plan(n_frames: int, window: int, history: int) -> list[tuple[int, int]]:
    """(start, n_known) of every window covering frames 0..n_frames-1 (a take shorter than window: one padded
    window at 0). Window n+1 starts ``history`` frames before window n ends; the last one ends at n_frames."""
    if not 0 <= history < window:
        raise ValueError(f"history = {history}: expected 0 <= history < window ({window})")
    plan, done = [(0, 0)], window
    while done < n_frames:
        start = min(done - history, n_frames - window)
        plan.append((start, done - start))
        done = start + window
    return plan


def _pick_checkpoint(run_dir: Path, stage: str, which: str) -> Path | None:
    names = [f"{stage}_best.pt", f"{stage}.pt"] if which == "best" else [f"{stage}.pt"]
    return next((run_dir / n for n in names if (run_dir / n).is_file()), None)


class TorchReconstructor:
    """A training run dir (``pose[_best].pt`` + optional ``disp[_best].pt``) with K-step DDIM inpainting."""

    def __init__(self, run_dir: str | Path, steps: int | None = None, history: int | None = None,
                 seed: int = 0, checkpoint: str = "best") -> None:  # fmt: skip
        run_dir = Path(run_dir)
        pose_path = _pick_checkpoint(run_dir, "pose", checkpoint)
        if pose_path is None:
            if not run_dir.is_dir():
                raise EvaluationError(f"{run_dir}: no such folder (expected an exported model with manifest.json, "
                                      "or an s2m-train run with pose_best.pt)")  # fmt: skip
            raise EvaluationError(f"{run_dir}: neither manifest.json (an exported model) nor pose.pt / pose_best.pt "
                                  "(an s2m-train run)")  # fmt: skip
        ck = load_checkpoint(pose_path)
        self.pose_cfg = PoseConfig(**ck["model_args"])
        self.pose = build_pose_model(self.pose_cfg)
        self.pose.load_state_dict(ck["model"])
        self.pose.eval()
        self.stats = NormStats.from_state_dict(ck["norm_stats"])
        self.config: dict[str, Any] = ck["config"]
        self.pose_step = int(ck["step"])
        self.window, self.fps = self.pose_cfg.window, float(self.config["data"]["fps"])
        self.steps = steps if steps is not None else int(self.config["train"]["eval_ddim_steps"])
        self.history = history if history is not None else self.window // 2
        self.seed, self.windows_run = seed, 0
        self.disp_cfg: DispConfig | None = None
        self.disp: torch.nn.Module | None = None
        self.disp_step: int | None = None
        disp_path = _pick_checkpoint(run_dir, "disp", checkpoint)
        if disp_path is not None:
            dk = load_checkpoint(disp_path)
            self.disp_cfg, self.disp_step = DispConfig(**dk["model_args"]), int(dk["step"])
            self.disp = build_disp_model(self.disp_cfg)
            self.disp_stats = NormStats.from_state_dict(dk["norm_stats"])
            if self.disp is not None:
                self.disp.load_state_dict(dk["model"])
                self.disp.eval()
        self.canonical_heading = bool(self.config["data"].get("canonical_heading", False))
        self.heading_from_contact = bool(self.config["data"].get("heading_from_contact", False))
        self.label = f"{run_dir.name}: {self.describe()}"

    def describe(self) -> str:
        """The paper's name of this pose/displacement combination (Tables 1-2)."""
        pose = POSE_LABELS[self.pose_cfg.kind]
        if self.pose_cfg.inputs != "all":
            pose += f" (only {'IMU' if self.pose_cfg.inputs == 'imu' else 'Pressure'})"
        # beyond the paper: the insole token path and the few-step timestep focus
        if isinstance(self.pose, S2MDenoiser):  # (a regressor's config may carry them: it ignores them)
            if self.pose_cfg.cond_tokens:
                pose += " + insole tokens"
            if focus := self.config["train"].get("focus_share", 0.0):
                pose += f" + focus {focus:g}"
            if self.config["data"].get("canonical_heading", False):
                pose += " + heading frame" + (" (contact)" if self.config["data"].get("heading_from_contact") else "")
        if self.pose_cfg.velocity_weight:
            pose += f" + velocity loss {self.pose_cfg.velocity_weight:g}"
        if self.pose_cfg.combined_disp:
            return f"{pose} / Combined"
        d = self.disp_cfg
        if d is None:
            return f"{pose} / no disp"
        if d.kind != "transformer":
            return f"{pose} / {'Double Integration' if d.kind == 'double_integration' else 'MLP'}"
        return f"{pose} / Ours ({DISP_LABELS[d.inputs]}{', w/o Cumsum' if d.cumsum_weight == 0 else ''})"

    @property
    def has_disp(self) -> bool:
        return self.pose_cfg.combined_disp or self.disp_cfg is not None

    def _noise(self, take: int, win: int) -> torch.Tensor:
        g = torch.Generator().manual_seed(zlib.crc32(f"{self.seed}/{take}/{win}".encode()))
        return torch.randn(self.window, self.pose_cfg.state_dim, generator=g)

    @torch.no_grad()
    def _windows(self, ins_raw: np.ndarray, known: torch.Tensor, known_x0: torch.Tensor,
                 noise: torch.Tensor) -> tuple[torch.Tensor, np.ndarray | None]:  # fmt: skip
        """(B, W, 50) raw insole, (B, W) mask, (B, W, D) normalised history, (B, W, D) x_T ->
        normalised pose state (B, W, D) and displacement (B, W, 3) m (None without a predictor)."""
        ins = self.stats.norm_insole(torch.from_numpy(ins_raw))
        if isinstance(self.pose, S2MDenoiser):
            x = ddim_sample(self.pose, ins, self.steps, known_mask=known, known_x0=known_x0, noise=noise)
        else:
            x = self.pose(ins)
        if self.pose_cfg.combined_disp:
            return x, self.stats.denorm_disp(x[..., POSE_DIM:]).numpy()
        if self.disp_cfg is None:
            return x, None
        if self.disp is None:
            return x, double_integration(ins_raw, self.fps)
        d_ins = self.disp_stats.norm_insole(torch.from_numpy(ins_raw))[
            ..., list(DISP_INPUTS[self.disp_cfg.inputs])
        ]
        return x, self.disp_stats.denorm_disp(self.disp(d_ins)).numpy()

    def _turn(self, x: torch.Tensor, angle_rad: np.ndarray) -> torch.Tensor:
        """(B, W, D) normalised pose state turned about Z by angle (B,) rad, in metres (and m/frame)."""
        j = rotate_z(self.stats.denorm_joints(x[..., :POSE_DIM]).numpy(), angle_rad)
        out = [self.stats.norm_joints(torch.from_numpy(j))]
        if self.pose_cfg.combined_disp:
            d = rotate_z(self.stats.denorm_disp(x[..., POSE_DIM:]).numpy(), angle_rad)
            out.append(self.stats.norm_disp(torch.from_numpy(d)))
        return torch.cat(out, -1).float()

    def _canonical_windows(self, ins_raw: np.ndarray, heading_raw: np.ndarray, known: torch.Tensor,
                           known_x0: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, np.ndarray | None]:  # fmt: skip
        """:meth:`_windows` in each window's heading frame; history in and results out in the world frame."""
        angle = window_heading_rad(heading_raw, ins_raw if self.heading_from_contact else None)  # (B,)
        x, d = self._windows(rotate_model_channels(ins_raw, -angle).astype(np.float32), known,
                             self._turn(known_x0, -angle), noise)  # fmt: skip
        return self._turn(x, angle), None if d is None else rotate_z(d, angle).astype(np.float32)

    def reconstruct(self, insoles: Sequence[np.ndarray], headings: Sequence[np.ndarray] | None = None,
                    tracks: Sequence[np.ndarray] | None = None) -> list[Reconstruction]:  # fmt: skip
        """Reconstruct whole takes (the root as the model's displacement alone: ``tracks`` are for the runtime's
        root fusion, which only the exported model's stream runs); the n-th windows of all takes run as one batch (takes are independent)."""
        W, D = self.window, self.pose_cfg.state_dim
        if self.canonical_heading and headings is None:
            raise EvaluationError(f"{self.label}: a heading-frame model needs the takes' foot headings")
        plans = [window_plan(len(x), W, self.history) for x in insoles]

        def pad(x: np.ndarray) -> np.ndarray:  # a take shorter than the window: training's padding
            return pad_frames(x, W).astype(np.float32)

        padded = [pad(x) for x in insoles]
        padded_h = [pad(h) for h in headings] if headings is not None else None
        state = [torch.zeros(len(p), D) for p in padded]
        disp = [np.zeros((len(p), 3), np.float32) for p in padded]
        for n in range(max(len(p) for p in plans)):
            active = [i for i, p in enumerate(plans) if n < len(p)]
            self.windows_run += len(active)
            for c in range(0, len(active), BATCH_WINDOWS):
                chunk = active[c : c + BATCH_WINDOWS]
                se = [plans[i][n] for i in chunk]
                known = torch.arange(W)[None, :] < torch.tensor([k for _, k in se])[:, None]
                args = (np.stack([padded[i][s : s + W] for i, (s, _) in zip(chunk, se)]), known,
                        torch.stack([state[i][s : s + W] for i, (s, _) in zip(chunk, se)]),
                        torch.stack([self._noise(i, n) for i in chunk]))  # fmt: skip
                if self.canonical_heading and padded_h is not None:
                    h = np.stack([padded_h[i][s : s + W] for i, (s, _) in zip(chunk, se)])
                    x, d = self._canonical_windows(args[0], h, *args[1:])
                else:
                    x, d = self._windows(*args)
                for b, (i, (s, k)) in enumerate(zip(chunk, se)):
                    state[i][s + k : s + W] = x[b, k:]
                    if d is not None:
                        disp[i][s + k : s + W] = d[b, k:]
        out = []
        for x, st, dp in zip(insoles, state, disp):
            joints = self.stats.denorm_joints(st[: len(x), :POSE_DIM]).numpy()
            joints[:, 0] = 0.0  # the representation's root is the origin by definition (as edge.pose_stream)
            out.append(Reconstruction(joints, dp[: len(x)] if self.has_disp else None))
        return out


class StreamingReconstructor:
    """The runtime's path: an exported model (``edge.model.PoseModel``, ONNX + manifest.json) driven hop by hop
    by ``edge.pose_stream.StreamingPoseEstimator`` exactly as edge-run streams (K, hop, lookahead from
    ``edge.config.ModelConfig``). A take ends as a stream does: its last window emits its last frames too
    (``StreamingPoseEstimator.finish``); a take shorter than the window as a stream that ends before its first
    full window: one pass over it padded with its last frame, as training and :class:`TorchReconstructor` pad it,
    or where it keeps a gait, its denoiser pass inside that gait (``model.short_stream_periodic``; no poses under
    ``model.min_stream_frames``).

    ``model`` is anything PoseModel-shaped (window_frames, cfg, manifest.rate_hz, canonical_heading, norm, sample,
    displacement).
    ``finish``: an ``edge.config.EdgeConfig`` whose output chain (``edge.pose_filter.PoseFinish``: smoothing, foot
    lock) runs on every pose as in edge-run; None: the model's own output.
    ``odometry``: an ``edge.config.OdometryConfig`` for the stream's root fusion (``edge.root_fusion``, on takes
    given their foot odometry); None: the root is the displacement regressor's alone.
    """

    def __init__(self, model: Any, label: str, finish: Any = None, odometry: Any = None) -> None:
        self.model, self.label = model, label
        self.finish_cfg, self.odometry = finish, odometry
        self.window, self.fps = int(model.window_frames), float(model.manifest.rate_hz)
        self.hop, self.lookahead, self.steps = (
            model.cfg.hop_frames,
            model.cfg.lookahead_frames,
            model.cfg.steps,
        )
        self.history = self.window - self.hop - self.lookahead
        self.windows_run = 0

    @classmethod
    def from_dir(cls, model_dir: str | Path, steps: int | None, **overrides: Any) -> StreamingReconstructor:
        """Load and verify ``model_dir`` against the runtime's window/model config (K = --steps; other
        ``edge.config.ModelConfig`` fields such as hop_frames, lookahead_frames, precision as keywords)."""
        from edge.config import ModelConfig, WindowConfig
        from edge.model import PoseModel

        finish, odometry = overrides.pop("finish", None), overrides.pop("odometry", None)
        overrides.setdefault("mirror_pose", "on")  # scores must not depend on the CPUs of the box ("auto")
        cfg = ModelConfig(dir=str(model_dir), **({"steps": steps} if steps is not None else {}), **overrides)
        label = (f"{Path(model_dir).name}: onnx stream K={cfg.steps} hop={cfg.hop_frames} "
                 f"L={cfg.lookahead_frames} {cfg.precision}{finish_label(finish)}"
                 f"{' + root fusion' if odometry is not None and odometry.fusion else ''}"
                 f"{', no periodic cold start' if cfg.cold_start_past_frames == 0 else ''}"
                 f"{', no hop cross-fade' if not cfg.crossfade_hops else ''}"
                 f"{', short streams padded' if not cfg.short_stream_periodic else ''}"
                 f"{', stream ends at the window edge' if not cfg.stream_end_periodic else ''}"
                 f"{mirror_label(cfg)}")  # fmt: skip
        return cls(PoseModel.from_config(cfg, WindowConfig()), label, finish, odometry)

    def reconstruct(self, insoles: Sequence[np.ndarray], headings: Sequence[np.ndarray] | None = None,
                    tracks: Sequence[np.ndarray] | None = None) -> list[Reconstruction]:  # fmt: skip
        hs = headings if headings is not None else [None] * len(insoles)
        ts = tracks if tracks is not None else [None] * len(insoles)
        return [finished_reconstruction(self.stream(x, h, t), len(x), self.finish_cfg)
                for x, h, t in zip(insoles, hs, ts, strict=True)]  # fmt: skip

    def stream(self, x: np.ndarray, heading: np.ndarray | None = None, track: np.ndarray | None = None) -> list[Any]:
        """The model's own ``edge.pose.PoseFrame`` stream for one take's (F, 50) insole frames, in order,
        indices 0..F-1 (and the padding's few beyond). ``heading`` (F, 2) rad: each foot's AHRS heading,
        given to the runtime as a pure-yaw orientation (all a heading-frame model reads of it). ``track``
        (F, 2, 6): each foot's odometry (edge.window SL_ODOMETRY); None: no foot is ever at trusted zero
        velocity, so a root fusion changes nothing."""
        from edge.config import WindowConfig
        from edge.pose_stream import StreamingPoseEstimator
        from edge.window import (
            FOOT_VECTOR_SIZE,
            IX_CONTACT,
            IX_FORCE,
            SL_ODOMETRY,
            SL_QUAT,
            AlignedFrame,
            WindowBuffer,  # fmt: skip
        )

        W = self.window
        est = StreamingPoseEstimator(self.model, self.odometry)
        buf = WindowBuffer(WindowConfig(rate_hz=self.fps, window_frames=W, capacity_frames=2 * W))
        if self.model.canonical_heading and heading is None:
            raise EvaluationError(f"{self.label}: a heading-frame model needs the take's foot headings")
        # A take ends as a stream ends (finish()); one shorter than the window as a stream that ends before its
        # first full window: its frames read once (edge.pose_stream: padded with its last, or inside its gait).
        half = 0.5 * (heading if heading is not None else np.zeros((len(x), 2)))
        poses: list[Any] = []
        for f, row in enumerate(x):
            feet = np.zeros((2, FOOT_VECTOR_SIZE), np.float32)
            feet[:, :25] = row.reshape(2, 25)
            # a yaw-only orientation: the channels hold world acc already, the heading frame reads the yaw
            feet[:, SL_QUAT.start], feet[:, SL_QUAT.stop - 1] = np.cos(half[f]), np.sin(half[f])
            feet[:, IX_CONTACT] = feet[:, IX_FORCE] > 30.0
            if track is not None:
                feet[:, SL_ODOMETRY] = track[f]
            buf.append(AlignedFrame(f, f / self.fps, feet, np.zeros(2, bool)))
            last = f + 1 == len(x)
            if f + 1 >= W and ((f + 1 - W) % self.hop == 0 or last):
                self.windows_run += 1
                poses.extend(est.finish(buf.latest()) if last else est.update(buf.latest()))
        if 0 < len(x) < W:
            self.windows_run += 1
            poses.extend(est.finish(buf.latest(len(x))))
        est.close()
        return poses


def finished_reconstruction(poses: Sequence[Any], frames: int, finish: Any = None) -> Reconstruction:
    """A take's Reconstruction from its streamed poses (``StreamingReconstructor.stream``), through the output
    chain of ``finish`` (an ``edge.config.EdgeConfig``; None: the poses as they are)."""
    from edge.pose_filter import PoseFinish

    chain = PoseFinish(finish) if finish is not None else None
    world = np.full((frames, 22, 3), np.nan, np.float32)
    for p in poses:
        p = chain.update(p) if chain is not None else p
        if p.index < frames:
            world[p.index] = p.joints_m
    root = world[:, 0]
    disp = np.zeros_like(root)
    disp[1:] = np.diff(root, axis=0)
    return Reconstruction(world - root[:, None], disp)


def mirror_label(cfg: Any) -> str:
    """'' with both mirror averages on (the default), else which of them is off (an edge.config.ModelConfig)."""
    off = [name for name, on in (("pose", cfg.mirror_pose != "off"), ("root", cfg.mirror_root)) if not on]
    return f", no mirror average ({' and '.join(off)})" if off else ""


def finish_label(finish: Any) -> str:
    """' + smoothing + foot lock' (the stages an EdgeConfig's output chain has on), '' for None."""
    if finish is None:
        return ""
    return "".join(f" + {name}" for name, on in (("smoothing", finish.smoothing.enabled),
                                                  ("foot lock", finish.foot_lock.enabled)) if on)  # fmt: skip


def open_reconstructor(path: str | Path, steps: int | None, history: int | None, seed: int, checkpoint: str,
                       finish: bool = False, fusion: bool = True, cold_start: bool = True,
                       mirror: bool = True, short_stream: bool = True,
                       stream_end: bool = True) -> TakeReconstructor:  # fmt: skip
    """A training run dir (torch) or an exported model dir (manifest.json: ONNX via edge.pose_stream, its root
    fused with the feet's odometry as edge-run does unless ``fusion`` is False, its cold starts with a periodic
    past (``edge.config.ModelConfig.cold_start_past_frames``) unless ``cold_start`` is False, each window also
    read mirrored for pose and root (``mirror_pose``, ``mirror_root``) unless ``mirror`` is False, a take shorter
    than the window that keeps a gait read inside it (``short_stream_periodic``) unless ``short_stream`` is False,
    a take's last frames read with its gait's continuation as their future (``stream_end_periodic``) unless
    ``stream_end`` is False; with ``finish``, then through edge-run's default output chain: smoothing and foot lock)."""
    from edge.config import EdgeConfig, OdometryConfig

    p = Path(path)
    if (p / "manifest.json").is_file():
        return StreamingReconstructor.from_dir(p, steps, finish=EdgeConfig() if finish else None,
                                               odometry=OdometryConfig(fusion=fusion),
                                               **({} if cold_start else {"cold_start_past_frames": 0}),
                                               **({} if mirror else {"mirror_pose": "off", "mirror_root": False}),
                                               **({} if short_stream else {"short_stream_periodic": False}),
                                               **({} if stream_end else {"stream_end_periodic": False}))  # fmt: skip
    return TorchReconstructor(p, steps, history, seed, checkpoint)


def evaluate_takes(recon: TakeReconstructor, takes: list[dict[str, Any]]) -> dict[str, Any]:
    """Reconstruct and score every take; per-take metrics, Summary per metric (over takes) and cost."""
    t0, w0 = time.perf_counter(), recon.windows_run
    headings = [t["foot_heading"] for t in takes] if all("foot_heading" in t for t in takes) else None
    tracks = [t["foot_track"] for t in takes] if all("foot_track" in t for t in takes) else None
    recs = recon.reconstruct([t["insole"] for t in takes], headings, tracks)
    wall, n_win = time.perf_counter() - t0, recon.windows_run - w0
    per_take = []
    for t, r in zip(takes, recs):
        m = take_metrics(r.joints_m, t["joints"], r.root_disp_m, t["root_disp"], t["insole"], recon.fps)
        per_take.append({"name": t["name"], "group": t["group"], "category": t.get("category", t["group"]),
                         "frames": len(t["insole"]), **m})  # fmt: skip
    cost = {"wall_s": round(wall, 3), "s_per_take": round(wall / max(len(takes), 1), 4),
            "ms_per_window": round(1000 * wall / max(n_win, 1), 2), "windows": n_win,
            "s_per_data_minute": round(wall / max(sum(p["frames"] for p in per_take) / recon.fps / 60, 1e-9), 2)}  # fmt: skip
    return {"label": recon.label, "per_take": per_take, "recs": recs, "cost": cost,
            "summary": summary_of(per_take)}  # fmt: skip


def _results(paths: list[str], args: argparse.Namespace, takes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Few-step results of every model, plus the K = T reference rows over the first ``--reference`` takes."""
    results = []
    ways = {"on": (True,), "off": (False,), "both": (True, False)}
    for p, fusion, cold, mirror, short, end in itertools.product(paths, ways[args.root_fusion], ways[args.cold_start],
                                                                 ways[args.mirror], ways[args.short_stream],
                                                                 ways[args.stream_end]):  # fmt: skip
        recon = open_reconstructor(p, args.steps, args.history, args.seed, args.checkpoint, args.finish, fusion,
                                   cold, mirror, short, end)  # fmt: skip
        res = evaluate_takes(recon, takes)
        res["cost"].update(steps=getattr(recon, "steps", None), history=getattr(recon, "history", None))
        res["meta"] = {
            "pose_step": getattr(recon, "pose_step", None),
            "disp_step": getattr(recon, "disp_step", None),
        }
        results.append(res)
        log.info("%s: %s", recon.label, {k: str(v) for k, v in res["summary"].items()})
        if args.reference and isinstance(recon, TorchReconstructor) and isinstance(recon.pose, S2MDenoiser):
            pick = sorted(
                {int(i) for i in np.linspace(0, len(takes) - 1, min(args.reference, len(takes))).round()}
            )
            per = [res["per_take"][i] for i in pick]  # spread over the split: both categories
            tag = f"({len(pick)} takes spread over the split)"
            results.append({"label": f"{recon.label} K={recon.steps} {tag}", "cost": {}, "per_take": per,
                            "summary": summary_of(per)})  # fmt: skip
            recon.steps = recon.pose_cfg.diffusion_steps
            ref = evaluate_takes(recon, [takes[i] for i in pick])
            ref["label"] = f"{recon.label} K={recon.steps} {tag}"
            ref["cost"].update(steps=recon.steps, history=recon.history)
            ref.pop("recs")
            results.append(ref)
    for p, (text, odometry) in itertools.product(paths, args.odometry_variant):
        if not (Path(p) / "manifest.json").is_file():
            raise EvaluationError(f"--odometry-variant {text!r}: {p} is no exported model (manifest.json)")
        from edge.config import EdgeConfig

        recon = StreamingReconstructor.from_dir(p, args.steps, finish=EdgeConfig() if args.finish else None,
                                                odometry=odometry)  # fmt: skip
        recon.label += f" odometry {text}"
        res = evaluate_takes(recon, takes)
        res["cost"].update(steps=recon.steps, history=recon.history)
        results.append(res)
        log.info("%s: %s", recon.label, {k: str(v) for k, v in res["summary"].items()})
    return results


def _run_split(args: argparse.Namespace) -> dict[str, Any]:
    from s2m.eval_report import json_summary, write_report

    first = open_reconstructor(args.runs[0], args.steps, args.history, args.seed, args.checkpoint, args.finish)
    data_dir = Path(args.data or getattr(first, "config", {}).get("data", {}).get("dir", DEFAULT_DATASET_DIR))
    takes = split_takes(load_split(data_dir / f"{args.split}.npz"), args.limit)
    results = _results(args.runs, args, takes) + [ground_truth_row(takes, first.fps)]
    header = (f"# s2m-eval: {data_dir}/{args.split}.npz, {len(takes)} takes, "
              f"{sum(len(t['insole']) for t in takes) / first.fps / 60:.1f} min\n\n"
              "Whole takes reconstructed with autoregressive DDIM inpainting (window W, history H); metric "
              "definitions in training/s2m/metrics.py. mean(std) over takes.")  # fmt: skip
    files = write_report(results, takes, first.fps, Path(args.out), header)
    return {
        "split": args.split,
        "takes": len(takes),
        "models": json_summary(results),
        "files": [str(f) for f in files],
    }


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="s2m-eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", help="training run dirs (or exported model dirs) to compare")
    ap.add_argument("--split", default="test", help="split npz under the data dir (default test)")
    ap.add_argument("--data", help="data dir (default: the first checkpoint's data.dir)")
    ap.add_argument(
        "--steps", type=int, help="DDIM steps K (default: the checkpoint's train.eval_ddim_steps)"
    )
    ap.add_argument("--history", type=int, help="inpainting history H, frames (default W // 2)")
    ap.add_argument(
        "--reference", type=int, default=0, metavar="N", help="also K = T steps on the first N takes"
    )
    ap.add_argument("--limit", type=int, help="only the first N takes")
    ap.add_argument("--checkpoint", choices=("best", "latest"), default="best")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    ap.add_argument("--out", default="docs/results", help="folder for eval.md, PNGs and BVHs")
    ap.add_argument("--clip", type=Path, help="one mocap BVH end to end (needs --model)")
    ap.add_argument(
        "--moticon", nargs="*", type=Path, help="real OpenGo exports (none given: the shared walks)"
    )
    ap.add_argument("--model", help="run dir or exported model dir for --clip / --moticon")
    ap.add_argument("--root-fusion", choices=("on", "off", "both"), default="on",
                    help="exported models: root fused with the feet's odometry as edge-run does (on), the "
                         "displacement regressor alone (off), or each model both ways")  # fmt: skip
    ap.add_argument("--cold-start", choices=("on", "off", "both"), default="on",
                    help="exported models: a window without history of a periodic gait first runs with a periodic "
                         "past as edge-run does (on, edge.config.ModelConfig.cold_start_past_frames), alone (off), "
                         "or each model both ways")  # fmt: skip
    ap.add_argument("--mirror", choices=("on", "off", "both"), default="on",
                    help="exported models: each window also read as its mirror image and averaged, pose and root, "
                         "as edge-run does with >= 2 CPUs (on, edge.config.ModelConfig.mirror_pose / mirror_root), "
                         "one reading (off), or each model both ways")  # fmt: skip
    ap.add_argument("--short-stream", choices=("on", "off", "both"), default="on",
                    help="exported models: a take shorter than the window whose feet keep a gait is read inside it "
                         "as edge-run does (on, edge.config.ModelConfig.short_stream_periodic), padded with its "
                         "last frame (off), or each model both ways")  # fmt: skip
    ap.add_argument("--stream-end", choices=("on", "off", "both"), default="on",
                    help="exported models: a take's last frames, where its feet keep a gait, read with the gait's "
                         "continuation as their future as edge-run does (on, edge.config.ModelConfig."
                         "stream_end_periodic), at the window's edge (off), or each model both ways")  # fmt: skip
    ap.add_argument("--finish", action="store_true",
                    help="exported models: also run edge-run's output chain (smoothing, foot lock) on the poses")  # fmt: skip
    ap.add_argument("--odometry-variant", action="append", default=[], type=_odometry_variant, metavar="KEY=V,...",
                    help="exported models: one more row, root fused with these [odometry] overrides (e.g. "
                         "fusion_swing_weight=0); paired against the first row, over all takes and per category "
                         "(repeatable)")  # fmt: skip
    return ap


def _odometry_variant(text: str) -> tuple[str, Any]:
    """``fusion_swing_weight=0,fusion_tau_s=0.5`` -> (text, edge-run's OdometryConfig with those overrides), typed
    and checked as edge-run's --set checks them."""
    from edge.config import load_config
    from edge.errors import ConfigError

    try:
        return text, load_config(None, [f"odometry.{item.strip()}" for item in text.split(",")]).odometry
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from e


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``s2m-eval``); see the module docstring."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    torch.set_num_threads(args.threads)
    if problem := folder_problem(args.out):  # before the evaluation, not after it
        log.error("--out %s: %s", args.out, problem)
        return 2
    try:
        if args.clip is not None or args.moticon is not None:
            if not args.model:
                raise EvaluationError("--clip / --moticon need --model RUN_DIR|MODEL_DIR")
            recon = open_reconstructor(args.model, args.steps, args.history, args.seed, args.checkpoint, args.finish,
                                       args.root_fusion != "off", args.cold_start != "off",
                                       args.mirror != "off", args.short_stream != "off",
                                       args.stream_end != "off")  # fmt: skip
            if args.clip is not None:
                result: dict[str, Any] = reconstruct_clip(args.clip, recon, args.seed)
            else:
                files = args.moticon or sorted(Path(MOTICON_DIR).glob("*.txt"))
                if not files:  # an empty set would "pass" the cadence check
                    raise EvaluationError(f"no OpenGo exports (*.txt) under {MOTICON_DIR}: name them after --moticon")
                out = Path(args.out) / "moticon"
                out.mkdir(parents=True, exist_ok=True)
                walks = [gait_check(f, recon, out) for f in files]
                result = {"model": recon.label, "walks": walks, "pass": all(w["pass"] for w in walks)}
        elif args.runs:
            result = _run_split(args)
        else:
            raise EvaluationError("give RUN_DIR(s), or --clip BVH / --moticon with --model")
    except INPUT_ERRORS as e:
        log.error("%s", error_text(e))
        return 2
    print(json.dumps(json_ready(result), allow_nan=False))
    return 0


def json_ready(o: object) -> object:
    """o with NaN/inf floats as None and numpy scalars as Python ones (strict JSON, STYLE R15)."""
    if isinstance(o, dict):
        return {str(k): json_ready(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [json_ready(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    return None if isinstance(o, float) and not math.isfinite(o) else o


if __name__ == "__main__":
    raise SystemExit(main())
