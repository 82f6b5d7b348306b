"""The model artifacts on the Pi: manifest verification and the onnxruntime adapter (STYLE R8/R10).

A model directory ``models/<name>/`` holds ``manifest.json`` and the ONNX files it lists, each with its
sha256 (written by ``s2m-export``, training/s2m/export.py). Loading verifies the format version, the skeleton
and joint order, the rates and window against the runtime config, every file's checksum and every graph's
input/output names and shapes; any mismatch raises :class:`ModelArtifactError` naming the file and the field.

Graphs (batch 1, W = window_frames, D = 66, d = model width, L = layers):
    encoder   insole (1, W, 50) normalised -> k0, v0, ..., k{L-1}, v{L-1} (1, 8, W, d/8) [, cond_tokens
              (1, 3W, d) when the model adds the insoles to its body-part tokens], once per window
    denoiser  x_t (1, W, D), t (1,) timestep as float, known_mask (1, W) 0/1, the encoder's outputs by name
              -> x0 (1, W, D), K times
    disp      disp_input (1, W, 12) normalised IMU channels (manifest disp_input_channels) -> disp (1, W, 3) normalised root displacement per frame
``*_int8`` roles are the same graphs with dynamically quantized MatMuls.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from edge.config import ModelConfig, WindowConfig
from edge.errors import ModelArtifactError
from edge.skeleton import JOINT_NAMES, NUM_JOINTS

log = logging.getLogger(__name__)

MANIFEST_FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"


def default_model_dir() -> Path:
    """The model shipped in the repository (the runtime's default)."""
    return Path(__file__).resolve().parent.parent / "models" / "default"


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class ModelManifest:
    """The parsed ``manifest.json`` (see training/s2m/export.py for the writer)."""

    path: Path
    raw: dict[str, Any]

    @property
    def rate_hz(self) -> float:
        return float(self.raw["rate_hz"])

    @property
    def window_frames(self) -> int:
        return int(self.raw["window_frames"])

    @property
    def files(self) -> dict[str, dict[str, Any]]:
        return dict(self.raw["files"])

    @property
    def normalization(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=np.float32) for k, v in self.raw["normalization"].items()}

    def file_path(self, role: str) -> Path:
        if role not in self.raw["files"]:
            raise ModelArtifactError(
                f"{self.path}: manifest lists no {role!r} file (has {sorted(self.files)})"
            )
        return self.path.parent / self.raw["files"][role]["path"]


def _require(raw: dict[str, Any], key: str, path: Path) -> Any:
    if key not in raw:
        raise ModelArtifactError(f"{path}: manifest lacks {key!r}")
    return raw[key]


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _expect(ok: bool, path: Path, field: str, value: Any, expected: str) -> None:
    """ModelArtifactError naming the manifest, the field, its value and what was expected, unless ok."""
    if not ok:
        shown = repr(value)
        shown = shown if len(shown) <= 80 else shown[:77] + "..."
        raise ModelArtifactError(f"{path}: {field} is {shown}, expected {expected}")


