"""s2m-eval: window plan, autoregressive inpainting wiring, checkpoint loading, the CLI modes (evaluate.py,
eval_report.py). Models are tiny and untrained (weights from a fixed seed), so the tests check plumbing and
invariants, never accuracy."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from s2m import evaluate as ev
from s2m.data import compute_stats, save_split, synthetic_split
from s2m.eval_report import mean_curve, paired_differences, paired_table, split_takes
from s2m.model import build_disp_model, build_pose_model
from s2m.train import load_config

W = 12
TINY = ["data.window=12", "pose.d_model=16", "pose.d_ff=16", "pose.n_layer=1", "disp.d_model=16", "disp.d_ff=16",
        "disp.n_layer=1", "train.eval_ddim_steps=2", "pose.zero_terminal_snr=true"]  # fmt: skip




def write_run(run_dir: Path, overrides: list[str] = (), with_disp: bool = True) -> Path:
    """A run dir in s2m-train's checkpoint format (config, model_args, norm_stats, step), random weights."""
    cfg = load_config(None, TINY + list(overrides))
    stats = compute_stats(synthetic_split(3, 60, 1), True).state_dict()
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    stages = [("pose", build_pose_model(cfg.pose), cfg.pose)]
    if with_disp:
        stages.append(("disp", build_disp_model(cfg.disp), cfg.disp))
    for stage, model, model_cfg in stages:
        payload = {"stage": stage, "step": 7, "model_args": model_cfg.__dict__, "config": cfg.as_dict(),
                   "model": model.state_dict() if model is not None else {}, "norm_stats": stats}  # fmt: skip
        torch.save(payload, run_dir / f"{stage}.pt")
    return run_dir


@pytest.mark.parametrize(
    ("frames", "history", "plan"),
    [
        (5, 6, [(0, 0)]),  # shorter than the window: one padded window
        (12, 6, [(0, 0)]),
        (20, 6, [(0, 0), (6, 6), (8, 10)]),  # the last window ends at the take's end, knowing 10 frames
        (30, 6, [(0, 0), (6, 6), (12, 6), (18, 6)]),
        (13, 0, [(0, 0), (1, 11)]),
    ],
)
def test_window_plan_by_hand(frames: int, history: int, plan: list[tuple[int, int]]) -> None:
    got = ev.window_plan(frames, W, history)
    assert got == plan
    covered = {f for s, k in got for f in range(s + k, s + W)}
    assert covered >= set(range(frames))


def test_window_plan_history_not_below_window() -> None:
    with pytest.raises(ValueError, match="history"):
        ev.window_plan(30, W, W)


def test_reconstruct_shapes_and_batching_do_not_change_results(tmp_path: Path) -> None:
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"), history=4)
    takes = [synthetic_split(1, n, 5).insole for n in (7, 12, 31)]
    together = recon.reconstruct(takes)
    assert [r.joints_m.shape for r in together] == [(7, 22, 3), (12, 22, 3), (31, 22, 3)]
    assert all(
        r.root_disp_m is not None and r.root_disp_m.shape == (len(x), 3) for r, x in zip(together, takes)
    )
    alone = recon.reconstruct(takes[:1])[0]  # the first take alone has the same take index and noise
    np.testing.assert_allclose(alone.joints_m, together[0].joints_m, atol=1e-5)
    again = recon.reconstruct(takes)
    np.testing.assert_array_equal(again[2].joints_m, together[2].joints_m)  # seeded


def test_reconstruct_gives_the_previous_window_as_known_history(tmp_path: Path, monkeypatch) -> None:
    calls: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    real = ev.ddim_sample

    def spy(model, insole, steps, known_mask=None, known_x0=None, noise=None, generator=None):  # type: ignore[no-untyped-def]
        out = real(model, insole, steps, known_mask=known_mask, known_x0=known_x0, noise=noise)
        calls.append((known_mask.clone(), known_x0.clone(), out.clone()))
        return out

    monkeypatch.setattr(ev, "ddim_sample", spy)
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"), steps=3, history=5)
    recon.reconstruct([synthetic_split(1, 20, 3).insole])  # plan (0, 0), (7, 5), (8, 11)
    assert [int(c[0].sum()) for c in calls] == [0, 5, 11]
    first, second = calls[0][2][0], calls[1][2][0]
    np.testing.assert_array_equal(calls[1][1][0, :5], first[7:12])
    np.testing.assert_array_equal(calls[2][1][0, :11], torch.cat([first[8:12], second[5:12]]))
    assert torch.equal(calls[2][2][0, :11], calls[2][1][0, :11])  # known frames come back unchanged


