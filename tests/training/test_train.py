"""s2m-train: config loading, the split npz loader, determinism, checkpoints/resume, CLI and DDP (train.py, data.py)."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")



from s2m.data import WindowDataset, epoch_batches, load_split, window_starts
from s2m.train import (
    Config,
    TrainConfig,
    _out_of_time,
    learning_rate,
    load_checkpoint,
    load_config,
    main,
    run,
    stage_loss,
    step_seed,
    training_timesteps,
)

from edge.errors import ConfigError, FormatError

REPO = Path(__file__).resolve().parents[2]
CONFIGS = REPO / "training" / "configs"
TAKE_LENGTHS = (70, 45, 90, 20)  # the last take is shorter than the window: no window unless short_takes


def write_random_split(path: Path, seed: int, lengths: tuple[int, ...] = TAKE_LENGTHS) -> dict[str, np.ndarray]:
    """A split in the documented npz format, filled with random values."""
    rng = np.random.default_rng(seed)
    n, k = sum(lengths), len(lengths)
    arrays = {
        "insole": rng.normal(size=(n, 50)).astype(np.float32),
        "joints": rng.normal(scale=0.3, size=(n, 22, 3)).astype(np.float32),
        "root_disp": rng.normal(scale=0.02, size=(n, 3)).astype(np.float32),
        "take_start": np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
        "take_subject": np.array([f"S{i}" for i in range(k)]),
        "take_category": np.array(["walk"] * k),
        "take_name": np.array([f"t{i}" for i in range(k)]),
    }
    arrays["joints"][:, 0] = 0.0  # root-relative
    arrays["root_disp"][arrays["take_start"]] = 0.0
    np.savez(path, **arrays)
    return arrays


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("s2m_data")
    write_random_split(d / "train.npz", 0)
    write_random_split(d / "val.npz", 1, (40, 40))
    return d


def tiny_config(data_dir: Path, out: Path, **train: object) -> Config:
    sets = [f"data.dir={json.dumps(str(data_dir))}", f"train.out_dir={json.dumps(str(out))}", "data.window=16",
            "data.stride=4", "data.val_stride=16", "pose.d_model=32", "pose.d_ff=48", "disp.d_model=32",
            "disp.d_ff=48", "train.batch_size=8", "train.log_interval=1", "train.eval_interval=4",
            "train.eval_batches=1", "train.ckpt_interval=3", "train.progress=false", "train.history_prob=0.5"]  # fmt: skip
    sets += [f"train.{k}={json.dumps(v) if isinstance(v, (str, list)) else v}" for k, v in train.items()]
    return load_config(None, sets)


def losses(summary: list[dict]) -> list[tuple[str, int, float]]:
    """(stage, step, mean loss) of every logged interval."""
    return [(s["stage"], step, loss) for s in summary for step, loss in s["losses"]]


def test_load_config_paper_toml_has_paper_values() -> None:
    cfg = load_config(CONFIGS / "paper.toml")
    assert (cfg.pose.d_model, cfg.pose.d_ff, cfg.data.window, cfg.data.fps) == (256, 512, 100, 30.0)
    assert (cfg.train.batch_size, cfg.train.lr, cfg.train.pose_epochs, cfg.train.disp_epochs) == (256, 1e-3, 500, 200)
    assert (cfg.pose.diffusion_steps, cfg.pose.beta_start, cfg.pose.beta_end) == (200, 1e-4, 0.02)
    assert cfg.disp.inputs == "imu" and cfg.disp.cumsum_weight == 0.001 and cfg.pose.window == 100


@pytest.mark.parametrize("name", ["cpu.toml", "smoke.toml"])
def test_load_config_shipped_files_parse_and_propagate_window(name: str) -> None:
    cfg = load_config(CONFIGS / name)
    assert cfg.pose.window == cfg.disp.window == cfg.data.window


def test_ablation_long_budget_trains_the_shipped_cpu_config() -> None:
    """run_ablation.sh's long-budget ours (ablation.toml + its overrides) follows cpu.toml's trajectory: the two
    differ only in validation / checkpoint intervals, time caps, the output folder, the heading frame (the
    shipped model's addition of session 10; the ablation tables were measured without it, on synth_v3, whose
    split has no foot headings) with its loaded-frames variant (session 17's), the velocity term (session
    12's; the tables were measured with the paper's MAE alone) and the oversampled runs and walks (session
    18's)."""
    long = load_config(CONFIGS / "ablation.toml", ["train.pose_steps=6000", "train.disp_steps=5000",
                                                   'train.lr_schedule="cosine"'])  # fmt: skip
    cpu = load_config(CONFIGS / "cpu.toml")
    a, b = long.as_dict(), cpu.as_dict()
    for key in ("eval_interval", "ckpt_interval", "pose_time_limit_s", "disp_time_limit_s", "out_dir"):
        a["train"].pop(key), b["train"].pop(key)
    assert not a["data"].pop("canonical_heading") and b["data"].pop("canonical_heading")
    assert not a["data"].pop("heading_from_contact") and b["data"].pop("heading_from_contact")
    assert a["pose"].pop("velocity_weight") == 0.0 and b["pose"].pop("velocity_weight") == 1.0
    assert a["data"].pop("oversample") == {} and b["data"].pop("oversample") == {"run": 4, "walk": 2}
    assert a == b
    assert cpu.pose.cond_tokens and cpu.train.focus_share == 0.5


@pytest.mark.parametrize(
    "override",
    ["train.nope=1", "train.lr=fast", "pose.kind=lstm", "pose.window=30", "train.batch_size=true", "pose.d_model=36",
     "train.stages=[\"pose\",\"pose\"]", "lr=1", "train.history_max=200", "train.lr_schedule=linear",
     "train.lr_final_ratio=1.5"],
)  # fmt: skip
def test_load_config_bad_override_raises_config_error(override: str) -> None:
    with pytest.raises(ConfigError):
        load_config(None, [override])


def test_load_config_overrides_are_typed() -> None:
    cfg = load_config(None, ["train.lr=3", "train.stages=[\"disp\"]", "train.out_dir=runs/x", "train.pose_steps=7"])
    assert cfg.train.lr == 3.0 and isinstance(cfg.train.lr, float)
    assert cfg.train.stages == ("disp",) and cfg.train.out_dir == "runs/x" and cfg.train.pose_steps == 7


def test_split_npz_roundtrip_and_windows_stay_inside_takes(tmp_path: Path) -> None:
    arrays = write_random_split(tmp_path / "s.npz", 3)
    split = load_split(tmp_path / "s.npz")
    np.testing.assert_array_equal(split.joints, arrays["joints"])
    starts = window_starts(split.take_start, split.n_frames, 30, 5)
    ends = np.append(split.take_start[1:], split.n_frames)
    take_of = np.searchsorted(split.take_start, starts, side="right") - 1
    assert np.all(starts + 30 <= ends[take_of]) and len(starts) == 9 + 4 + 13
    ds = WindowDataset(split, 30, 5)
    b = ds.batch(torch.tensor([0, 9, len(ds) - 1]))
    assert b["insole"].shape == (3, 30, 50) and b["joints"].shape == (3, 30, 22, 3) and b["root_disp"].shape == (3, 30, 3)
    np.testing.assert_array_equal(b["insole"][1].numpy(), arrays["insole"][70:100])  # first window of take 1
    assert torch.equal(ds[9]["joints"], b["joints"][1])


def test_short_takes_give_padded_windows_that_mark_their_padding(tmp_path: Path) -> None:
    """The 20-frame take (window 30): ceil(30 / 5) = 6 windows at its start, its last frame repeated past its
    end, valid on its own 20 frames, the padding standing still; long takes' windows are unchanged."""
    arrays = write_random_split(tmp_path / "s.npz", 3)
    split = load_split(tmp_path / "s.npz")
    plain, padded = WindowDataset(split, 30, 5), WindowDataset(split, 30, 5, short_takes=True)
    assert len(padded) == len(plain) + 6
    b = padded.batch(torch.arange(len(plain), len(padded)))
    start = int(split.take_start[3])
    assert b["valid"].sum(1).tolist() == [20] * 6 and bool(b["valid"][:, :20].all())
    np.testing.assert_array_equal(b["insole"][0, :20].numpy(), arrays["insole"][start : start + 20])
    np.testing.assert_array_equal(b["insole"][0, 20:].numpy(), np.repeat(arrays["insole"][start + 19 : start + 20], 10, 0))
    assert float(b["root_disp"][:, 20:].abs().max()) == 0.0
    same = padded.batch(torch.arange(len(plain)))
    assert torch.equal(same["insole"], plain.batch(torch.arange(len(plain)))["insole"]) and bool(same["valid"].all())


def test_oversample_repeats_the_windows_of_takes_by_their_longest_category_prefix(tmp_path: Path) -> None:
    """Take categories run+turn / run / walk / walk (short): {run: 3, run+turn: 2} draws take 0's 9 windows
    twice (the longer prefix wins), take 1's 4 three times, the walks' once; short-take windows count too."""
    arrays = write_random_split(tmp_path / "s.npz", 3)
    arrays["take_category"] = np.array(["run+turn", "run", "walk", "run (short)"])
    np.savez(tmp_path / "s.npz", **arrays)
    split = load_split(tmp_path / "s.npz")
    plain = WindowDataset(split, 30, 5, short_takes=True)
    heavy = WindowDataset(split, 30, 5, short_takes=True, oversample={"run": 3, "run+turn": 2})
    take = lambda ds: np.searchsorted(split.take_start, ds.starts.numpy(), side="right") - 1
    assert np.bincount(take(plain)).tolist() == [9, 4, 13, 6]
    assert np.bincount(take(heavy)).tolist() == [18, 12, 13, 18]
    assert set(heavy.starts.tolist()) == set(plain.starts.tolist())  # the same windows, only more often
    assert bool(heavy.batch(torch.arange(len(heavy)))["valid"].sum(1).min() == 20)


@pytest.mark.parametrize("override", ["data.oversample={run=0}", "data.oversample=4", "data.oversample={run=1.5}"])
def test_oversample_config_is_checked(override: str) -> None:
    with pytest.raises(ConfigError, match="data.oversample"):
        load_config(None, [override])
    assert load_config(None, ["data.oversample={run=4, walk=2}"]).data.oversample == {"run": 4, "walk": 2}


def test_load_split_bad_shape_or_missing_array_raises_format_error(tmp_path: Path) -> None:
    arrays = write_random_split(tmp_path / "s.npz", 0)
    np.savez(tmp_path / "bad.npz", **{**arrays, "insole": arrays["insole"][:, :48]})
    with pytest.raises(FormatError, match="insole"):
        load_split(tmp_path / "bad.npz")
    np.savez(tmp_path / "missing.npz", **{k: v for k, v in arrays.items() if k != "take_name"})
    with pytest.raises(FormatError, match="take_name"):
        load_split(tmp_path / "missing.npz")


def test_epoch_batches_ranks_are_disjoint_and_reshuffled_per_epoch() -> None:
    r0, r1 = epoch_batches(40, 8, 0, 1, 0, 2), epoch_batches(40, 8, 0, 1, 1, 2)
    assert len(r0) == 5 and all(len(b) == 4 for b in r0)
    seen = torch.cat(r0 + r1).sort().values
    assert torch.equal(seen, torch.arange(40))
    assert not torch.equal(torch.cat(epoch_batches(40, 8, 1, 1)), torch.cat(epoch_batches(40, 8, 0, 1)))


def test_training_timesteps_focus_on_the_few_step_sampler() -> None:
    """focus_share = 0 draws exactly the uniform timesteps of before; 1 only the K-step sampler's (K = 2:
    T-1 and 0); 0.5 about half of them, the rest spread over 0..T-1."""
    cpu = torch.device("cpu")

    def draw(tc: TrainConfig, n: int = 4000) -> torch.Tensor:
        return training_timesteps(n, 200, tc, torch.Generator().manual_seed(0), cpu)

    assert torch.equal(draw(TrainConfig()), torch.randint(0, 200, (4000,), generator=torch.Generator().manual_seed(0)))
    assert set(draw(TrainConfig(focus_share=1.0)).tolist()) == {199, 0}
    assert set(draw(TrainConfig(focus_share=1.0, focus_ddim_steps=3)).tolist()) == {199, 100, 0}
    half = draw(TrainConfig(focus_share=0.5))
    visited = ((half == 199) | (half == 0)).float().mean().item()
    assert 0.47 < visited < 0.54 and half.unique().numel() > 150
    with pytest.raises(ConfigError, match="focus_share"):
        TrainConfig(focus_share=1.5)


def test_pose_loss_reads_the_history_as_the_sampler_does(tmp_path: Path) -> None:
    """The sampler replaces the known (history) frames by their clean values, so the pose loss must not see
    the network's own estimate there: whatever the network says on known frames, the loss is the same, and the
    seam step from the last known frame to the first predicted one is scored against the history."""
    from s2m.model import S2MDenoiser

    cfg = tiny_config(tmp_path, tmp_path / "out", history_prob=1.0)
    cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, velocity_weight=1.0))
    model = S2MDenoiser(cfg.pose)
    B, W = 4, cfg.data.window
    x0 = torch.randn(B, W, cfg.pose.state_dim, generator=torch.Generator().manual_seed(1))
    batch = (torch.zeros(B, W, 50), x0, torch.zeros(B, W, 3))

    def net_saying(known_value: float, shift: float):
        def net(x_t, t, ins, mask):  # the truth on predicted frames (+ shift), known_value on the known ones
            return torch.where(mask[..., None], torch.full_like(x0, known_value), x0 + shift)
        return net

    def loss(net) -> float:
        return stage_loss("pose", net, model, batch, cfg, torch.Generator().manual_seed(0)).item()

    assert loss(net_saying(0.0, 0.0)) == 0.0  # exact on every predicted frame, seam included
    assert loss(net_saying(0.0, 0.5)) == loss(net_saying(7.0, 0.5)) > 0.0
    # A shifted prediction steps off the history at the seam (the velocity term) besides its positions.
    assert loss(net_saying(0.0, 0.5)) > 0.5 + 1e-3


