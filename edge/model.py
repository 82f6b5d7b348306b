"""The model artifacts on the Pi: manifest verification and the onnxruntime adapter (STYLE R8/R10).

A model directory ``models/<name>/`` holds ``manifest.json`` and the ONNX files it lists, each with its
sha256. Loading verifies the format version, the skeleton and joint order, the rates and window against the
runtime config, and every file's checksum; any mismatch raises :class:`ModelArtifactError` naming the file
and the field.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from edge.errors import ModelArtifactError
from edge.skeleton import JOINT_NAMES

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
            raise ModelArtifactError(f"{self.path}: manifest lists no {role!r} file (has {sorted(self.files)})")
        return self.path.parent / self.raw["files"][role]["path"]


def _require(raw: dict[str, Any], key: str, path: Path) -> Any:
    if key not in raw:
        raise ModelArtifactError(f"{path}: manifest lacks {key!r}")
    return raw[key]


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
    version = _require(raw, "format_version", path)
    if version != MANIFEST_FORMAT_VERSION:
        raise ModelArtifactError(f"{path}: format_version {version}, this runtime reads {MANIFEST_FORMAT_VERSION}")
    joints = tuple(_require(raw, "joint_names", path))
    if joints != JOINT_NAMES:
        raise ModelArtifactError(f"{path}: joint_names differ from the runtime skeleton (edge/skeleton.py)")
    for key in ("rate_hz", "window_frames", "files", "normalization"):
        _require(raw, key, path)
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
            self.session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own untyped errors: wrap them here, once
            raise ModelArtifactError(f"{path}: onnxruntime cannot load it: {e}") from e
        self.path = path
        self.input_names = [i.name for i in self.session.get_inputs()]
        self.output_names = [o.name for o in self.session.get_outputs()]

    def run(self, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        missing = set(self.input_names) - set(inputs)
        if missing:
            raise ModelArtifactError(f"{self.path}: missing inputs {sorted(missing)}")
        feeds = {k: np.ascontiguousarray(inputs[k], dtype=np.float32) for k in self.input_names}
        outs = self.session.run(self.output_names, feeds)
        return dict(zip(self.output_names, outs, strict=True))