def test_describe_names_the_paper_rows(tmp_path: Path) -> None:
    assert ev.TorchReconstructor(write_run(tmp_path / "a")).describe() == "Ours / Ours (only IMU)"
    mlp = write_run(tmp_path / "b", ["pose.kind=mlp", "pose.mlp_hidden=8", "disp.kind=double_integration"])
    assert ev.TorchReconstructor(mlp).describe() == "MLP / Double Integration"
    comb = ev.TorchReconstructor(write_run(tmp_path / "c", ["pose.combined_disp=true"], with_disp=False))
    assert comb.describe() == "Ours / Combined" and comb.has_disp
    assert ev.TorchReconstructor(write_run(tmp_path / "d", with_disp=False)).describe() == "Ours / no disp"
    ours = write_run(tmp_path / "e", ["pose.cond_tokens=true", "train.focus_share=0.5"], with_disp=False)
    assert ev.TorchReconstructor(ours).describe() == "Ours + insole tokens + focus 0.5 / no disp"
    focus_mlp = write_run(tmp_path / "f", ["pose.kind=mlp", "pose.mlp_hidden=8", "train.focus_share=0.5",
                                              "pose.cond_tokens=true"])
    assert ev.TorchReconstructor(focus_mlp).describe() == "MLP / Ours (only IMU)"  # a regressor ignores both


def test_regression_and_double_integration_reconstruct(tmp_path: Path) -> None:
    run = write_run(tmp_path / "r", ["pose.kind=transformer", "disp.kind=double_integration"])
    r = ev.TorchReconstructor(run).reconstruct([synthetic_split(1, 25, 3).insole])[0]
    assert r.joints_m.shape == (25, 22, 3) and np.isfinite(r.root_disp_m).all()


def test_missing_run_dir_is_an_evaluation_error(tmp_path: Path) -> None:
    with pytest.raises(ev.EvaluationError, match="neither manifest.json .* nor pose.pt / pose_best.pt"):
        ev.open_reconstructor(tmp_path, None, None, 0, "best")
    with pytest.raises(ev.EvaluationError, match="nope: no such folder"):
        ev.open_reconstructor(tmp_path / "nope", None, None, 0, "best")


class TorchPoseModel:
    """PoseModel-shaped stand-in (edge.model.PoseModel's interface) over a tiny torch run: no ONNX export needed."""

    def __init__(self, recon: ev.TorchReconstructor, hop: int, lookahead: int) -> None:
        from types import SimpleNamespace

        from edge.config import ModelConfig

        self.r, st = recon, recon.stats
        self.window_frames, self.state_dim = recon.window, recon.pose_cfg.state_dim
        # the mirror average needs PoseModel's noise and joint normalisation: tested with the ONNX model
        # min_stream_frames: the tiny run's window (12) is shorter than the shipped model's minimum short stream
        self.cfg = ModelConfig(steps=2, hop_frames=hop, lookahead_frames=lookahead, mirror_pose="off", mirror_root=False,
                               min_stream_frames=1)  # fmt: skip
        self.manifest = SimpleNamespace(rate_hz=30.0)
        self.canonical_heading = False  # a random-yaw run (edge.model.PoseModel reads it from the manifest)
        self.norm = SimpleNamespace(
            norm_insole=lambda x: st.norm_insole(torch.from_numpy(x)).numpy(),
            denorm_joints=lambda x: st.denorm_joints(torch.from_numpy(x)).numpy(),
            denorm_disp=lambda x: recon.disp_stats.denorm_disp(torch.from_numpy(x)).numpy(),
        )

    def sample(self, ins: np.ndarray, known: np.ndarray, known_x0: np.ndarray) -> np.ndarray:
        g = torch.Generator().manual_seed(0)
        x = ev.ddim_sample(self.r.pose, torch.from_numpy(ins)[None], 2, torch.from_numpy(known)[None],
                           torch.from_numpy(known_x0)[None], generator=g)  # fmt: skip
        return x[0].numpy()

    def displacement(self, ins: np.ndarray) -> np.ndarray:
        from s2m.model import DISP_INPUTS

        with torch.no_grad():
            return self.r.disp(torch.from_numpy(ins)[None][..., list(DISP_INPUTS["imu"])])[0].numpy()