def test_learning_rate_constant_or_cosine_to_the_final_ratio() -> None:
    const, cos = TrainConfig(lr=1e-3), TrainConfig(lr=1e-3, lr_schedule="cosine", lr_final_ratio=0.1)
    assert {learning_rate(const, s, 100) for s in (0, 37, 99)} == {1e-3}
    rates = [learning_rate(cos, s, 101) for s in range(101)]
    assert rates[0] == pytest.approx(1e-3) and rates[50] == pytest.approx(0.55e-3)
    assert rates[-1] == pytest.approx(1e-4)
    assert all(a > b for a, b in zip(rates, rates[1:]))


def test_cosine_schedule_resumes_identically(data_dir: Path, tmp_path: Path) -> None:
    cosine = {"pose_steps": 6, "disp_steps": 2, "lr_schedule": "cosine"}
    full = losses(run(tiny_config(data_dir, tmp_path / "full", **cosine)))
    part = tmp_path / "part"
    first = losses(run(tiny_config(data_dir, part, **cosine, pose_time_limit_s=1e-9)))  # one step, as if killed
    rest = losses(run(tiny_config(data_dir, part, **cosine), resume=True))
    pose = sorted({x for x in first + rest if x[0] == "pose"}, key=lambda x: x[1])
    assert pose == [x for x in full if x[0] == "pose"] and pose != losses(
        run(tiny_config(data_dir, tmp_path / "const", pose_steps=6, disp_steps=2)))[:6]  # fmt: skip


