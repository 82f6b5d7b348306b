"""s2m-export: ONNX vs torch parity, the manifest's fields and provenance, checkpoint checks, one normalisation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from s2m import export as export_mod
from s2m import model as s2m_model
from s2m.data import NormStats
from s2m.export import FLOAT_TOLERANCE, find_checkpoints, load_models, main
from s2m.train import load_checkpoint, save_checkpoint

from edge import model as edge_model
from edge.errors import ModelArtifactError
from edge.model import MANIFEST_FORMAT_VERSION, PoseModel, load_manifest, sha256_of
from edge.skeleton import JOINT_NAMES
from tests.edge.test_model import TINY_RUN, TINY_WINDOW, tiny_model_dir, write_tiny_checkpoints  # noqa: F401 - fixture


def _torch_models(model_dir: Path) -> tuple[s2m_model.S2MDenoiser, torch.nn.Module, NormStats]:
    m = json.loads((model_dir / "manifest.json").read_text(encoding="utf-8"))
    ck = find_checkpoints(Path(m["training"]["pose_checkpoint"]["path"]).parent)
    return load_models(ck)


def test_export_float_sampler_matches_torch(tiny_model_dir: Path) -> None:
    pose, disp, _ = _torch_models(tiny_model_dir)
    rt = PoseModel(load_manifest(tiny_model_dir), TINY_RUN)
    g = torch.Generator().manual_seed(3)
    ins, x0_known = torch.randn(1, TINY_WINDOW, 50, generator=g), torch.randn(1, TINY_WINDOW, 66, generator=g)
    known = torch.arange(TINY_WINDOW)[None] < 10
    for steps in (1, 2, 4):
        rt.timesteps = edge_model.ddim_timesteps(200, steps)
        ref = s2m_model.ddim_sample(pose, ins, steps, known, x0_known, torch.from_numpy(rt.noise)[None])[
            0
        ].numpy()
        out = rt.sample(ins[0].numpy(), known[0].numpy(), x0_known[0].numpy())
        assert np.abs(out - ref).max() <= FLOAT_TOLERANCE * np.abs(ref).max(), steps
    with torch.no_grad():
        ref_d = disp(ins[..., list(s2m_model.IMU_CHANNELS)])[0].numpy()
    np.testing.assert_allclose(
        rt.displacement(ins[0].numpy()), ref_d, rtol=0, atol=1e-5 * np.abs(ref_d).max()
    )


def test_export_denoiser_one_step_matches_torch_at_every_timestep(tiny_model_dir: Path) -> None:
    pose, _, _ = _torch_models(tiny_model_dir)
    rt = PoseModel(load_manifest(tiny_model_dir), TINY_RUN)
    ins, x_t = torch.randn(1, TINY_WINDOW, 50), torch.randn(1, TINY_WINDOW, 66)
    known = torch.arange(TINY_WINDOW)[None] < 5
    cond = rt.encode(ins[0].numpy())
    for t in (0, 57, 199):
        with torch.no_grad():
            ref = pose.denoise(x_t, torch.tensor([t]), pose.encode_condition(ins), known)[0].numpy()
        out = rt.denoise(x_t[0].numpy(), t, cond, known[0].numpy())
        assert np.abs(out - ref).max() <= FLOAT_TOLERANCE * np.abs(ref).max(), t


def test_export_manifest_fields_and_checksums(tiny_model_dir: Path) -> None:
    m = json.loads((tiny_model_dir / "manifest.json").read_text(encoding="utf-8"))
    assert m["format_version"] == MANIFEST_FORMAT_VERSION and tuple(m["joint_names"]) == JOINT_NAMES
    assert (m["rate_hz"], m["window_frames"], m["state_dim"], m["opset"]) == (30.0, TINY_WINDOW, 66, 17)
    assert (m["steps"], m["hop"], m["lookahead"]) == (2, 4, 2)
    assert m["disp_input_channels"] == list(s2m_model.IMU_CHANNELS)
    assert {k: len(v) for k, v in m["normalization"].items()} == {
        "insole_mean": 50,
        "insole_std": 50,
        "joints_mean": 66,
        "joints_std": 66,
        "disp_mean": 3,
        "disp_std": 3,
    }
    assert m["io"]["encoder"]["outputs"] == {
        f"{kv}{i}": [1, 8, TINY_WINDOW, 2] for i in (0, 1) for kv in "kv"
    }
    assert m["io"]["denoiser"]["inputs"]["x_t"] == [1, TINY_WINDOW, 66] and m["io"]["disp"]["outputs"][
        "disp"
    ] == [1, TINY_WINDOW, 3]
    assert m["quantization"]["int8"]["op_types"] == ["MatMul"] and m["quantization"]["float"] is None
    assert (
        m["training"]["config"]["data"]["source"] == "synthetic"
        and m["training"]["pose_checkpoint"]["step"] == 1
    )
    assert (
        "sha" in m["git"]
        and len(m["diffusion"]["alpha_bar"]) == 200
        and m["diffusion"]["alpha_bar"][-1] == 0.0
    )
    for role, f in m["files"].items():
        assert sha256_of(tiny_model_dir / f["path"]) == f["sha256"], role
    size = sum((tiny_model_dir / f["path"]).stat().st_size for f in m["files"].values())
    assert size < 2_000_000
    par = m["evaluation"]["export_parity"]
    assert par["float"]["x0_max_rel_err"] <= FLOAT_TOLERANCE and par["int8"]["mpjpe_vs_float_cm"] > 0.0


def test_export_cli_writes_model_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_tiny_checkpoints(tmp_path / "ckpt", seed=1)
    rc = main([str(tmp_path / "ckpt"), "--out", str(tmp_path / "m"), "--steps", "1", "--hop", "3",
               "--lookahead", "0", "--parity-windows", "1"])  # fmt: skip
    assert rc == 0 and json.loads(capsys.readouterr().out.strip().splitlines()[-1])["steps"] == 1
    m = load_manifest(tmp_path / "m")
    assert sorted(m.files) == ["denoiser", "disp", "encoder"] and m.raw["quantization"]["int8"] is None
    assert not (tmp_path / "m.tmp").exists()


def test_export_refuses_to_replace_a_folder_that_is_not_an_earlier_export(tmp_path: Path,
                                                                          caplog: pytest.LogCaptureFixture) -> None:  # fmt: skip
    write_tiny_checkpoints(tmp_path / "ckpt", seed=1)
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "notes.txt").write_text("mine")
    (tmp_path / "afile").write_text("mine")
    for out in ("notes", "afile", "ckpt", "ckpt/m"):  # someone's folder, a file, the run itself, inside it
        assert main([str(tmp_path / "ckpt"), "--out", str(tmp_path / out), "--parity-windows", "1"]) == 2, out
    assert (tmp_path / "notes" / "notes.txt").read_text() == "mine" and (tmp_path / "afile").read_text() == "mine"
    assert (tmp_path / "ckpt" / "pose_best.pt").is_file() and not (tmp_path / "ckpt" / "m").exists()
    assert "not an earlier export" in caplog.text and "which is being exported" in caplog.text


def test_export_cond_tokens_model_round_trips_through_the_runtime(tmp_path: Path) -> None:
    """pose.cond_tokens adds one encoder output (cond_tokens) that the runtime passes on to the denoiser by name."""
    write_tiny_checkpoints(tmp_path / "ckpt", seed=2, overrides=("pose.cond_tokens=true",))
    main([str(tmp_path / "ckpt"), "--out", str(tmp_path / "m"), "--steps", "2", "--hop", "4", "--lookahead", "2",
          "--parity-windows", "1"])  # fmt: skip
    m = load_manifest(tmp_path / "m")
    assert list(m.raw["io"]["encoder"]["outputs"])[-1] == "cond_tokens"
    assert m.raw["io"]["encoder"]["outputs"]["cond_tokens"] == [1, 3 * TINY_WINDOW, 16]
    pose, _, _ = _torch_models(tmp_path / "m")
    assert pose.cfg.cond_tokens
    rt = PoseModel(m, TINY_RUN)
    ins = torch.randn(1, TINY_WINDOW, 50, generator=torch.Generator().manual_seed(4))
    ref = s2m_model.ddim_sample(pose, ins, 2, noise=torch.from_numpy(rt.noise)[None])[0].numpy()
    out = rt.sample(ins[0].numpy())
    assert np.abs(out - ref).max() <= FLOAT_TOLERANCE * np.abs(ref).max()


def test_export_heading_frame_flag_reaches_the_runtime_and_must_match(tmp_path: Path,
                                                                     caplog: pytest.LogCaptureFixture) -> None:
    """data.canonical_heading is a property of the model: the manifest carries it to edge.pose_stream, and a
    displacement checkpoint trained the other way is refused (the runtime turns both models' windows)."""
    write_tiny_checkpoints(tmp_path / "ckpt", seed=3, overrides=("data.canonical_heading=true",))
    args = ["--steps", "1", "--hop", "3", "--lookahead", "0", "--parity-windows", "1"]
    assert main([str(tmp_path / "ckpt"), "--out", str(tmp_path / "m"), *args]) == 0
    assert PoseModel(load_manifest(tmp_path / "m"), TINY_RUN).canonical_heading
    ck = load_checkpoint(tmp_path / "ckpt" / "disp_best.pt")
    ck["config"]["data"]["canonical_heading"] = False
    save_checkpoint(tmp_path / "ckpt" / "disp_best.pt", ck)
    assert main([str(tmp_path / "ckpt"), "--out", str(tmp_path / "m2"), *args]) != 0
    assert "trained without data.canonical_heading" in caplog.text and not (tmp_path / "m2").exists()
    # the loaded-frames heading (data.heading_from_contact) travels and must match the same way
    write_tiny_checkpoints(tmp_path / "ck3", seed=3, overrides=("data.canonical_heading=true", "data.heading_from_contact=true"))
    assert main([str(tmp_path / "ck3"), "--out", str(tmp_path / "m3"), *args]) == 0
    assert PoseModel(load_manifest(tmp_path / "m3"), TINY_RUN).heading_from_contact
    assert not PoseModel(load_manifest(tmp_path / "m"), TINY_RUN).heading_from_contact
    ck = load_checkpoint(tmp_path / "ck3" / "disp_best.pt")
    ck["config"]["data"]["heading_from_contact"] = False
    save_checkpoint(tmp_path / "ck3" / "disp_best.pt", ck)
    assert main([str(tmp_path / "ck3"), "--out", str(tmp_path / "m4"), *args]) != 0
    assert "trained without data.heading_from_contact" in caplog.text and not (tmp_path / "m4").exists()


def test_export_rebases_a_displacement_model_trained_with_other_statistics(tmp_path: Path) -> None:
    """A displacement checkpoint whose normalisation differs from the pose model's (another dataset version) is
    re-expressed in the pose model's, exactly: on raw insoles it predicts the same metres as before."""
    write_tiny_checkpoints(tmp_path / "ckpt")
    ck = load_checkpoint(tmp_path / "ckpt" / "disp_best.pt")
    g = torch.Generator().manual_seed(5)
    own = {k: v.clone() for k, v in ck["norm_stats"].items()}
    own["insole_std"] = own["insole_std"] * (0.5 + torch.rand(own["insole_std"].shape, generator=g))
    own["insole_mean"] = own["insole_mean"] + torch.randn(own["insole_mean"].shape, generator=g)
    own["disp_std"] = own["disp_std"] * 1.7
    ck["norm_stats"] = own
    save_checkpoint(tmp_path / "ckpt" / "disp_best.pt", ck)
    cks = find_checkpoints(tmp_path / "ckpt")
    _, disp, stats = load_models(cks)  # rebased onto the pose model's statistics
    original = s2m_model.build_disp_model(s2m_model.DispConfig(**ck["model_args"]))
    original.load_state_dict(ck["model"])
    original.eval()
    own_stats = NormStats.from_state_dict(own)
    raw = torch.randn(3, TINY_WINDOW, 50, generator=g) * 5.0 + 2.0
    ch = list(s2m_model.DISP_INPUTS[s2m_model.DispConfig(**ck["model_args"]).inputs])
    with torch.no_grad():
        want = own_stats.denorm_disp(original(own_stats.norm_insole(raw)[..., ch]))
        got = stats.denorm_disp(disp(stats.norm_insole(raw)[..., ch]))
        unrebased = stats.denorm_disp(original(stats.norm_insole(raw)[..., ch]))
    torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-5 * float(want.abs().max()))
    assert float((unrebased - want).abs().max()) > 0.1 * float(want.abs().max())  # the statistics mattered
    # the MLP baseline (flattened window) folds the same way
    mlp = s2m_model.MLPRegressor(len(ch), 3, TINY_WINDOW, 16, 2, 0.0).eval()
    ref = {k: v.clone() for k, v in mlp.state_dict().items()}
    export_mod.rebase_disp_norm(mlp, tuple(ch), own_stats, stats)
    before = s2m_model.MLPRegressor(len(ch), 3, TINY_WINDOW, 16, 2, 0.0).eval()
    before.load_state_dict(ref)
    with torch.no_grad():
        torch.testing.assert_close(stats.denorm_disp(mlp(stats.norm_insole(raw)[..., ch])),
                                   own_stats.denorm_disp(before(own_stats.norm_insole(raw)[..., ch])),
                                   rtol=1e-4, atol=1e-5)  # fmt: skip
    with pytest.raises(ModelArtifactError, match=r"pose\.pt not found"):
        find_checkpoints(tmp_path / "ckpt", latest=True)