def test_streaming_adapter_runs_the_runtime_estimator_over_whole_takes(tmp_path: Path) -> None:
    pytest.importorskip("edge.pose_stream")
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"))
    stream = ev.StreamingReconstructor(TorchPoseModel(recon, hop=2, lookahead=3), "stream")
    assert stream.history == W - 2 - 3
    takes = [synthetic_split(1, n, 4).insole for n in (5, 23)]
    recs = stream.reconstruct(takes)
    for r, x in zip(recs, takes):
        assert r.joints_m.shape == (len(x), 22, 3) and np.isfinite(r.joints_m).all()  # every frame emitted
        np.testing.assert_allclose(r.joints_m[:, 0], 0.0, atol=1e-6)  # root-relative
        assert r.root_disp_m is not None and r.root_disp_m[0].tolist() == [0.0, 0.0, 0.0]
    # the 5-frame take, a stream that ends before its first full window: one padded pass emits all 5. The
    # 23-frame take: the first window ends at frame 11, then one per hop (13 .. 21), and the stream's end at
    # frame 22 emits the rest: 1 + 7
    assert stream.windows_run == 8


def test_a_take_shorter_than_the_window_is_read_from_the_window_training_gives_it(tmp_path: Path,
                                                                                  monkeypatch) -> None:  # fmt: skip
    """One padding (edge.window.pad_frames) for a short take: s2m.data's training window, s2m-eval's torch
    reconstruction and the runtime's stream end (which the streaming eval runs) read the same frames. (A take
    that keeps a gait, a stride shorter than itself, the runtime's denoiser reads inside that gait instead:
    edge.pose_stream, model.short_stream_periodic; 7 frames hold no stride.)"""
    from s2m.data import WindowDataset

    from edge.window import pad_frames

    split = synthetic_split(1, 7, 4)  # one take of 7 frames, the window is 12
    window = pad_frames(split.insole, W)
    assert window.shape == (W, 50) and (window[7:] == split.insole[-1]).all()
    trained = WindowDataset(split, W, 4, short_takes=True).batch(torch.tensor([0]))
    np.testing.assert_array_equal(trained["insole"][0].numpy(), window)
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"))
    seen: list[np.ndarray] = []
    torch_windows = recon._windows
    monkeypatch.setattr(recon, "_windows", lambda ins, *a: seen.append(ins.copy()) or torch_windows(ins, *a))
    recon.reconstruct([split.insole])
    np.testing.assert_array_equal(seen[0][0], window)
    model = TorchPoseModel(recon, hop=2, lookahead=3)
    read: list[np.ndarray] = []
    sample = model.sample
    monkeypatch.setattr(model, "sample", lambda ins, known, x0: read.append(ins.copy()) or sample(ins, known, x0))
    (rec,) = ev.StreamingReconstructor(model, "stream").reconstruct([split.insole])
    assert len(read) == 1 and np.isfinite(rec.joints_m).all()  # one pass, every frame
    np.testing.assert_allclose(read[0], model.norm.norm_insole(window), rtol=1e-6)


def test_manifest_dir_is_opened_as_an_exported_model(tmp_path: Path) -> None:
    from edge.errors import ModelArtifactError

    (tmp_path / "manifest.json").write_text("{}", encoding="utf-8")
    with pytest.raises(ModelArtifactError, match="format_version"):
        ev.open_reconstructor(tmp_path, None, None, 0, "best")