def test_training_same_seed_same_losses_other_seed_differs(data_dir: Path, tmp_path: Path) -> None:
    a = losses(run(tiny_config(data_dir, tmp_path / "a", pose_steps=5, disp_steps=5)))
    b = losses(run(tiny_config(data_dir, tmp_path / "b", pose_steps=5, disp_steps=5)))
    c = losses(run(tiny_config(data_dir, tmp_path / "c", pose_steps=5, disp_steps=5, seed=7)))
    assert len(a) == 10 and a == b
    assert [x[2] for x in a] != [x[2] for x in c]


def test_resume_continues_identically(data_dir: Path, tmp_path: Path) -> None:
    full = losses(run(tiny_config(data_dir, tmp_path / "full", pose_steps=8, disp_steps=6)))
    part = tmp_path / "part"
    first = losses(run(tiny_config(data_dir, part, pose_steps=3, disp_steps=3)))  # as if killed after step 3
    assert load_checkpoint(part / "pose.pt")["step"] == 3
    rest = losses(run(tiny_config(data_dir, part, pose_steps=8, disp_steps=6), resume=True))
    assert sorted(first + rest, key=lambda x: (x[0] != "pose", x[1])) == full


def test_checkpoint_carries_model_args_full_config_step_and_stats(data_dir: Path, tmp_path: Path) -> None:
    cfg = tiny_config(data_dir, tmp_path, pose_steps=3, stages=["pose"])
    run(cfg)
    ck = load_checkpoint(tmp_path / "pose.pt")
    assert ck["step"] == 3 and ck["stage"] == "pose" and ck["config"] == cfg.as_dict()
    assert ck["model_args"] == dataclasses.asdict(cfg.pose)
    assert ck["norm_stats"]["insole_mean"].shape == (50,) and ck["norm_stats"]["joints_std"].shape == (66,)
    assert (tmp_path / "pose_best.pt").exists() and not list(tmp_path.glob("*.tmp"))
    records = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert {"start", "train", "val"} <= {r["event"] for r in records}
    changed = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, d_ff=64))
    with pytest.raises(ConfigError, match="model_args"):
        run(dataclasses.replace(changed, train=dataclasses.replace(cfg.train, pose_steps=4)), resume=True)


