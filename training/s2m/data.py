"""Windowed torch dataset, normalisation and yaw augmentation over the split npz format.

One npz per split (``train.npz``, ``val.npz``, ``test.npz``), 30 Hz, all takes concatenated:
    insole (F, 50) float32      per foot 25 channels (edge.window layout), left then right
    joints (F, 22, 3) float32   root-relative joint positions, m, runtime world frame (Z up, X forward, Y left)
    root_disp (F, 3) float32    root displacement from the previous frame, m, same frame (at a take start: the
                                mocap's step into it, or 0; always 0 up to synth_v10, s2m.dataset.align_take)
    take_start (K,) int64       first frame of each take; take_subject / take_category / take_name (K,) str
    foot_heading (F, 2) float32 each foot's AHRS heading, rad (optional: datasets before synth_v4h lack it;
                                data.canonical_heading needs it)
    foot_track (F, 2, 7) float32 each foot's odometry (edge.window SL_ODOMETRY; optional: datasets before
                                synth_v8 lack it; the runtime's root fusion reads it, training does not)
Windows never straddle two takes. Normalisation statistics are computed on the train split and stored in
every checkpoint (:meth:`NormStats.state_dict`).
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from edge.errors import ConfigError, FormatError
from edge.model import destandardize, standardize
from edge.model_frame import MODEL_ACC_XY as ACC_XY
from edge.model_frame import window_heading_rad
from edge.skeleton import NUM_JOINTS
from edge.window import MODEL_CHANNELS_PER_FOOT, ODOMETRY_CHANNELS

INSOLE_CHANNELS = 2 * MODEL_CHANNELS_PER_FOOT
# Where s2m-dataset writes and every training/eval command reads by default. Versioned: a dataset built by
# other synthesis code gets a new name, so runs trained on an older one keep pointing at it (their config
# stores data.dir). synth_v1: before the support-contact force model; synth_v2 (commit 611af95): before
# walks with sliding feet were left out and 27_01 counted as flat ground; synth_v3 (commit 612588e): before a
# foot that carries the body alone put its CoP at the ZMP (ContactParams.zmp_cop); synth_v4 (commit be9471c):
# before each frame's foot headings were stored (foot_heading; the other arrays equal synth_v4's to 1e-7 m);
# synth_v4h (commit dd96ef7): before every CMU take got the same trunk (s2m.mocap.restore_thorax for cgspeed /
# Li et al., the Daz neck on the chest bone); synth_v5 (commit 29d0dc5): before each foot's AHRS started from
# its true orientation (FootOrientationFilter.start_at) instead of a mid-stride first sample; synth_v6 (commit
# 8fdb541): before the sole frame held its roll where its references degenerate (steep or straight feet) and
# takes whose feet turn beyond the gyro's range were left out (s2m.synth.overrange_reason); synth_v7 (commit
# 442684f): before each foot's odometry was stored (foot_track; every other array equals synth_v7's exactly);
# synth_v8 (commit e68a402): before running contacts got a late zero-velocity update (foot_track's 7th channel,
# "fixed"; every other array equals synth_v8's exactly); synth_v9 (commit d177e1e): before the joints stayed in
# the AHRS's world frame (s2m.dataset.align_take: no turn by the all-frames heading offset); synth_v10 (commit
# 746cacf): before the COM's low-pass went 14 -> 8 Hz (session 27; synth_v12 is that code, built to measure) and
# the IMU chain's derivative window 7 -> 3 (session 33, s2m.imu_paired); synth_v13: this code.
DEFAULT_DATASET_DIR = "datasets/synth_v13"
_STD_FLOOR = 1e-6  # channels with (near) zero spread, e.g. the root joint, get std 1


@dataclass(frozen=True)
class DataConfig:
    """Where the splits live and how they are cut into windows."""

    source: Literal["npz", "synthetic"] = "npz"  # synthetic: generated in memory (smoke runs, no dataset)
    dir: str = DEFAULT_DATASET_DIR  # holds train.npz, val.npz (test.npz is for evaluation)
    window: int = 100  # W frames at fps
    fps: float = 30.0
    stride: int = 1  # train window hop, frames
    val_stride: int = 50  # validation window hop, frames
    yaw_augment: bool = True  # random rotation about world Z per training window
    # Beyond the paper: every window turned to its feet's mean heading (edge.model_frame), in training, in
    # validation and on the Pi; replaces yaw_augment. Needs a split with foot_heading.
    canonical_heading: bool = False
    # ... that heading over each foot's loaded frames only (edge.model_frame: a running foot in swing points
    # backward); all frames if no foot is loaded in the window.
    heading_from_contact: bool = False
    # ... plus a random turn of up to this many degrees per training window (uniform, either way; training only;
    # drawn from the step's generator, so the step's later draws move too):
    # a model that cannot take the feet's heading for the direction of travel must read it from the feet's
    # accelerations. A displacement regressor with 10 deg (5000 steps, against the same run without): held-out
    # runs' drift 3.7 -> 3.1 %, walks 1.3 -> 1.5 %, validation walks a draw (docs/results/ablation.md, session 32).
    heading_jitter_deg: float = 0.0
    # Takes shorter than the window (89 of the 112 train-subject run takes: 60 % of the running) are trained on
    # too: one window each, padded past the take's end with its last frame as s2m-eval pads a short held-out
    # take, the padded frames out of the loss, repeated window / stride times so that their frames weigh as
    # much as a long take's. Training windows only (validation keeps whole windows).
    short_takes: bool = True
    # Beyond the paper: {category prefix: n}: the training windows of takes whose category starts with the
    # prefix are drawn n times as often (repeated in the epoch; the longest matching prefix counts). The shared
    # mocap holds 26 min of salsa and 3 min of running: uniform windows give the runs ~5 % of the steps.
    oversample: dict[str, int] = field(default_factory=dict)
    synthetic_takes: int = 8  # source = synthetic only: takes per split
    synthetic_frames: int = 600  # source = synthetic only: frames per take

    def __post_init__(self) -> None:
        for name in ("window", "stride", "val_stride", "synthetic_takes", "synthetic_frames"):
            if getattr(self, name) < 1:
                raise ConfigError(f"data.{name} = {getattr(self, name)}: expected >= 1")
        for prefix, n in self.oversample.items():
            if not prefix or n < 1:
                raise ConfigError(f"data.oversample.{prefix!r} = {n}: expected a category prefix and n >= 1")
        if self.fps <= 0.0:
            raise ConfigError(f"data.fps = {self.fps}: expected > 0")
        if not 0.0 <= self.heading_jitter_deg <= 180.0:
            raise ConfigError(f"data.heading_jitter_deg = {self.heading_jitter_deg}: expected 0..180")
        if self.heading_jitter_deg > 0.0 and not self.canonical_heading:
            raise ConfigError(f"data.heading_jitter_deg = {self.heading_jitter_deg} turns the heading frame: it needs "
                              "data.canonical_heading = true (without it data.yaw_augment turns every window)")


@dataclass(frozen=True)
class Split:
    """One split's arrays (shapes/units in the module doc); validated on construction."""

    insole: np.ndarray
    joints: np.ndarray
    root_disp: np.ndarray
    take_start: np.ndarray
    take_subject: np.ndarray
    take_category: np.ndarray
    take_name: np.ndarray
    foot_heading: np.ndarray | None = None
    foot_track: np.ndarray | None = None
    origin: str = "<memory>"

    def __post_init__(self) -> None:
        n = self.insole.shape[0]
        expect = {"insole": (n, INSOLE_CHANNELS), "joints": (n, NUM_JOINTS, 3), "root_disp": (n, 3)}
        for name, shape in expect.items():
            a = getattr(self, name)
            if a.shape != shape or a.dtype != np.float32:
                raise FormatError(f"{self.origin}: {name} is {a.dtype} {a.shape}: expected float32 {shape}")
            if not np.isfinite(a).all():
                raise FormatError(f"{self.origin}: {name} has non-finite values")
        fh = self.foot_heading
        if fh is not None and (fh.shape != (n, 2) or fh.dtype != np.float32 or not np.isfinite(fh).all()):
            raise FormatError(f"{self.origin}: foot_heading is {fh.dtype} {fh.shape}: expected finite float32 ({n}, 2)")
        tr = self.foot_track
        if tr is not None and (tr.shape != (n, 2, ODOMETRY_CHANNELS) or tr.dtype != np.float32 or not np.isfinite(tr).all()):
            raise FormatError(f"{self.origin}: foot_track is {tr.dtype} {tr.shape}: expected finite float32 "
                              f"({n}, 2, {ODOMETRY_CHANNELS}) (rebuild with s2m-dataset)")  # fmt: skip
        ts, k = self.take_start, self.take_start.shape[0]
        if ts.ndim != 1 or k == 0 or not np.issubdtype(ts.dtype, np.integer):
            raise FormatError(f"{self.origin}: take_start is {ts.dtype} {ts.shape}: expected int64 (K,), K >= 1")
        if ts[0] != 0 or np.any(np.diff(ts) <= 0) or ts[-1] >= n:
            raise FormatError(f"{self.origin}: take_start must rise strictly from 0 and stay < {n} frames")
        for name in ("take_subject", "take_category", "take_name"):
            if getattr(self, name).shape != (k,):
                raise FormatError(f"{self.origin}: {name} has shape {getattr(self, name).shape}: expected ({k},)")

    @property
    def n_frames(self) -> int:
        return int(self.insole.shape[0])