def test_cli_split_writes_tables_figures_and_json_last_line(tmp_path: Path, capsys) -> None:
    save_split(tmp_path / "test.npz", synthetic_split(3, 40, 9))
    run_a = write_run(tmp_path / "a")
    run_b = write_run(tmp_path / "b", ["pose.kind=mlp", "pose.mlp_hidden=8"])
    out = tmp_path / "out"
    rc = ev.main([str(run_a), str(run_b), "--data", str(tmp_path), "--out", str(out), "--reference", "1"])
    assert rc == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    labels = list(result["models"])
    assert labels[0] == "a: Ours / Ours (only IMU)" and labels[-1] == "ground truth (mocap)"
    assert sum("K=200 (1 takes" in k for k in labels) == 1 and sum("K=2 (1 takes" in k for k in labels) == 1
    m = result["models"][labels[0]]
    assert m["metrics"]["mpjpe_cm"]["n"] == 3 and m["cost"]["steps"] == 2 and m["pose_step"] == 7
    text = (out / "eval.md").read_text(encoding="utf-8")
    assert "| b: MLP / Ours (only IMU) |" in text and "Table 3" in text
    assert text.count("| ground truth (mocap) |") == 1  # only as the skating/jitter reference
    assert "**Paired against a: Ours / Ours (only IMU) (same takes)" in text
    assert "**Pooled over frames**" in text
    (pooled,) = m["pooled"].values()  # one category: one row, every frame of the 3 takes
    assert pooled["frames"] == 3 * 40 and pooled["mpjpe_legs_cm"] > 0
    paired = result["models"]["b: MLP / Ours (only IMU)"]["paired_vs_first"]["mpjpe_legs_cm"]
    assert paired["n"] == 3 and 0 <= paired["ref_wins"] <= 3 and "paired_vs_first" not in m
    assert (out / "root_error.png").stat().st_size > 0 and (out / "leg_trajectories.png").stat().st_size > 0


def test_paired_differences_by_hand() -> None:
    def result(label: str, legs: list[float], mrpe: list[float]) -> dict:
        per = [{"name": f"t{i}", "group": "locomotion", "frames": 9, "mpjpe_cm": a + 1.0, "mpjpe_legs_cm": a,
                "mpjve_legs_cm_s": 1.0, "mrpe_cm": b} for i, (a, b) in enumerate(zip(legs, mrpe))]  # fmt: skip
        return {"label": label, "per_take": per}

    ref = result("ours", [10.0, 12.0, 14.0, 9.0], [5.0, 5.0, 5.0, 5.0])
    other = result("mlp", [11.0, 14.0, 15.0, 8.0], [float("nan")] * 4)
    other["per_take"] = other["per_take"][::-1]  # matched by take name, not by order
    d = paired_differences(ref, other)
    diffs = np.array([1.0, 2.0, 1.0, -1.0])
    assert d["mpjpe_legs_cm"]["mean"] == pytest.approx(0.75) and d["mpjpe_legs_cm"]["ref_wins"] == 3
    assert d["mpjpe_legs_cm"]["ci95"] == pytest.approx(1.96 * diffs.std(ddof=1) / 2.0)
    assert d["mpjve_legs_cm_s"]["mean"] == 0.0 and d["mpjve_legs_cm_s"]["ref_wins"] == 0
    assert "mrpe_cm" not in d  # the other model has no displacement
    assert d["mpjpe_cm"]["mean"] == pytest.approx(0.75)
    del other["per_take"][0]["mpjpe_cm"]  # a metric a model lacks is left out, not a KeyError
    assert paired_differences(ref, other)["mpjpe_cm"]["n"] == 3
    table = paired_table([ref, other])
    assert "| mlp | +1.3 +- " in table and "; 3/4 |" in table and table.endswith("| n/a |")


def test_category_table_splits_a_mixed_group_by_category() -> None:
    """Locomotion of walks and runs gets a row per category (their figures differ by 3x), dance stays one row."""
    from s2m.eval_report import POSE_COLUMNS, ROOT_COLUMNS, category_table

    def take(i: int, group: str, category: str, legs: float) -> dict:
        metrics = {k: 1.0 for k, _ in POSE_COLUMNS + ROOT_COLUMNS}
        return {"name": f"t{i}", "group": group, "category": category, "frames": 9, **metrics, "mpjpe_legs_cm": legs}

    per = [take(0, "locomotion", "walk", 4.0), take(1, "locomotion", "walk", 6.0), take(2, "locomotion", "run", 10.0),
           take(3, "dance", "dance (salsa)", 13.0)]  # fmt: skip
    table = category_table([{"label": "ours", "per_take": per}])
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines() if line.startswith("| ") and "ours" in line}
    assert set(rows) == {"dance", "locomotion", "locomotion: run", "locomotion: walk"}
    assert "| 2 | " in rows["locomotion: walk"] and "5.0(1.0)" in rows["locomotion: walk"]  # legs 4 and 6
    assert "| 3 | " in rows["locomotion"] and "| 1 | " in rows["locomotion: run"]


def test_split_takes_groups_categories() -> None:
    split = synthetic_split(2, 30, 1)
    object.__setattr__(split, "take_category", np.array(["walk", "dance (Indian)"]))
    assert [t["group"] for t in split_takes(split, None)] == ["locomotion", "dance"]
    assert len(split_takes(split, 1)) == 1