@pytest.mark.parametrize(
    "extra",
    [["--set", "pose.kind=mlp", "--set", "disp.kind=double_integration"],
     ["--set", "pose.kind=transformer", "--set", "disp.inputs=pressure", "--set", "disp.cumsum_weight=0"],
     ["--set", "pose.combined_disp=true", "--set", "pose.kind=s2m_std_xattn", "--set", "train.stages=[\"pose\"]"]],
)  # fmt: skip
def test_cli_main_runs_every_baseline(extra: list[str], data_dir: Path, tmp_path: Path) -> None:
    rc = main([str(CONFIGS / "smoke.toml"), "--out", str(tmp_path), "--seed", "3", "--set", "data.source=npz",
               "--set", f"data.dir={data_dir}", "--set", "data.window=16", "--set", "train.pose_steps=3",
               "--set", "train.disp_steps=3", *extra])  # fmt: skip
    assert rc == 0
    vals = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines() if '"val"' in x]
    assert vals and all(np.isfinite(v["val_loss"]) for v in vals)
    if "pose.combined_disp=true" in extra:
        assert "val_mrpe_cm" in vals[-1] and "val_mpjpe_cm" in vals[-1]


def test_cli_main_bad_config_returns_2(tmp_path: Path) -> None:
    assert main([str(CONFIGS / "smoke.toml"), "--out", str(tmp_path), "--set", "train.lr=-1"]) == 2