def load_manifest(model_dir: Path, rate_hz: float | None = None, verify_files: bool = True) -> ModelManifest:
    """Read and verify ``model_dir/manifest.json``.

    Raises:
        ModelArtifactError: missing/corrupt manifest, wrong format version or joint order, rate mismatch,
            a listed file missing or with a different sha256.
    """
    path = Path(model_dir) / MANIFEST_NAME
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise ModelArtifactError(f"cannot read model manifest {path}: {e.strerror or e}") from e
    except json.JSONDecodeError as e:
        raise ModelArtifactError(f"{path}: not valid JSON (line {e.lineno}: {e.msg})") from e
    if not isinstance(raw, dict):
        raise ModelArtifactError(f"{path}: expected a JSON object, got {type(raw).__name__}")
    version = _require(raw, "format_version", path)
    if not _is_int(version) or version != MANIFEST_FORMAT_VERSION:
        raise ModelArtifactError(
            f"{path}: format_version {version!r}, this runtime reads {MANIFEST_FORMAT_VERSION}"
        )
    joints = _require(raw, "joint_names", path)
    if not isinstance(joints, list) or tuple(joints) != JOINT_NAMES:
        raise ModelArtifactError(f"{path}: joint_names differ from the runtime skeleton (edge/skeleton.py)")
    for key in ("rate_hz", "window_frames", "files", "normalization"):
        _require(raw, key, path)
    rate = raw["rate_hz"]
    _expect(_is_number(rate) and rate > 0, path, "rate_hz", rate, "a number > 0")
    w = raw["window_frames"]
    _expect(_is_int(w) and w > 0, path, "window_frames", w, "an integer > 0")
    _expect(isinstance(raw["files"], dict), path, "files", raw["files"], "an object {role: {path, sha256}}")
    for role, info in raw["files"].items():
        ok = isinstance(info, dict) and all(isinstance(info.get(k), str) for k in ("path", "sha256"))
        _expect(ok, path, f"files.{role}", info, "an object with string path and sha256")
    norm = raw["normalization"]
    _expect(isinstance(norm, dict), path, "normalization", norm, "an object of per-channel lists")
    if rate_hz is not None and abs(float(raw["rate_hz"]) - rate_hz) > 1e-6:
        raise ModelArtifactError(f"{path}: model rate_hz {raw['rate_hz']} but window.rate_hz is {rate_hz}")
    manifest = ModelManifest(path, raw)
    if verify_files:
        for role, info in manifest.files.items():
            f = path.parent / info["path"]
            if not f.is_file():
                raise ModelArtifactError(f"{path}: {role} file {f} is missing")
            digest = sha256_of(f)
            if digest != info["sha256"]:
                raise ModelArtifactError(f"{f}: sha256 {digest[:12]}... != manifest {info['sha256'][:12]}... "
                                         "(corrupt or replaced file)")  # fmt: skip
    return manifest