def load_split(path: str | Path) -> Split:
    """Read one split npz. Raises FormatError on a missing file, missing array or bad shape/dtype."""
    p = Path(path)
    optional = {"foot_heading", "foot_track"}
    names = [f.name for f in fields(Split) if f.name != "origin"]
    expected = "expected a split .npz written by s2m-dataset / s2m-underpressure"
    try:
        z = np.load(p, allow_pickle=False)
    except OSError as e:
        raise FormatError(f"cannot read split {p}: {e.strerror or e}") from e
    except (ValueError, EOFError, zipfile.BadZipFile) as e:  # numpy reads a non-zip file as a pickle
        raise FormatError(f"{p}: not an npz archive (truncated, or another kind of file); {expected}") from e
    if not isinstance(z, np.lib.npyio.NpzFile):  # a single .npy array
        raise FormatError(f"{p}: one array, not an npz archive; {expected}")
    try:
        with z:
            missing = [k for k in names if k not in z.files and k not in optional]
            if missing:
                raise FormatError(f"{p}: missing arrays {missing} (has {sorted(z.files)}); {expected}")
            arrays = {k: z[k] for k in names if k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:  # a member cut short, an object array
        if isinstance(e, FormatError):
            raise
        raise FormatError(f"{p}: an array does not read ({e}); {expected}") from e
    arrays["take_start"] = arrays["take_start"].astype(np.int64)
    return Split(**arrays, origin=str(p))


def save_split(path: str | Path, split: Split) -> None:
    """Write a split in the npz format (used for synthetic data and tests)."""
    arrays = {f.name: getattr(split, f.name) for f in fields(Split) if f.name != "origin"}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})