def test_mean_curve_stops_where_too_few_takes_remain() -> None:
    m = mean_curve([np.array([1.0, 2.0, 3.0]), np.array([3.0])], min_takes=1)
    assert m.tolist() == [2.0, 2.0, 3.0]
    assert mean_curve([np.array([1.0, 2.0, 3.0]), np.array([3.0])], min_takes=2).tolist() == [2.0]


def test_json_ready_turns_nan_into_null() -> None:
    assert (
        json.dumps(ev.json_ready({"a": math.nan, "b": [np.float32(1.5)]}), allow_nan=False)
        == '{"a": null, "b": [1.5]}'
    )


def test_clip_mode_runs_the_runtime_pipeline(tmp_path: Path, shared_dir: Path) -> None:  # the cell layout
    from s2m.bvh import clip_to_bvh, write_bvh

    from tests.training.synth_clips import standing_clip

    bvh = tmp_path / "stand.bvh"
    write_bvh(clip_to_bvh(standing_clip(3.0, fps=60.0)), bvh)
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"))
    res = ev.reconstruct_clip(bvh, recon)
    assert res["frames"] > 60 and res["mpjpe_cm"] > 0.0 and math.isfinite(res["mrpe_cm"])
    assert res["skating_cm_s"] >= 0.0  # standing: both insoles loaded, contact frames exist


MOTICON = ev.MOTICON_DIR / "230927_102231.txt"


@pytest.mark.skipif(not MOTICON.is_file(), reason="shared Moticon recordings not present")
def test_gait_check_on_a_real_walk_writes_bvh_and_reports(tmp_path: Path) -> None:
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"))
    res = ev.gait_check(MOTICON, recon, tmp_path)
    assert res["strikes_ref"] == 10 and res["cadence_ref_spm"] > 100.0  # the file's heel strikes (11, 21)
    assert isinstance(res["pass"], bool) and Path(res["bvh"]).stat().st_size > 0
    assert res["jitter_m_s3"] > 0.0  # the pose's jerk on real input (an untrained model still moves)


def test_moticon_mode_without_recordings_is_an_error_not_a_pass(tmp_path: Path, monkeypatch, caplog) -> None:
    monkeypatch.setattr(ev, "MOTICON_DIR", tmp_path / "no_walks_here")
    rc = ev.main(["--moticon", "--model", str(Path(__file__).resolve().parents[2] / "models" / "default"), "--out", str(tmp_path)])
    assert rc == 2 and "no OpenGo exports" in caplog.text and "no_walks_here" in caplog.text


@pytest.mark.skipif(not MOTICON.is_file(), reason="shared Moticon recordings not present")
def test_bundled_model_keeps_cadence_on_the_real_walks(tmp_path: Path) -> None:
    """Issue 4's real-walk check on what ships: models/default streamed as edge-run streams it (K, hop,
    lookahead, int8) is within +-5 % of each file's cadence and step time. After
    edge-run's default output chain (smoothing, foot lock: what a user receives; it once bent these steps by
    +15 %) also every strike outside the files' events is a real (force-data) landing: no step drawn while the
    subject stands. The model's own output is allowed such strikes: the shipped model swings the ankles ahead
    of the root 0.8-1.1 s before the fast walk's first step (gait initiation), which the foot lock holds."""
    from s2m.eval_single import moticon_take

    from edge.config import EdgeConfig
    from edge.model import default_model_dir

    recon = ev.open_reconstructor(default_model_dir(), None, None, 0, "best")
    assert isinstance(recon, ev.StreamingReconstructor) and "onnx stream" in recon.label

    class Replayed:  # gait_check's reconstructor: one stream, replayed through a chain
        def __init__(self, poses: list, finish: EdgeConfig | None) -> None:
            self.poses, self.finish, self.fps = poses, finish, recon.fps

        def reconstruct(self, insoles: list[np.ndarray], headings: object = None,
                        tracks: object = None) -> list[ev.Reconstruction]:
            return [ev.finished_reconstruction(self.poses, len(x), self.finish) for x in insoles]

    for path in sorted(ev.MOTICON_DIR.glob("*.txt")):
        insole, _, heading, track = moticon_take(path)
        poses = recon.stream(insole, heading, track)
        for finish in (None, EdgeConfig()):
            res = ev.gait_check(path, Replayed(poses, finish), tmp_path)
            assert abs(res["cadence_err_pct"]) <= 5.0 and abs(res["step_time_err_pct"]) <= 5.0, (finish, res)
            if finish is not None:
                assert res["pass"] and res["phantom_strikes"] == 0, res