@pytest.mark.skipif(shutil.which("torchrun", path=str(Path(sys.executable).parent)) is None, reason="no torchrun")
def test_torchrun_two_ranks_gloo_trains_and_rank0_writes(data_dir: Path, tmp_path: Path) -> None:
    torchrun = str(Path(sys.executable).parent / "torchrun")
    cmd = [torchrun, "--standalone", "--nproc_per_node=2", "-m", "s2m.train", str(CONFIGS / "smoke.toml"),
           "--out", str(tmp_path), "--set", "data.source=npz", "--set", f"data.dir={data_dir}", "--set",
           "data.window=16", "--set", "train.pose_steps=2", "--set", "train.disp_steps=2", "--set", "train.num_threads=1"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    start = json.loads((tmp_path / "log.jsonl").read_text().splitlines()[0])
    assert start["world"] == 2
    assert load_checkpoint(tmp_path / "disp.pt")["step"] == 2


def test_time_limit_stops_stage_early_with_checkpoint(data_dir: Path, tmp_path: Path) -> None:
    summary = run(tiny_config(data_dir, tmp_path, pose_steps=50, stages=["pose"], pose_time_limit_s=1e-9))
    assert summary[0]["steps"] == 1 and load_checkpoint(tmp_path / "pose.pt")["step"] == 1
    assert '"time_limit"' in (tmp_path / "log.jsonl").read_text()


def test_time_limit_flag_is_broadcast_on_the_training_device(monkeypatch: pytest.MonkeyPatch) -> None:
    """Under torchrun on GPUs the group is nccl, which has no CPU backend: the rank-0 flag must be a tensor on
    the training device, or the first step of a capped stage raises 'No backend type associated with device
    type cpu'."""
    import s2m.train as train_mod

    seen: list[torch.device] = []
    monkeypatch.setattr(train_mod.dist, "broadcast", lambda t, src: seen.append(t.device))
    assert _out_of_time(1e-9, time.perf_counter() - 1.0, 2, torch.device("cpu"))
    assert seen == [torch.device("cpu")]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (nccl)")
def test_time_limit_flag_broadcasts_in_an_nccl_group(tmp_path: Path) -> None:
    import torch.distributed as dist

    dist.init_process_group("nccl", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    try:
        assert _out_of_time(1e-9, time.perf_counter() - 1.0, 2, torch.device("cuda:0"))
    finally:
        dist.destroy_process_group()


def test_step_seeds_of_two_ranks_never_meet_within_a_long_run() -> None:
    """Rank 1 must not replay rank 0's noise, timesteps, yaw and history draws of a later step (they were
    7919 steps apart); rank 0 keeps the single-process seeds."""
    steps = range(50_000)
    assert not {step_seed(1337, 0, s) for s in steps} & {step_seed(1337, 1, s) for s in steps}
    assert step_seed(1337, 0, 12) == 1337 * 1_000_003 + 12


@pytest.mark.parametrize("override", ["train.lr=nan", "train.lr=inf", "train.pose_time_limit_s=nan",
                                      "disp.cumsum_weight=nan", "pose.velocity_weight=nan", "data.fps=nan"])
def test_load_config_rejects_non_finite_numbers(override: str) -> None:
    """nan passes every range check (all comparisons are false): disp.cumsum_weight = nan trained to loss NaN
    without a word, a nan time cap never fires, lr = nan reached Adam's ValueError traceback."""
    with pytest.raises(ConfigError, match="finite"):
        load_config(None, [override])


@pytest.mark.parametrize(
    ("text", "line", "match"),
    [("[data]\nwindow = 30\n\n[train]\nbatch_size = \"x\"\n", 5, r"train\.batch_size = 'x': expected a int"),
     ("[train]\nseed = 3\nbatchsize = 4\n", 3, r"unknown key train\.batchsize$"),
     ("[pose]\nd_model = 32\nwindow = 30\n", 3, r"window lives in data\.window"),
     ("[data]\nwindow = 30\n[trian]\nseed = 3\n", 3, r"unknown section \[trian\]"),
     ("[train]\nlr = nan\n", 2, "finite")],
)  # fmt: skip
def test_load_config_file_errors_name_file_and_line(text: str, line: int, match: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        load_config(path)
    assert str(e.value).startswith(f"{path}:{line}: ")


def test_foot_heading_is_optional_validated_and_windowed(tmp_path: Path) -> None:
    arrays = write_random_split(tmp_path / "s.npz", 4)
    assert load_split(tmp_path / "s.npz").foot_heading is None  # datasets before synth_v4h
    heading = np.random.default_rng(0).uniform(-3, 3, (len(arrays["insole"]), 2)).astype(np.float32)
    np.savez(tmp_path / "h.npz", **arrays, foot_heading=heading)
    split = load_split(tmp_path / "h.npz")
    b = WindowDataset(split, 30, 5).batch(torch.tensor([9]))
    np.testing.assert_array_equal(b["foot_heading"][0].numpy(), heading[70:100])
    np.savez(tmp_path / "bad.npz", **arrays, foot_heading=heading[:, :1])
    with pytest.raises(FormatError, match="foot_heading"):
        load_split(tmp_path / "bad.npz")


def test_heading_frame_training_runs_and_needs_foot_heading(data_dir: Path, tmp_path: Path) -> None:
    args = [str(CONFIGS / "smoke.toml"), "--set", "data.source=npz", "--set", "data.window=16",
            "--set", "train.pose_steps=3", "--set", "train.disp_steps=3", "--set", "data.canonical_heading=true"]
    assert main([*args, "--out", str(tmp_path / "no"), "--set", f"data.dir={data_dir}"]) == 2  # no headings
    with_heading = tmp_path / "data"
    with_heading.mkdir()
    for name, seed, lengths in (("train", 0, TAKE_LENGTHS), ("val", 1, (40, 40))):
        arrays = write_random_split(with_heading / f"{name}.npz", seed, lengths)
        heading = np.random.default_rng(seed).uniform(-3, 3, (len(arrays["insole"]), 2)).astype(np.float32)
        np.savez(with_heading / f"{name}.npz", **arrays, foot_heading=heading)
    assert main([*args, "--out", str(tmp_path / "yes"), "--set", f"data.dir={with_heading}"]) == 0
    ck = torch.load(tmp_path / "yes" / "pose.pt", weights_only=False)
    assert ck["config"]["data"]["canonical_heading"] is True