def test_export_ensemble_is_the_mean_of_its_members_and_recovers_to_them(tmp_path: Path) -> None:
    """Several --disp checkpoints: the runtime's one disp graph returns the mean of the members' displacements
    (one of them trained with other statistics, rebased); s2m-recover gives each member back (disp_0.pt, ...),
    and re-exporting those reproduces the graph."""
    from s2m.export import export
    from s2m.recover import main as recover_main

    write_tiny_checkpoints(tmp_path / "a", seed=1)
    write_tiny_checkpoints(tmp_path / "b", seed=2)
    g = torch.Generator().manual_seed(0)
    for run in ("a", "b"):  # trained weights (an untrained model's equal zero biases export to another graph)
        for stage in ("pose", "disp"):
            ck = load_checkpoint(tmp_path / run / f"{stage}_best.pt")
            ck["model"] = {k: v + 0.01 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v
                           for k, v in ck["model"].items()}  # fmt: skip
            save_checkpoint(tmp_path / run / f"{stage}_best.pt", ck)
    other = load_checkpoint(tmp_path / "b" / "disp_best.pt")
    other["norm_stats"]["insole_std"] = other["norm_stats"]["insole_std"] * 1.3
    save_checkpoint(tmp_path / "b" / "disp_best.pt", other)
    members = [tmp_path / "a" / "disp_best.pt", tmp_path / "b" / "disp_best.pt"]
    m = export(tmp_path / "a", tmp_path / "ens", TINY_RUN, int8=False, disp_ckpt=members, parity_windows=1)
    assert m["disp_model"]["kind"] == "ensemble" and len(m["disp_model"]["members"]) == 2
    assert [c["norm_rebased_onto_pose"] for c in m["training"]["disp_checkpoints"]] == [False, True]
    singles = [export(tmp_path / "a", tmp_path / f"single{i}", TINY_RUN, int8=False, disp_ckpt=[p], parity_windows=1)
               for i, p in enumerate(members)]  # fmt: skip
    assert all(s["disp_model"]["kind"] == "transformer" for s in singles)
    ins = np.random.default_rng(0).normal(size=(TINY_WINDOW, 50)).astype(np.float32)
    got = PoseModel(load_manifest(tmp_path / "ens"), TINY_RUN).displacement(ins)
    each = [PoseModel(load_manifest(tmp_path / f"single{i}"), TINY_RUN).displacement(ins) for i in (0, 1)]
    np.testing.assert_allclose(got, 0.5 * (each[0] + each[1]), rtol=0, atol=1e-5 * np.abs(got).max())
    assert np.abs(each[0] - each[1]).max() > 0.1 * np.abs(got).max()  # two different members
    assert recover_main([str(tmp_path / "ens"), "--out", str(tmp_path / "run")]) == 0
    assert not (tmp_path / "run" / "disp.pt").exists()
    again = export(tmp_path / "run", tmp_path / "ens2", TINY_RUN, int8=False, latest=True,
                   disp_ckpt=[tmp_path / "run" / "disp_0.pt", tmp_path / "run" / "disp_1.pt"], parity_windows=1)  # fmt: skip
    assert again["training"]["disp_checkpoints"][1]["norm_rebased_onto_pose"] is False  # recovered: rebased already
    np.testing.assert_allclose(PoseModel(load_manifest(tmp_path / "ens2"), TINY_RUN).displacement(ins), got,
                               rtol=0, atol=1e-5 * np.abs(got).max())  # fmt: skip