class OnnxGraph:
    """One ONNX graph: named float32 inputs in, named outputs out."""

    def __init__(self, path: Path, threads: int = 1) -> None:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        try:
            self.session = ort.InferenceSession(
                str(path), sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as e:  # onnxruntime raises its own untyped errors: wrap them here, once
            raise ModelArtifactError(f"{path}: onnxruntime cannot load it: {e}") from e
        self.path = path
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.shapes: dict[str, list[int | str]] = {
            a.name: list(a.shape) for a in [*self.session.get_inputs(), *self.session.get_outputs()]
        }

    def run(self, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        missing = set(self.input_names) - set(inputs)
        if missing:
            raise ModelArtifactError(f"{self.path}: missing inputs {sorted(missing)}")
        feeds = {k: np.ascontiguousarray(inputs[k], dtype=np.float32) for k in self.input_names}
        try:
            outs = self.session.run(self.output_names, feeds)
        except Exception as e:  # wrong shapes, kernels failing on a corrupt graph
            raise ModelArtifactError(f"{self.path}: onnxruntime run failed: {e}") from e
        return dict(zip(self.output_names, outs, strict=True))


# --- normalisation (STYLE R11: the one implementation; training's NormStats calls these) -----------------


def standardize(x: Any, mean: Any, std: Any) -> Any:
    """(x - mean) / std per channel (last axis); numpy arrays here, torch tensors in training."""
    return (x - mean) / std


def destandardize(x: Any, mean: Any, std: Any) -> Any:
    """Inverse of :func:`standardize`: x * std + mean."""
    return x * std + mean


NORM_KEYS = ("insole_mean", "insole_std", "joints_mean", "joints_std", "disp_mean", "disp_std")
NORM_SIZES = {"insole": 50, "joints": 3 * NUM_JOINTS, "disp": 3}


@dataclass(frozen=True)
class Normalization:
    """The training split's per-channel statistics, float32: insole (50,), joints (66,) m, disp (3,) m/frame."""

    insole_mean: np.ndarray
    insole_std: np.ndarray
    joints_mean: np.ndarray
    joints_std: np.ndarray
    disp_mean: np.ndarray
    disp_std: np.ndarray

    @classmethod
    def from_manifest(cls, manifest: ModelManifest) -> Normalization:
        """Raises ModelArtifactError when a statistic is missing, mis-sized, non-finite or a std is <= 0."""
        raw = manifest.raw["normalization"]
        stats: dict[str, np.ndarray] = {}
        for key in NORM_KEYS:
            n = NORM_SIZES[key.split("_")[0]]
            try:
                a = np.asarray(raw[key], dtype=np.float32) if key in raw else None
            except (TypeError, ValueError):  # strings, ragged lists
                a = None
            if (
                a is None
                or a.shape != (n,)
                or not np.isfinite(a).all()
                or (key.endswith("std") and (a <= 0).any())
            ):
                raise ModelArtifactError(f"{manifest.path}: normalization.{key} must be {n} finite values"
                                         f"{' > 0' if key.endswith('std') else ''}")  # fmt: skip
            stats[key] = a
        return cls(**{k: stats[k] for k in NORM_KEYS})

    def norm_insole(self, x: np.ndarray) -> np.ndarray:
        """(..., 50) raw model channels (edge.window layout) -> normalised."""
        return np.asarray(standardize(x, self.insole_mean, self.insole_std), dtype=np.float32)

    def norm_joints(self, joints_m: np.ndarray) -> np.ndarray:
        """(..., 22, 3) root-relative joint positions, m -> (..., 66) normalised."""
        flat = joints_m.reshape(*joints_m.shape[:-2], 3 * NUM_JOINTS)
        return np.asarray(standardize(flat, self.joints_mean, self.joints_std), dtype=np.float32)

    def denorm_joints(self, x: np.ndarray) -> np.ndarray:
        """(..., 66) normalised -> (..., 22, 3) root-relative joint positions, m."""
        j = np.asarray(destandardize(x, self.joints_mean, self.joints_std), dtype=np.float32)
        return j.reshape(*j.shape[:-1], NUM_JOINTS, 3)

    def denorm_disp(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) normalised -> root displacement per frame, m, world frame."""
        return np.asarray(destandardize(x, self.disp_mean, self.disp_std), dtype=np.float32)


# --- the pose model: three graphs and the DDIM sampler ------------------------------------------------------

GRAPH_ROLES = ("encoder", "denoiser", "disp")


def ddim_timesteps(total: int, steps: int) -> list[int]:
    """Descending timesteps of a K-step DDIM pass over a T-step schedule: K=1 -> [T-1], K=T -> T-1..0.

    The one implementation: training's sampler (s2m.model.ddim_sample) imports it from here.
    """
    if not 1 <= steps <= total:
        raise ValueError(f"DDIM steps = {steps}: expected 1 <= steps <= {total}")
    if steps == 1:
        return [total - 1]
    return [round((total - 1) * (1.0 - i / (steps - 1))) for i in range(steps)]


def _check_fields(m: ModelManifest) -> None:
    """The types and ranges of the fields PoseModel reads (load_manifest checked the others)."""
    raw, path = m.raw, m.path
    for key in ("steps", "hop", "lookahead"):
        _expect(_is_int(raw[key]) and raw[key] >= (1 if key == "steps" else 0), path, key, raw[key],
                f"an integer >= {1 if key == 'steps' else 0}")  # fmt: skip
    d = 3 * NUM_JOINTS
    _expect(_is_int(raw["state_dim"]) and raw["state_dim"] == d, path, "state_dim", raw["state_dim"], f"{d}")
    diffusion = raw["diffusion"]
    _expect(isinstance(diffusion, dict), path, "diffusion", diffusion, "an object")
    ab = diffusion.get("alpha_bar")
    ok = isinstance(ab, list) and len(ab) > 0 and all(_is_number(a) and 0.0 <= a <= 1.0 for a in ab)
    _expect(ok and all(x >= y for x, y in itertools.pairwise(ab)), path, "diffusion.alpha_bar",
            ab, "a non-increasing list of numbers in [0, 1]")  # fmt: skip
    total = diffusion.get("schedule_steps", len(ab))
    if total != len(ab):
        raise ModelArtifactError(
            f"{path}: diffusion.alpha_bar has {len(ab)} values but diffusion.schedule_steps is {total}"
        )
    ch, n_in = raw["disp_input_channels"], NORM_SIZES["insole"]
    ok = isinstance(ch, list) and len(ch) > 0 and all(_is_int(c) and 0 <= c < n_in for c in ch)
    _expect(ok, path, "disp_input_channels", ch, f"a list of insole channel indices 0..{n_in - 1}")
    io = raw["io"]
    ok = isinstance(io, dict) and all(
        isinstance(io.get(r), dict) and all(isinstance(io[r].get(s), dict) for s in ("inputs", "outputs"))
        for r in GRAPH_ROLES
    )
    _expect(ok, path, "io", io, f"an object {{role: {{inputs, outputs}}}} for {list(GRAPH_ROLES)}")


def _io_problems(m: ModelManifest) -> list[str]:
    """The manifest's io shapes vs its window_frames, state_dim and disp_input_channels (the graphs are then
    checked against io by _check_io): a disagreement found at load, not by onnxruntime at the first window."""
    io, w, d = m.raw["io"], m.window_frames, int(m.raw["state_dim"])
    n_disp = len(m.raw["disp_input_channels"])
    want = {("encoder", "inputs", "insole"): [1, w, NORM_SIZES["insole"]],
            ("denoiser", "inputs", "x_t"): [1, w, d], ("denoiser", "inputs", "t"): [1],
            ("denoiser", "inputs", "known_mask"): [1, w],
            ("denoiser", "outputs", "x0"): [1, w, d], ("disp", "inputs", "disp_input"): [1, w, n_disp],
            ("disp", "outputs", "disp"): [1, w, 3]}  # fmt: skip
    problems = []
    for (role, side, name), shape in want.items():
        got = io[role][side].get(name)
        if got != shape:
            problems.append(f"io.{role}.{side}.{name} is {got}, expected {shape} (window_frames {w}, "
                            f"state_dim {d}, {n_disp} disp_input_channels)")  # fmt: skip
    cond_out = io["encoder"]["outputs"]
    cond_in = {k: v for k, v in io["denoiser"]["inputs"].items() if k not in ("x_t", "t", "known_mask")}
    if cond_in != cond_out:
        problems.append(f"io.encoder.outputs {cond_out} differ from io.denoiser's condition inputs {cond_in}")
    return problems


def _check_compatible(m: ModelManifest, cfg: ModelConfig, window: WindowConfig | None) -> None:
    """Manifest vs runtime config; ModelArtifactError naming the manifest and both values."""
    for key in ("steps", "hop", "lookahead", "state_dim", "diffusion", "io", "disp_input_channels"):
        _require(m.raw, key, m.path)
    _check_fields(m)
    w, total = m.window_frames, len(m.raw["diffusion"]["alpha_bar"])
    problems = _io_problems(m)
    if window is not None and window.window_frames != w:
        problems.append(f"window_frames {w} but window.window_frames is {window.window_frames}")
    if window is not None and abs(window.rate_hz - m.rate_hz) > 1e-6:
        problems.append(f"rate_hz {m.rate_hz} but window.rate_hz is {window.rate_hz}")
    if cfg.hop_frames + cfg.lookahead_frames >= w:
        problems.append(f"window_frames {w} leaves no history for model.hop_frames {cfg.hop_frames} + "
                        f"model.lookahead_frames {cfg.lookahead_frames} (expected a sum < {w})")  # fmt: skip
    if cfg.steps > total:
        problems.append(f"diffusion schedule has {total} steps but model.steps is {cfg.steps}")
    roles = [r + ("_int8" if cfg.precision == "int8" else "") for r in GRAPH_ROLES]
    if missing := [r for r in roles if r not in m.files]:
        problems.append(f"model.precision = {cfg.precision!r} needs files {missing} (has {sorted(m.files)})")
    if problems:
        raise ModelArtifactError(f"{m.path}: " + "; ".join(problems))
    if cfg.steps != int(m.raw["steps"]):
        log.warning("model.steps = %d but %s was validated at K = %s", cfg.steps, m.path, m.raw["steps"])


def _check_io(graph: OnnxGraph, role: str, m: ModelManifest) -> None:
    """The loaded graph's input/output names and shapes equal the manifest's io[role]."""
    spec = m.raw["io"].get(role.removesuffix("_int8"), {})
    want = {**spec.get("inputs", {}), **spec.get("outputs", {})}
    have = {k: [int(d) if isinstance(d, int) else d for d in v] for k, v in graph.shapes.items()}
    if want != have:
        raise ModelArtifactError(f"{graph.path}: inputs/outputs {have} differ from manifest io.{role} {want}")


class PoseModel:
    """Encoder + K-step DDIM denoiser + displacement regressor of one model directory (batch 1, numpy).

    Shapes: W = manifest window_frames, D = state_dim (66: 22 joints x xyz, normalised root-relative).
    The encoder runs once per window, the one-step denoiser K times, DDIM (eta = 0) arithmetic here.
    """

    def __init__(self, manifest: ModelManifest, cfg: ModelConfig, window: WindowConfig | None = None) -> None:
        _check_compatible(manifest, cfg, window)
        self.manifest, self.cfg = manifest, cfg
        suffix = "_int8" if cfg.precision == "int8" else ""
        graphs = {}
        for role in GRAPH_ROLES:
            graphs[role] = OnnxGraph(manifest.file_path(role + suffix), threads=cfg.threads)
            _check_io(graphs[role], role + suffix, manifest)
        self.encoder, self.denoiser, self.disp = (graphs[r] for r in GRAPH_ROLES)
        self.norm = Normalization.from_manifest(manifest)
        self.window_frames = manifest.window_frames
        self.state_dim = int(manifest.raw["state_dim"])
        self.alpha_bar = np.asarray(manifest.raw["diffusion"]["alpha_bar"], dtype=np.float64)  # (T,)
        self.timesteps = ddim_timesteps(len(self.alpha_bar), cfg.steps)
        self.disp_channels = [int(c) for c in manifest.raw["disp_input_channels"]]  # 12 IMU channels
        # Trained on windows turned to their feet's heading (edge.model_frame); older manifests lack the key.
        self.canonical_heading = bool(manifest.raw.get("canonical_heading", False))
        # ... that heading taken over the loaded frames only (edge.model_frame); older manifests lack the key.
        self.heading_from_contact = bool(manifest.raw.get("heading_from_contact", False))
        rng = np.random.default_rng(cfg.noise_seed)
        self.noise = rng.standard_normal((self.window_frames, self.state_dim)).astype(
            np.float32
        )  # x_T (W, D)

    @classmethod
    def from_config(cls, cfg: ModelConfig, window: WindowConfig) -> PoseModel:
        """Load and verify ``cfg.dir`` ("" = :func:`default_model_dir`) against both configs."""
        model_dir = Path(cfg.dir) if cfg.dir else default_model_dir()
        return cls(load_manifest(model_dir, rate_hz=window.rate_hz), cfg, window)

    def encode(self, insole_norm: np.ndarray) -> dict[str, np.ndarray]:
        """(W, 50) normalised insole window -> the denoiser's condition inputs by name (module docstring)."""
        return self.encoder.run(insole=insole_norm[None])

    def denoise(self, x_t: np.ndarray, t: int, cond: dict[str, np.ndarray], known: np.ndarray) -> np.ndarray:
        """One x0 prediction: x_t (W, D), timestep t, cond from :meth:`encode`, known (W,) bool -> (W, D)."""
        feeds = {
            "x_t": x_t[None],
            "t": np.array([t], np.float32),
            "known_mask": known[None].astype(np.float32),
        }
        return self.denoiser.run(**feeds, **cond)["x0"][0]

    def sample(self, insole_norm: np.ndarray, known: np.ndarray | None = None,
               known_x0: np.ndarray | None = None, noise: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """K-step DDIM with known-frame replacement (s2m.model.ddim_sample on one window).

        Args:
            insole_norm: (W, 50) normalised insole window.
            known: (W,) bool frames given clean (streaming history); known_x0 (W, D) their normalised values.
            noise: (W, D) x_T; default the fixed :attr:`noise` (deterministic).
        Returns:
            (W, D) normalised x0, equal to known_x0 on known frames.
        """
        W = self.window_frames
        mask = np.zeros(W, dtype=bool) if known is None or known_x0 is None else known.astype(bool)
        keep = mask[:, None]
        x = (self.noise if noise is None else noise).astype(np.float32)
        x0_known = known_x0 if known_x0 is not None else x
        cond = self.encode(insole_norm)
        ts, ab = self.timesteps, self.alpha_bar
        for i, t in enumerate(ts):
            x = np.where(keep, x0_known, x)
            x0 = self.denoise(x, t, cond, mask)
            if i + 1 == len(ts):
                x = x0
                break
            eps = (x - np.sqrt(ab[t]) * x0) / np.sqrt(1.0 - ab[t])
            x = (np.sqrt(ab[ts[i + 1]]) * x0 + np.sqrt(1.0 - ab[ts[i + 1]]) * eps).astype(np.float32)
        return np.where(keep, x0_known, x).astype(np.float32)

    def displacement(self, insole_norm: np.ndarray) -> np.ndarray:
        """(W, 50) normalised insole window -> (W, 3) normalised root displacement per frame."""
        return self.disp.run(disp_input=insole_norm[None][..., self.disp_channels])["disp"][0]