def test_heading_frame_reconstruction_turns_with_the_insole_world(tmp_path: Path) -> None:
    """Offline inpainting of a data.canonical_heading run: turning the insole world (acc x/y, foot headings)
    turns poses and root path with it; without headings it refuses."""
    from edge.model_frame import rotate_model_channels, rotate_z

    recon = ev.TorchReconstructor(write_run(tmp_path / "h", ["data.canonical_heading=true"]))
    assert "heading frame" in recon.label
    split = synthetic_split(1, 30, 5)
    ins, head = split.insole, split.foot_heading
    assert head is not None
    with pytest.raises(ev.EvaluationError, match="foot headings"):
        recon.reconstruct([ins])
    base = recon.reconstruct([ins], [head])[0]
    turned = recon.reconstruct([rotate_model_channels(ins, 0.8).astype(np.float32)], [head + 0.8])[0]
    np.testing.assert_allclose(turned.joints_m, rotate_z(base.joints_m, 0.8), atol=2e-4)
    assert base.root_disp_m is not None and turned.root_disp_m is not None
    np.testing.assert_allclose(turned.root_disp_m, rotate_z(base.root_disp_m, 0.8), atol=2e-5)


def test_exported_model_cold_start_can_be_turned_off_for_a_paired_row() -> None:
    """s2m-eval --cold-start off|both: the runtime's periodic cold start (edge ModelConfig) off, said in the label."""
    bundled = Path(__file__).resolve().parents[2] / "models" / "default"
    on = ev.open_reconstructor(bundled, None, None, 0, "best")
    off = ev.open_reconstructor(bundled, None, None, 0, "best", cold_start=False)
    assert isinstance(on, ev.StreamingReconstructor) and isinstance(off, ev.StreamingReconstructor)
    assert on.model.cfg.cold_start_past_frames > 0 and off.model.cfg.cold_start_past_frames == 0
    assert off.label == on.label + ", no periodic cold start"
    assert ev.build_parser().parse_args(["x", "--cold-start", "both"]).cold_start == "both"


@pytest.mark.parametrize(("switch", "field", "said"), [
    ("short_stream", "short_stream_periodic", ", short streams padded"),
    ("stream_end", "stream_end_periodic", ", stream ends at the window edge"),
])
def test_exported_model_gait_readings_can_be_turned_off_for_a_paired_row(switch: str, field: str, said: str) -> None:
    """s2m-eval --short-stream / --stream-end off|both: a short take padded with its last frame instead of read
    inside its gait (edge ModelConfig.short_stream_periodic); a take's last frames read at the window's edge
    instead of with their gait's continuation (stream_end_periodic); each said in the label."""
    bundled = Path(__file__).resolve().parents[2] / "models" / "default"
    on = ev.open_reconstructor(bundled, None, None, 0, "best")
    off = ev.open_reconstructor(bundled, None, None, 0, "best", **{switch: False})
    assert isinstance(on, ev.StreamingReconstructor) and isinstance(off, ev.StreamingReconstructor)
    assert getattr(on.model.cfg, field) and not getattr(off.model.cfg, field)
    assert off.label == on.label + said
    option = "--" + switch.replace("_", "-")
    assert getattr(ev.build_parser().parse_args(["x", option, "both"]), switch) == "both"


def test_torch_reconstruction_keeps_the_root_at_the_origin_as_the_runtime_does(tmp_path: Path) -> None:
    """The pose's root joint is the origin by definition (edge.pose_stream zeroes the model's root
    channel): the offline reconstruction must not hand the metrics that channel, whose noise root
    alignment would then subtract from every joint."""
    recon = ev.TorchReconstructor(write_run(tmp_path / "r"))
    r = recon.reconstruct([synthetic_split(1, 20, 3).insole])[0]
    assert r.joints_m[:, 0].tolist() == [[0.0, 0.0, 0.0]] * 20
    assert np.abs(r.joints_m[:, 1:]).max() > 0.0