def test_export_ensemble_members_must_read_the_same_inputs(tmp_path: Path) -> None:
    write_tiny_checkpoints(tmp_path / "a", seed=1)
    ck = load_checkpoint(tmp_path / "a" / "disp_best.pt")
    ck["model_args"] = {**ck["model_args"], "inputs": "pressure_imu"}
    save_checkpoint(tmp_path / "a" / "disp_other.pt", ck)
    with pytest.raises(ModelArtifactError, match=r"disp_other\.pt: reads inputs 'pressure_imu'"):
        find_checkpoints(tmp_path / "a", disp=[tmp_path / "a" / "disp_best.pt", tmp_path / "a" / "disp_other.pt"])


def test_norm_stats_use_the_runtime_normalisation(tiny_model_dir: Path) -> None:
    """STYLE R11: training's torch NormStats and the runtime's numpy Normalization give the same arrays."""
    _, _, stats = _torch_models(tiny_model_dir)
    norm = edge_model.Normalization.from_manifest(load_manifest(tiny_model_dir))
    x = np.random.default_rng(0).normal(size=(TINY_WINDOW, 50)).astype(np.float32)
    np.testing.assert_array_equal(stats.norm_insole(torch.from_numpy(x)).numpy(), norm.norm_insole(x))
    y = np.random.default_rng(1).normal(size=(TINY_WINDOW, 66)).astype(np.float32)
    np.testing.assert_array_equal(stats.denorm_joints(torch.from_numpy(y)).numpy(), norm.denorm_joints(y))
    d = y[:, :3]
    np.testing.assert_array_equal(stats.denorm_disp(torch.from_numpy(d)).numpy(), norm.denorm_disp(d))


