"""edge.model: manifest verification (mismatch/corruption name the file), graph io checks, numpy normalisation.

The artifact is a tiny randomly initialised model exported with s2m-export (needs torch; skipped without it).
:func:`write_tiny_checkpoints` and the ``tiny_model_dir`` fixture are shared with test_pose_stream/test_export.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from edge.config import ModelConfig, WindowConfig
from edge.errors import ModelArtifactError
from edge.model import MANIFEST_NAME, Normalization, PoseModel, ddim_timesteps, load_manifest, sha256_of

TINY_WINDOW = 24
TINY_RUN = ModelConfig(steps=2, hop_frames=4, lookahead_frames=2, precision="float")


def write_tiny_checkpoints(ckpt_dir: Path, seed: int = 0, overrides: tuple[str, ...] = ()) -> None:
    """pose_best.pt + disp_best.pt in the train.py payload format: random weights, synthetic-data stats.

    overrides: extra ``section.key=value`` config settings (e.g. ``pose.cond_tokens=true``)."""
    torch = pytest.importorskip("torch")
    from s2m.data import compute_stats
    from s2m.model import DispConfig, PoseConfig, build_disp_model, build_pose_model
    from s2m.train import Config, load_config, load_data, save_checkpoint

    base = Config()
    cfg = load_config(None, [
        "data.source=synthetic", "data.synthetic_takes=4", "data.synthetic_frames=96", f"data.window={TINY_WINDOW}",
        "data.val_stride=12", "pose.d_model=16", "pose.d_ff=32", "disp.d_model=16", "disp.d_ff=32",
        "disp.n_layer=1", "pose.zero_terminal_snr=true", "pose.dropout=0.0", "disp.dropout=0.0", *overrides,
    ])  # fmt: skip
    assert base.pose.window != cfg.pose.window == TINY_WINDOW
    stats = compute_stats(load_data(cfg.data)[0], yaw_symmetric=True)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    for stage, model_cfg in (("pose", cfg.pose), ("disp", cfg.disp)):
        torch.manual_seed(seed)
        assert isinstance(model_cfg, (PoseConfig, DispConfig))
        model = (
            build_pose_model(model_cfg) if isinstance(model_cfg, PoseConfig) else build_disp_model(model_cfg)
        )
        assert model is not None
        save_checkpoint(ckpt_dir / f"{stage}_best.pt", {
            "stage": stage, "step": 1, "total_steps": 1, "best_val": 99.0,
            "model_args": dataclasses.asdict(model_cfg), "config": cfg.as_dict(), "model": model.state_dict(),
            "optimizer": {}, "norm_stats": stats.state_dict(),
        })  # fmt: skip


@pytest.fixture(scope="session")
def tiny_model_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An exported tiny model (float + int8) in a session temp folder; tests copy it before editing."""
    pytest.importorskip("torch")
    from s2m.export import export

    root = tmp_path_factory.mktemp("tiny")
    write_tiny_checkpoints(root / "ckpt")
    export(root / "ckpt", root / "model", TINY_RUN, int8=True, parity_windows=2)
    return root / "model"