def test_odometry_variant_rows_are_the_root_fusion_with_those_overrides(tmp_path: Path, capsys) -> None:
    """s2m-eval --odometry-variant KEY=V,...: one more row of each exported model, its root fused with those
    [odometry] overrides (typed and checked as edge-run's --set), paired against the first row."""
    from edge.window import (
        IX_TRACK_EPOCH,
        IX_TRACK_FIXED,
        IX_TRACK_TRUSTED,
        MODEL_CHANNELS_PER_FOOT,
        SL_FOOT_POS,
        SL_ODOMETRY,
    )

    bundled = Path(__file__).resolve().parents[2] / "models" / "default"
    takes = split_takes(synthetic_split(2, 90, 4), None)
    for t in takes:  # each foot "stands" where it is loaded, at a point riding 0.8x the true root path
        track = np.zeros((len(t["insole"]), 2, SL_ODOMETRY.stop - SL_ODOMETRY.start), np.float32)
        root = np.cumsum(t["root_disp"], axis=0)
        for f in (0, 1):
            loaded = t["insole"][:, f * MODEL_CHANNELS_PER_FOOT + 22] > 30.0
            track[:, f, SL_FOOT_POS.start - SL_ODOMETRY.start :][:, :3] = 0.8 * root + [0.0, 0.1 - 0.2 * f, 0.0]
            track[:, f, IX_TRACK_FIXED - SL_ODOMETRY.start] = loaded
            track[:, f, IX_TRACK_TRUSTED - SL_ODOMETRY.start] = loaded
            track[:, f, IX_TRACK_EPOCH - SL_ODOMETRY.start] = 0.0
        t["foot_track"] = track
    args = ev.build_parser().parse_args([str(bundled), "--root-fusion", "both", "--odometry-variant", "fusion=false",
                                         "--odometry-variant", "fusion_tau_s=3,fusion_speed_scale=false"])  # fmt: skip
    fused, unfused, off, slow = ev._results([str(bundled)], args, takes)
    assert off["label"] == unfused["label"] + " odometry fusion=false"
    assert slow["label"] == fused["label"] + " odometry fusion_tau_s=3,fusion_speed_scale=false"
    mrpe = [[p["mrpe_cm"] for p in r["per_take"]] for r in (fused, unfused, off, slow)]
    assert mrpe[2] == mrpe[1] and mrpe[0] != mrpe[1] and mrpe[3] != mrpe[0]  # the track pulls; the variant is it
    with pytest.raises(SystemExit):
        ev.build_parser().parse_args([str(bundled), "--odometry-variant", "fusion_tau_s=-1"])
    assert "odometry.fusion_tau_s" in capsys.readouterr().err
    run = str(write_run(tmp_path / "r"))  # a training run has no runtime fusion to vary
    with pytest.raises(ev.EvaluationError, match="no exported model"):
        ev._results([run], ev.build_parser().parse_args([run, "--odometry-variant", "fusion=false"]), takes)


def test_paired_table_splits_by_category_with_drift_to_two_decimals() -> None:
    from s2m.eval_report import take_subsets

    def result(label: str, drift: list[float]) -> dict:
        cats = [("locomotion", "walk"), ("locomotion", "walk"), ("locomotion", "run"), ("dance", "dance")]
        per = [{"name": f"t{i}", "group": g, "category": c, "frames": 9, "mpjpe_cm": 1.0, "mpjpe_legs_cm": 1.0,
                "mpjve_legs_cm_s": 1.0, "mrpe_cm": 1.0, "drift_pct": d} for i, ((g, c), d) in enumerate(zip(cats, drift))]  # fmt: skip
        return {"label": label, "per_take": per}

    ref, other = result("a", [1.0, 1.0, 3.0, 2.0]), result("b", [0.96, 0.94, 3.02, 2.0])
    assert [n for n, _ in take_subsets(ref["per_take"])] == ["all", "dance", "locomotion", "locomotion: run",
                                                           "locomotion: walk"]  # fmt: skip
    table = paired_table([ref, other]).splitlines()
    walk = next(line for line in table if line.startswith("| locomotion: walk (2) | b |"))
    assert walk.endswith("| -0.05 +- 0.02; 0/2 |")  # mean of -0.04, -0.06; 1.96 x sd / sqrt(2) = 0.0196
    assert any(line.startswith("| all (4) | b |") for line in table)
    assert len(take_subsets(ref["per_take"][:2])) == 1  # one category: all takes, no repeat