def window_starts(take_start: np.ndarray, n_frames: int, window: int, stride: int) -> np.ndarray:
    """(N,) int64 first frames of every window of `window` frames inside one take, hop `stride`."""
    ends = np.append(take_start[1:], n_frames)
    starts = [np.arange(s, e - window + 1, stride) for s, e in zip(take_start, ends)]
    return np.concatenate(starts).astype(np.int64) if starts else np.zeros(0, np.int64)


def short_take_windows(take_start: np.ndarray, n_frames: int, window: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) (N,) int64 of the padded windows of the takes shorter than `window`: each take's start
    and end, repeated ceil(window / stride) times (a long take's frame sits in that many windows)."""
    ends = np.append(take_start[1:], n_frames)
    short = ends - take_start < window
    repeat = -(-window // stride)
    return np.repeat(take_start[short], repeat).astype(np.int64), np.repeat(ends[short], repeat).astype(np.int64)


def take_repeats(take_category: np.ndarray, oversample: dict[str, int]) -> np.ndarray:
    """(K,) int: how often each take's windows are drawn, by the longest prefix of its category (1: none)."""
    times = np.ones(len(take_category), np.int64)
    for k, category in enumerate(take_category.astype(str)):
        matches = [prefix for prefix in oversample if category.startswith(prefix)]
        if matches:
            times[k] = oversample[max(matches, key=len)]
    return times


class WindowDataset(torch.utils.data.Dataset):
    """Windows of one split. Item i -> dict insole (W, 50), joints (W, 22, 3), root_disp (W, 3) float32
    [, foot_heading (W, 2) rad when the split has it], valid (W,) bool: the frame is the take's (False on the
    padding of a short take's window, ``short_takes``: its last frame repeated, root_disp 0)."""

    def __init__(self, split: Split, window: int, stride: int, short_takes: bool = False,
                 oversample: dict[str, int] | None = None) -> None:  # fmt: skip
        self.window = window
        starts = window_starts(split.take_start, split.n_frames, window, stride)
        take_ends = np.append(split.take_start[1:], split.n_frames)
        ends = take_ends[np.searchsorted(split.take_start, starts, side="right") - 1]
        if short_takes:
            short_starts, short_ends = short_take_windows(split.take_start, split.n_frames, window, stride)
            starts, ends = np.concatenate([starts, short_starts]), np.concatenate([ends, short_ends])
        if oversample:
            times = take_repeats(split.take_category, oversample)
            take = np.searchsorted(split.take_start, starts, side="right") - 1
            keep = np.repeat(np.arange(len(starts)), times[take])
            starts, ends = starts[keep], ends[keep]
        self.starts, self.ends = torch.from_numpy(starts.astype(np.int64)), torch.from_numpy(ends.astype(np.int64))
        self.arrays = {
            "insole": torch.from_numpy(split.insole),
            "joints": torch.from_numpy(split.joints),
            "root_disp": torch.from_numpy(split.root_disp),
        }
        if split.foot_heading is not None:
            self.arrays["foot_heading"] = torch.from_numpy(split.foot_heading)

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return {k: v[0] for k, v in self.batch(torch.tensor([i])).items()}

    def batch(self, idx: Tensor) -> dict[str, Tensor]:
        """Vectorised gather: idx (B,) window indices -> dict of (B, W, ...) tensors."""
        frames = self.starts[idx][:, None] + torch.arange(self.window)  # (B, W)
        end = self.ends[idx][:, None]
        valid = frames < end
        out = {k: v[torch.minimum(frames, end - 1)] for k, v in self.arrays.items()}
        out["root_disp"] = out["root_disp"] * valid[..., None]  # the padding stands still
        out["valid"] = valid
        return out


def epoch_batches(n: int, batch_size: int, epoch: int, seed: int, rank: int = 0, world: int = 1) -> list[Tensor]:
    """This rank's share of every full batch of one shuffled epoch (global batch split across ranks)."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed * 100_003 + epoch))
    per_rank = batch_size // world
    return [perm[b * batch_size + rank * per_rank :][:per_rank] for b in range(n // batch_size)]


def eval_batches(n: int, batch_size: int, max_batches: int) -> list[Tensor]:
    """Consecutive index batches 0..n-1 (last one short), at most max_batches of them."""
    return [torch.arange(i, min(i + batch_size, n)) for i in range(0, n, batch_size)][:max_batches]


@dataclass
class NormStats:
    """Per-channel standardisation; joints and root_disp are flattened to (66,), (3,)."""

    insole_mean: Tensor  # (50,)
    insole_std: Tensor
    joints_mean: Tensor  # (66,)
    joints_std: Tensor
    disp_std: Tensor  # (3,); displacements are scaled only (mean 0) so that cumsums stay physical

    def state_dict(self) -> dict[str, Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_state_dict(cls, d: dict[str, Tensor]) -> NormStats:
        return cls(**{f.name: d[f.name].float() for f in fields(cls)})

    def to(self, device: torch.device | str) -> NormStats:
        return NormStats(**{k: v.to(device) for k, v in self.state_dict().items()})

    # The arithmetic is edge.model's (STYLE R11: the runtime's one implementation, applied to tensors here).
    def norm_insole(self, x: Tensor) -> Tensor:
        return standardize(x, self.insole_mean, self.insole_std)

    def norm_joints(self, j: Tensor) -> Tensor:
        """(..., 22, 3) m -> (..., 66) normalised."""
        return standardize(j.flatten(-2), self.joints_mean, self.joints_std)

    def denorm_joints(self, x: Tensor) -> Tensor:
        """(..., 66) normalised -> (..., 22, 3) m."""
        return destandardize(x, self.joints_mean, self.joints_std).unflatten(-1, (NUM_JOINTS, 3))

    def norm_disp(self, d: Tensor) -> Tensor:
        return standardize(d, 0.0, self.disp_std)

    def denorm_disp(self, x: Tensor) -> Tensor:
        return destandardize(x, 0.0, self.disp_std)


def _yaw_symmetric(mean: np.ndarray, sq: np.ndarray, xy: list[tuple[int, int]]) -> None:
    """In place: the statistics a random-yaw-augmented set would have (x/y mean 0, shared x/y spread)."""
    for a, b in xy:
        mean[a] = mean[b] = 0.0
        sq[a] = sq[b] = 0.5 * (sq[a] + sq[b])


def compute_stats(split: Split, yaw_symmetric: bool) -> NormStats:
    """Mean/std per channel over all frames of `split` (the train split). Degenerate stds are set to 1."""
    cols: dict[str, tuple[np.ndarray, list[tuple[int, int]]]] = {
        "insole": (split.insole.astype(np.float64), list(ACC_XY)),
        "joints": (split.joints.reshape(-1, 3 * NUM_JOINTS).astype(np.float64), [(3 * j, 3 * j + 1) for j in range(NUM_JOINTS)]),
        "disp": (split.root_disp.astype(np.float64), [(0, 1)]),
    }  # fmt: skip
    out: dict[str, Tensor] = {}
    for name, (x, xy) in cols.items():
        mean, sq = x.mean(0), (x**2).mean(0)
        if yaw_symmetric:
            _yaw_symmetric(mean, sq, xy)
        if name == "disp":
            mean = np.zeros_like(mean)
        std = np.sqrt(np.maximum(sq - mean**2, 0.0))
        std[std < _STD_FLOOR] = 1.0
        out[f"{name}_mean"], out[f"{name}_std"] = torch.tensor(mean).float(), torch.tensor(std).float()
    del out["disp_mean"]
    return NormStats(**out)


def yaw_rotate(batch: dict[str, Tensor], angle: Tensor) -> dict[str, Tensor]:
    """Rotate a raw batch about world Z by angle (B,) rad: joints, root_disp and the world-acc channels."""
    c, s = angle.cos()[:, None], angle.sin()[:, None]  # (B, 1)

    def rot(x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        shape = (-1,) + (1,) * (x.dim() - 1)
        return c.view(shape) * x - s.view(shape) * y, s.view(shape) * x + c.view(shape) * y

    out = {k: v.clone() for k, v in batch.items()}
    j, d, ins = out["joints"], out["root_disp"], out["insole"]
    j[..., 0], j[..., 1] = rot(batch["joints"][..., 0], batch["joints"][..., 1])
    d[..., 0], d[..., 1] = rot(batch["root_disp"][..., 0], batch["root_disp"][..., 1])
    for a, b in ACC_XY:
        ins[..., a], ins[..., b] = rot(batch["insole"][..., a], batch["insole"][..., b])
    if "foot_heading" in out:
        out["foot_heading"] = batch["foot_heading"] + angle[:, None, None]
    return out


def to_model_frame(batch: dict[str, Tensor], cfg: DataConfig, g: torch.Generator | None) -> dict[str, Tensor]:
    """A raw batch in the frame the model sees: turned to its heading (``cfg.canonical_heading``, see
    edge.model_frame), else by a random yaw when ``g`` is given and ``cfg.yaw_augment`` (training), else as is."""
    if cfg.canonical_heading:
        if "foot_heading" not in batch:
            raise ConfigError(f"data.canonical_heading needs foot_heading in the split ({cfg.dir}): rebuild it "
                              "with s2m-dataset")  # fmt: skip
        channels = batch["insole"].cpu().numpy() if cfg.heading_from_contact else None  # raw: force in N
        heading = window_heading_rad(batch["foot_heading"].cpu().numpy(), channels)  # (B,)
        turn = torch.from_numpy(-heading).float().to(batch["insole"].device)
        if g is not None and cfg.heading_jitter_deg > 0.0:
            u = torch.rand(turn.shape[0], generator=g, device=g.device).to(turn.device) * 2.0 - 1.0
            turn = turn + u * math.radians(cfg.heading_jitter_deg)
        return yaw_rotate(batch, turn)
    if g is not None and cfg.yaw_augment:
        B = batch["insole"].shape[0]
        return yaw_rotate(batch, torch.rand(B, generator=g, device=g.device) * (2 * math.pi))
    return batch


def prepare(raw: dict[str, Tensor], stats: NormStats, combined: bool) -> tuple[Tensor, Tensor, Tensor]:
    """Raw batch -> (insole (B, W, 50), pose state (B, W, 66 | 69 with combined disp), disp (B, W, 3)), normalised."""
    disp = stats.norm_disp(raw["root_disp"])
    pose = stats.norm_joints(raw["joints"])
    return stats.norm_insole(raw["insole"]), torch.cat([pose, disp], -1) if combined else pose, disp


def history_mask(B: int, W: int, prob: float, max_len: int, g: torch.Generator) -> Tensor:
    """(B, W) bool on g's device: the first H frames known, H ~ U{1..max_len} with probability prob, else 0."""
    on = torch.rand(B, generator=g, device=g.device) < prob
    h = torch.randint(1, max_len + 1, (B,), generator=g, device=g.device) * on
    return torch.arange(W, device=g.device)[None, :] < h[:, None]


def synthetic_split(n_takes: int, frames: int, seed: int) -> Split:
    """A learnable stand-in split: gait-phase-driven legs/arms, phase-locked pressure, IMU and root motion.

    Not physically exact; it exists so that smoke runs and tests need no dataset. Deterministic in `seed`.
    """
    body = np.random.default_rng(0)  # one body for every split; `seed` varies the takes
    base = body.normal(0.0, 0.3, (NUM_JOINTS, 3))
    base[0] = 0.0
    swing = body.normal(0.0, 0.15, (NUM_JOINTS, 3)) * (np.arange(NUM_JOINTS) > 0)[:, None]
    rng = np.random.default_rng(seed)
    takes = []
    for _ in range(n_takes):
        t = np.arange(frames) / 30.0
        freq, speed, heading = rng.uniform(0.7, 1.6), rng.uniform(0.0, 1.5), rng.uniform(-math.pi, math.pi)
        ph = 2 * math.pi * freq * t + rng.uniform(0, 2 * math.pi)
        joints = base + np.sin(ph)[:, None, None] * swing * (0.3 + speed)  # (F, 22, 3)
        c, s = math.cos(heading), math.sin(heading)
        joints[..., 0], joints[..., 1] = c * joints[..., 0] - s * joints[..., 1], s * joints[..., 0] + c * joints[..., 1]
        disp = np.stack([np.full(frames, c), np.full(frames, s), 0.01 * np.cos(2 * ph)], 1) * speed / 30.0
        disp[0] = 0.0
        ins = np.zeros((frames, INSOLE_CHANNELS))
        for f, off in ((0, 0.0), (1, math.pi)):
            o, load = f * MODEL_CHANNELS_PER_FOOT, np.maximum(np.sin(ph + off), 0.0)
            ins[:, o : o + 8] = load[:, None] * rng.uniform(2, 8, 8)  # heel
            ins[:, o + 8 : o + 16] = np.maximum(np.sin(ph + off - 0.8), 0.0)[:, None] * rng.uniform(2, 8, 8)
            acc = -np.sin(ph + off) * speed * 0.5
            ins[:, o + 16], ins[:, o + 17], ins[:, o + 18] = c * acc, s * acc, 0.2 * np.cos(ph + off)
            ins[:, o + 19 : o + 22] = np.cos(ph + off)[:, None] * np.array([10.0, 120.0, 5.0]) * (0.2 + speed)
            ins[:, o + 22], ins[:, o + 23], ins[:, o + 24] = 300 * load, 0.3 * np.cos(ph + off), 0.05 * load
        ins += rng.normal(0.0, 0.01, ins.shape)
        toe_out = np.array([0.12, -0.12]) + 0.05 * np.sin(ph)[:, None]  # left foot turned left, right right
        takes.append((ins, joints, disp, heading + toe_out))
    cat = [np.concatenate([tk[i] for tk in takes]).astype(np.float32) for i in range(4)]
    names = np.array([f"take{i:03d}" for i in range(n_takes)])
    return Split(
        cat[0], cat[1], cat[2], np.arange(n_takes, dtype=np.int64) * frames,
        np.array([f"S{i % 3}" for i in range(n_takes)]), np.array(["synthetic"] * n_takes), names,
        foot_heading=cat[3], origin=f"synthetic(seed={seed})",
    )  # fmt: skip