@pytest.fixture
def model_copy(tiny_model_dir: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "model"
    shutil.copytree(tiny_model_dir, dst)
    return dst


def _edit_manifest(model_dir: Path, **changes: object) -> None:
    p = model_dir / MANIFEST_NAME
    raw = json.loads(p.read_text(encoding="utf-8"))
    raw.update(changes)
    p.write_text(json.dumps(raw), encoding="utf-8")


def _window(w: int = TINY_WINDOW) -> WindowConfig:
    return WindowConfig(rate_hz=30.0, window_frames=w)


def test_pose_model_tiny_export_loads_and_predicts_finite(tiny_model_dir: Path) -> None:
    model = PoseModel(load_manifest(tiny_model_dir, rate_hz=30.0), TINY_RUN, _window())
    ins = np.random.default_rng(0).normal(size=(TINY_WINDOW, 50)).astype(np.float32)
    x0 = model.sample(ins)
    assert x0.shape == (TINY_WINDOW, 66) and np.isfinite(x0).all()
    assert model.displacement(ins).shape == (TINY_WINDOW, 3)
    assert model.timesteps == [199, 0]


def test_load_manifest_corrupt_graph_names_the_file(model_copy: Path) -> None:
    f = model_copy / "denoiser.onnx"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(ModelArtifactError, match=r"denoiser\.onnx: sha256 .* \(corrupt or replaced file\)"):
        load_manifest(model_copy)


def test_load_manifest_missing_file_names_the_role(model_copy: Path) -> None:
    (model_copy / "disp_int8.onnx").unlink()
    with pytest.raises(ModelArtifactError, match=r"disp_int8 file .*disp_int8\.onnx is missing"):
        load_manifest(model_copy)


def test_load_manifest_truncated_json_names_the_manifest(model_copy: Path) -> None:
    p = model_copy / MANIFEST_NAME
    p.write_text(p.read_text(encoding="utf-8")[:100], encoding="utf-8")
    with pytest.raises(ModelArtifactError, match=r"manifest\.json: not valid JSON"):
        load_manifest(model_copy)


def test_pose_model_swapped_graph_with_valid_sha_fails_io_check(model_copy: Path) -> None:
    raw = json.loads((model_copy / MANIFEST_NAME).read_text(encoding="utf-8"))
    shutil.copy(model_copy / "disp.onnx", model_copy / "encoder.onnx")  # a valid graph in the wrong role
    raw["files"]["encoder"]["sha256"] = sha256_of(model_copy / "encoder.onnx")
    _edit_manifest(model_copy, files=raw["files"])
    with pytest.raises(
        ModelArtifactError, match=r"encoder\.onnx: inputs/outputs .* differ from manifest io\.encoder"
    ):
        PoseModel(load_manifest(model_copy), TINY_RUN, _window())


@pytest.mark.parametrize(
    ("window", "run", "match"),
    [
        (_window(60), TINY_RUN, r"window_frames 24 but window\.window_frames is 60"),
        (
            WindowConfig(rate_hz=25.0, window_frames=TINY_WINDOW),
            TINY_RUN,
            r"rate_hz 30\.0 but window\.rate_hz is 25",
        ),
        (
            _window(),
            dataclasses.replace(TINY_RUN, hop_frames=20, lookahead_frames=4),
            r"no history for model\.hop",
        ),
        (_window(), dataclasses.replace(TINY_RUN, steps=201), r"200 steps but model\.steps is 201"),
    ],
)
def test_pose_model_config_mismatch_raises_naming_manifest(
    tiny_model_dir: Path, window: WindowConfig, run: ModelConfig, match: str
) -> None:
    with pytest.raises(ModelArtifactError, match=r"manifest\.json: .*" + match):
        PoseModel(load_manifest(tiny_model_dir), run, window)


def test_pose_model_int8_without_int8_files_raises(model_copy: Path) -> None:
    raw = json.loads((model_copy / MANIFEST_NAME).read_text(encoding="utf-8"))
    _edit_manifest(model_copy, files={k: v for k, v in raw["files"].items() if not k.endswith("_int8")})
    with pytest.raises(ModelArtifactError, match=r"model\.precision = 'int8' needs files"):
        PoseModel(load_manifest(model_copy), dataclasses.replace(TINY_RUN, precision="int8"), _window())


def test_normalization_zero_std_in_manifest_raises(model_copy: Path) -> None:
    raw = json.loads((model_copy / MANIFEST_NAME).read_text(encoding="utf-8"))
    raw["normalization"]["joints_std"][5] = 0.0
    _edit_manifest(model_copy, normalization=raw["normalization"])
    with pytest.raises(ModelArtifactError, match=r"normalization\.joints_std must be 66 finite values > 0"):
        Normalization.from_manifest(load_manifest(model_copy))


def test_normalization_round_trip_matches_formula(tiny_model_dir: Path) -> None:
    norm = Normalization.from_manifest(load_manifest(tiny_model_dir))
    x = np.random.default_rng(1).normal(size=(5, 50)).astype(np.float32)
    np.testing.assert_allclose(norm.norm_insole(x), (x - norm.insole_mean) / norm.insole_std, rtol=1e-6)
    j = norm.denorm_joints(np.zeros((5, 66), np.float32))
    np.testing.assert_allclose(j.reshape(5, 66), np.broadcast_to(norm.joints_mean, (5, 66)), rtol=1e-6)


def test_ddim_timesteps_span_schedule() -> None:
    assert ddim_timesteps(200, 1) == [199] and ddim_timesteps(200, 4) == [199, 133, 66, 0]
    with pytest.raises(ValueError, match="DDIM steps = 0"):
        ddim_timesteps(200, 0)


def _trunc_alpha_bar(raw: dict) -> None:
    raw["diffusion"]["alpha_bar"] = raw["diffusion"]["alpha_bar"][:100]  # T = 100: timesteps [99, 0]


def _channels_out_of_range(raw: dict) -> None:
    raw["disp_input_channels"] = [c + 40 for c in raw["disp_input_channels"]]  # >= 50: IndexError at a window


@pytest.mark.parametrize(
    ("edit", "window", "match"),
    [
        (lambda r: r.pop("state_dim"), TINY_WINDOW, r"manifest lacks 'state_dim'"),
        (lambda r: r.update(state_dim=60), TINY_WINDOW, r"state_dim is 60, expected 66"),
        (lambda r: r.update(state_dim="66"), TINY_WINDOW, r"state_dim is '66', expected 66"),
        # the graphs (and io) are 24 frames wide: caught at load, not by onnxruntime at the first window
        (lambda r: r.update(window_frames=30), 30,
         r"io\.encoder\.inputs\.insole is \[1, 24, 50\], expected \[1, 30, 50\]"),
        (lambda r: r.update(disp_input_channels=r["disp_input_channels"][:10]), TINY_WINDOW,
         r"io\.disp\.inputs\.disp_input is \[1, 24, 12\], expected \[1, 24, 10\]"),
        (_channels_out_of_range, TINY_WINDOW, r"disp_input_channels is .*, expected .*0\.\.49"),
        (lambda r: r.update(disp_input_channels="imu"), TINY_WINDOW, r"disp_input_channels is 'imu'"),
        (_trunc_alpha_bar, TINY_WINDOW,
         r"diffusion\.alpha_bar has 100 values but diffusion\.schedule_steps is 200"),
        (lambda r: r["diffusion"].update(alpha_bar=[1.5] * 200), TINY_WINDOW, r"diffusion\.alpha_bar"),
        (lambda r: r["diffusion"].update(alpha_bar=["x"] * 200), TINY_WINDOW, r"diffusion\.alpha_bar"),
        (lambda r: r["diffusion"].pop("alpha_bar"), TINY_WINDOW, r"diffusion\.alpha_bar"),
        (lambda r: r.update(rate_hz="abc"), TINY_WINDOW, r"rate_hz is 'abc', expected a number > 0"),
        (lambda r: r.update(rate_hz=None), TINY_WINDOW, r"rate_hz is None"),
        (lambda r: r.update(window_frames="24"), TINY_WINDOW,
         r"window_frames is '24', expected an integer > 0"),
        (lambda r: r.update(window_frames=24.5), TINY_WINDOW, r"window_frames is 24\.5"),
        (lambda r: r.update(window_frames=None), TINY_WINDOW, r"window_frames is None"),
        (lambda r: r.update(joint_names=5), TINY_WINDOW, r"joint_names differ"),
        (lambda r: r.update(format_version=True), TINY_WINDOW, r"format_version True, this runtime reads 1"),
        (lambda r: r.update(format_version="1"), TINY_WINDOW, r"format_version '1', this runtime reads 1"),
        (lambda r: r.update(steps="x"), TINY_WINDOW, r"steps is 'x', expected an integer"),
        (lambda r: r["files"].update(encoder="encoder.onnx"), TINY_WINDOW,
         r"files\.encoder is 'encoder\.onnx'"),
        (lambda r: r["files"]["disp"].pop("sha256"), TINY_WINDOW, r"files\.disp is .*, expected .*sha256"),
        (lambda r: r.update(io=[]), TINY_WINDOW, r"io is \[\], expected"),
        (lambda r: r.update(normalization=[]), TINY_WINDOW, r"normalization is \[\], expected"),
        (lambda r: r["normalization"].update(insole_mean="abc"), TINY_WINDOW,
         r"normalization\.insole_mean must be 50 finite values"),
    ],
)
def test_pose_model_malformed_manifest_raises_at_load_naming_the_field(
    model_copy: Path, edit: Any, window: int, match: str
) -> None:
    """A missing key, a wrong type or a value the graphs disagree with: a ModelArtifactError naming the
    manifest and the field when the model loads, never a TypeError/KeyError or onnxruntime's error at the
    first window."""
    p = model_copy / MANIFEST_NAME
    raw = json.loads(p.read_text(encoding="utf-8"))
    edit(raw)
    p.write_text(json.dumps(raw), encoding="utf-8")
    with pytest.raises(ModelArtifactError, match=r"manifest\.json: .*" + match):
        PoseModel(load_manifest(model_copy), TINY_RUN, _window(window))


@pytest.mark.parametrize("doc", ["1", "null", "[]", '"manifest"'])
def test_load_manifest_not_an_object_names_the_manifest(model_copy: Path, doc: str) -> None:
    (model_copy / MANIFEST_NAME).write_text(doc, encoding="utf-8")
    with pytest.raises(ModelArtifactError, match=r"manifest\.json: expected a JSON object"):
        load_manifest(model_copy)


def test_pose_model_extra_manifest_key_is_ignored(model_copy: Path) -> None:
    _edit_manifest(model_copy, some_future_field={"a": 1})
    model = PoseModel(load_manifest(model_copy), TINY_RUN, _window())
    assert model.timesteps == [199, 0] and model.state_dim == 66