@pytest.mark.parametrize("steps", [1, 2, 3, 4, 10, 200])
def test_ddim_timesteps_runtime_equals_training(steps: int) -> None:
    assert edge_model.ddim_timesteps(200, steps) == s2m_model.ddim_timesteps(200, steps)


def _perturbed_checkpoints(folder: Path, disp_train: dict | None = None) -> None:
    """Tiny pose + disp checkpoints with every weight perturbed, as training leaves them (an untrained model's
    equal tensors, zero biases, export to a different graph); ``disp_train`` overrides the disp's [train]."""
    write_tiny_checkpoints(folder)
    g = torch.Generator().manual_seed(0)
    for stage in ("pose", "disp"):
        path = folder / f"{stage}_best.pt"
        ck = load_checkpoint(path)
        ck["model"] = {k: v + 0.01 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v
                       for k, v in ck["model"].items()}  # fmt: skip
        if stage == "disp" and disp_train:
            ck["config"]["train"] = {**ck["config"]["train"], **disp_train}
        save_checkpoint(path, ck)


def test_recover_returns_the_exported_weights_and_resumes(tmp_path: Path) -> None:
    """s2m-recover: the float graphs give back every trained weight exactly; the checkpoints load for
    --resume (model_args, step, normalisation from the manifest). The weights are perturbed first, as training
    leaves them: an untrained model's equal tensors (zero biases) export to a different graph."""
    from s2m.export import export
    from s2m.recover import main as recover_main

    _perturbed_checkpoints(tmp_path / "ckpt")
    export(tmp_path / "ckpt", tmp_path / "model", TINY_RUN, int8=False, parity_windows=1)
    assert recover_main([str(tmp_path / "model"), "--out", str(tmp_path / "run")]) == 0
    ck = find_checkpoints(tmp_path / "ckpt")
    for stage, original in (("pose", ck.pose), ("disp", ck.disp)):
        got = load_checkpoint(tmp_path / "run" / f"{stage}.pt")
        assert got["model_args"] == original["model_args"] and got["step"] == original["step"]
        params = {k for k, _ in (s2m_model.S2MDenoiser(s2m_model.PoseConfig(**original["model_args"])) if stage == "pose"
                  else s2m_model.build_disp_model(s2m_model.DispConfig(**original["model_args"]))).named_parameters()}
        for k in params:
            torch.testing.assert_close(got["model"][k], original["model"][k], rtol=0, atol=1e-6, msg=f"{stage}.{k}")
        for k, v in original["norm_stats"].items():
            torch.testing.assert_close(got["norm_stats"][k], v.float(), rtol=1e-6, atol=1e-6)
        assert got["optimizer"]["param_groups"] and not got["optimizer"]["state"]  # fresh Adam moments


def test_recover_refuses_another_architecture(tiny_model_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    import shutil

    from s2m.recover import main as recover_main

    model_copy = tmp_path / "model"
    shutil.copytree(tiny_model_dir, model_copy)
    raw = json.loads((model_copy / "manifest.json").read_text(encoding="utf-8"))
    raw["pose_model"]["d_ff"] *= 2
    (model_copy / "manifest.json").write_text(json.dumps(raw), encoding="utf-8")
    assert recover_main([str(model_copy), "--out", str(tmp_path / "run")]) == 2
    assert "architecture" in capsys.readouterr().err


def test_export_refuses_a_model_whose_outputs_are_not_finite(tmp_path: Path) -> None:
    """A diverged checkpoint (a NaN weight) gives NaN parity errors; NaN > tolerance is False, so the float
    check must not read it as a pass (it shipped a model that streams NaN poses)."""
    from s2m.export import export

    write_tiny_checkpoints(tmp_path / "ckpt")
    ck = load_checkpoint(tmp_path / "ckpt" / "pose_best.pt")
    name = next(k for k, v in ck["model"].items() if v.is_floating_point() and v.dim() == 2)
    ck["model"][name] = ck["model"][name] * float("nan")
    save_checkpoint(tmp_path / "ckpt" / "pose_best.pt", ck)
    with pytest.raises(ModelArtifactError, match=r"not finite"):
        export(tmp_path / "ckpt", tmp_path / "m", TINY_RUN, int8=False, parity_windows=1)
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("windows", ["0", "-1"])
def test_export_parity_windows_below_one_is_refused_up_front(
    tmp_path: Path, windows: str, caplog: pytest.LogCaptureFixture
) -> None:
    """--parity-windows 0 would leave the float parity check nothing to check (it crashed in np.stack)."""
    write_tiny_checkpoints(tmp_path / "ckpt")
    assert main([str(tmp_path / "ckpt"), "--out", str(tmp_path / "m"), "--parity-windows", windows]) == 2
    assert "--parity-windows" in caplog.text and not (tmp_path / "m").exists()
    assert not (tmp_path / "m.tmp").exists()


@pytest.mark.parametrize("damage", ["truncate_graph", "truncate_graph_sha_updated", "bad_json"])
def test_recover_damaged_model_dir_names_the_file(tiny_model_dir: Path, tmp_path: Path, damage: str,
                                                  capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    """A corrupt graph or manifest: exit 2 and a message naming the file, not protobuf's/json's traceback."""
    import shutil

    from s2m.recover import main as recover_main

    model_copy = tmp_path / "model"
    shutil.copytree(tiny_model_dir, model_copy)
    manifest = model_copy / "manifest.json"
    if damage == "bad_json":
        manifest.write_text(manifest.read_text(encoding="utf-8")[:50], encoding="utf-8")
        name = "manifest.json"
    else:
        name = "encoder.onnx"
        (model_copy / name).write_bytes((model_copy / name).read_bytes()[:500])
        if damage.endswith("sha_updated"):
            raw = json.loads(manifest.read_text(encoding="utf-8"))
            raw["files"]["encoder"]["sha256"] = sha256_of(model_copy / name)
            manifest.write_text(json.dumps(raw), encoding="utf-8")
    assert recover_main([str(model_copy), "--out", str(tmp_path / "run")]) == 2
    assert name in capsys.readouterr().err


def test_recover_needs_only_the_float_graphs(tmp_path: Path) -> None:
    """s2m-recover reads the float graphs alone: a model dir without its int8 copies recovers."""
    from s2m.export import export
    from s2m.recover import main as recover_main

    write_tiny_checkpoints(tmp_path / "ckpt")
    g = torch.Generator().manual_seed(0)
    for stage in ("pose", "disp"):  # trained-like weights (module doc of s2m.recover)
        path = tmp_path / "ckpt" / f"{stage}_best.pt"
        ck = load_checkpoint(path)
        ck["model"] = {k: v + 0.01 * torch.randn(v.shape, generator=g) if v.is_floating_point() else v
                       for k, v in ck["model"].items()}  # fmt: skip
        save_checkpoint(path, ck)
    export(tmp_path / "ckpt", tmp_path / "model", TINY_RUN, int8=True, parity_windows=1)
    for role in ("encoder", "denoiser", "disp"):
        (tmp_path / "model" / f"{role}_int8.onnx").unlink()
    assert recover_main([str(tmp_path / "model"), "--out", str(tmp_path / "run")]) == 0


def test_shipped_model_samples_on_the_training_schedule() -> None:
    """models/default: the manifest's alpha_bar is training's schedule (zero terminal SNR, T = 200), bit
    for bit, and the runtime's K = 2 DDIM timesteps are training's ([199, 0])."""
    from edge.config import ModelConfig, WindowConfig

    m = load_manifest(edge_model.default_model_dir())
    d, pc = m.raw["diffusion"], m.raw["pose_model"]
    assert (d["schedule_steps"], d["zero_terminal_snr"]) == (pc["diffusion_steps"], pc["zero_terminal_snr"])
    assert (d["schedule_steps"], d["zero_terminal_snr"], m.raw["steps"]) == (200, True, 2)
    sched = s2m_model.Schedule(200, d["beta_start"], d["beta_end"], zero_terminal_snr=True)
    np.testing.assert_array_equal(np.asarray(d["alpha_bar"], np.float32), sched.alpha_bar.numpy())
    rt = PoseModel(m, ModelConfig(), WindowConfig(rate_hz=m.rate_hz, window_frames=m.window_frames))
    assert rt.timesteps == s2m_model.ddim_timesteps(sched.steps, 2) == [199, 0]
    np.testing.assert_array_equal(rt.alpha_bar.astype(np.float32), sched.alpha_bar.numpy())


def test_recover_gives_each_displacement_checkpoint_its_own_training_config(tmp_path: Path) -> None:
    """The manifest keeps each displacement model's training config (training.disp_configs); the recovered
    disp.pt must carry that one, not the pose model's (a re-export would record the pose's as the
    member's)."""
    from s2m.export import export
    from s2m.recover import main as recover_main

    _perturbed_checkpoints(tmp_path / "ckpt", disp_train={"seed": 7, "stages": ["disp"]})
    m = export(tmp_path / "ckpt", tmp_path / "model", TINY_RUN, int8=False, parity_windows=1)
    assert m["training"]["disp_configs"][0]["train"]["seed"] == 7 != m["training"]["config"]["train"]["seed"]
    assert recover_main([str(tmp_path / "model"), "--out", str(tmp_path / "run")]) == 0
    written = json.loads((tmp_path / "model" / "manifest.json").read_text(encoding="utf-8"))["training"]
    assert load_checkpoint(tmp_path / "run" / "disp.pt")["config"] == written["disp_configs"][0]
    assert load_checkpoint(tmp_path / "run" / "pose.pt")["config"] == written["config"]
